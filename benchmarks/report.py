"""benchmarks/RESULTS.md's tables, rendered from the JSON records in benchmarks/results/.

    python -m benchmarks report [--results benchmarks/results] [--page benchmarks/RESULTS.md]
                                [--check]

Every ``results/*.json`` with a ``kind`` this module renders (:data:`RENDERERS`) is one
table: the part of the page between ``<!-- results:NAME -->`` and ``<!-- /results:NAME -->``
is replaced by its rendering (NAME is the file's stem); a record without markers on the
page gets a new section ``## NAME`` at the end. The prose around the markers (notes,
headings) is kept. ``--check`` changes nothing and exits 1 when the page differs from the
rendering (the test suite runs it).

Kinds:

* ``work-precision`` (``python -m benchmarks run NAME``): configurations with the median,
  min and max wall time of ``repeats`` runs, an error and further columns;
* ``mkl-gain`` (``python -m benchmarks.mkl_gain``): the main job with and without MKL's
  pardiso, interleaved in one process;
* ``linear-solvers`` (``python -m benchmarks run linear-solvers``): the direct solvers on
  Case I's tangents.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

STANDARD = ("config", "wall_median_s", "wall_min_s", "wall_max_s", "error", "steps")


def _cell(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else f"{v}"


def render_work_precision(rec: dict) -> str:
    """The description, command line and table of a ``python -m benchmarks run`` record."""
    rows = rec["rows"]
    extra = [k for k in rows[0] if k not in STANDARD]
    lines = [f"{rec['description']}.", "",
             f"Command: `{rec['command']}`; machine: {rec['machine']}; medians of "
             f"{rec['repeats']} runs.", "",
             "| config | wall median [s] | min | max | error | steps | "
             + "".join(f"{k} | " for k in extra),
             "| --- " * (6 + len(extra)) + "|"]
    for r in rows:
        lines.append(f"| {r['config']} | {r['wall_median_s']:.2f} | {r['wall_min_s']:.2f} | "
                     f"{r['wall_max_s']:.2f} | {r['error']:.3e} | {r.get('steps', '')} | "
                     + "".join(f"{_cell(r[k])} | " for k in extra))
    return "\n".join(line.rstrip() for line in lines)


def render_mkl_gain(rec: dict) -> str:
    """The main job's wall and CPU time with and without pardiso, and their ratios."""
    p, u = rec["pardiso"], rec["without-mkl"]

    def series(values, digits=0):
        return ", ".join(f"{v:.{digits}f}" for v in values)

    lines = [f"`ngcryo run case1` at its defaults (all outputs written), run alternately with "
             f"pardiso and with the solvers ngcryo uses without MKL (umfpack for the (T, phi) "
             f"block, sparsecholesky for the symmetric blocks), {rec['repeats']} times each in "
             "one process; CPU time is `time.process_time()` of the process (all threads).",
             "",
             f"Command: `{rec['command']}`; machine: {rec['machine']}, NGSolve "
             f"{rec['ngsolve']}; {rec['date']}.", "",
             "| solvers | wall median [s] | walls [s] | CPU median [s] | CPU [s] | steps | "
             "substeps | max d |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for label, r in (("pardiso (MKL)", p), ("umfpack / sparsecholesky (no MKL)", u)):
        lines.append(f"| {label} | {r['wall_median']:.0f} | {series(r['walls'])} | "
                     f"{r['cpu_median']:.0f} | {series(r['cpus'])} | {r['steps']} | "
                     f"{r['substeps']} | {r['d_max']:.10g} |")
    lines += ["", f"Without MKL the run takes {rec['ratio_cpu']:.2f}x the CPU time and "
              f"{rec['ratio_wall']:.2f}x the wall time of the run with pardiso (medians)."]
    return "\n".join(lines)


def render_linear_solvers(rec: dict) -> str:
    """Factorization, refactorization and solve times per direct-solver configuration."""
    lines = ["Case I after its first step: the (T, phi) and mechanics tangents factorized by "
             "each direct solver configuration in one process (TaskManager on); first "
             "factorization, `Update()` (refactorization in place) and one solve, medians; "
             "residual = |A x - b| / |b| on the free dofs for b = 1.", "",
             f"Command: `{rec['command']}`; machine: {rec['machine']}; medians of "
             f"{rec['repeats']} runs (first factorization: of min(repeats, 3)).", "",
             "| N | block (dofs) | configuration | first [s] | Update [s] | solve [s] | "
             "residual | factor nnz |", "| --- " * 8 + "|"]
    for r in rec["rows"]:
        nnz = f"{r['factor_nnz']:,}" if r["factor_nnz"] is not None else ""
        lines.append(f"| {r['n']} | {r['block']} ({r['ndof']:,}) | {r['config']} | "
                     f"{r['first_s']:.3f} | {r['update_s']:.3f} | {r['solve_s']:.4f} | "
                     f"{r['residual']:.1e} | {nnz} |")
    return "\n".join(line.rstrip() for line in lines)


RENDERERS = {"work-precision": render_work_precision, "mkl-gain": render_mkl_gain,
             "linear-solvers": render_linear_solvers}


def records(results: Path) -> dict:
    """name -> record of every renderable JSON file in ``results``, sorted by name."""
    out = {}
    for path in sorted(Path(results).glob("*.json")):
        try:
            rec = json.loads(path.read_text())
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and rec.get("kind") in RENDERERS:
            out[path.stem] = rec
    return out


def render_page(text: str, recs: dict) -> str:
    """``text`` with every record's table between its markers (a new section for a record
    without markers)."""
    for name, rec in recs.items():
        body = RENDERERS[rec["kind"]](rec).strip()
        pattern = re.compile(rf"(<!-- results:{re.escape(name)} -->\n)(?:.*?\n)?"
                             rf"(<!-- /results:{re.escape(name)} -->)", re.S)
        if pattern.search(text):
            text = pattern.sub(lambda m: m.group(1) + body + "\n" + m.group(2), text)
        else:
            text = (text.rstrip("\n") + f"\n\n## {name}\n\n<!-- results:{name} -->\n{body}\n"
                    f"<!-- /results:{name} -->\n")
    return text


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks report",
                                description=__doc__.splitlines()[0])
    p.add_argument("--results", default=str(HERE / "results"))
    p.add_argument("--page", default=str(HERE / "RESULTS.md"))
    p.add_argument("--check", action="store_true",
                   help="exit 1 if the page is not what the records render (nothing written)")
    args = p.parse_args(argv)
    page = Path(args.page)
    text = page.read_text()
    new = render_page(text, records(Path(args.results)))
    if args.check:
        if new != text:
            print(f"{page}: out of date; run python -m benchmarks report", file=sys.stderr)
            return 1
        return 0
    if new != text:
        page.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
