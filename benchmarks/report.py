"""benchmarks/RESULTS.md's tables, rendered from the JSON records in benchmarks/results/.

    python -m benchmarks report [--results benchmarks/results] [--page benchmarks/RESULTS.md]
                                [--check]

Every ``results/*.json`` with a ``kind`` this module renders (:data:`RENDERERS`) is one
table (or a few): the part of the page between ``<!-- results:NAME -->`` and
``<!-- /results:NAME -->`` is replaced by its rendering (NAME is the file's stem); a record
without markers on the page gets a new section ``## NAME`` at the end. The prose around the
markers (notes, headings) is kept. ``--check`` changes nothing and exits 1 when the page
differs from the rendering or a ``## `` section has no markers (the test suite runs it).

Every record has a ``kind`` and the ``command`` that produced it (for a table of several
commands, their pattern, and each row its own ``command``), the ``machine``, and optionally
``code`` (the commit), ``load``, ``conditions`` and ``provenance`` (a record made from the
page's earlier table: its renderer says the values are from that command's stored run).

Kinds:

* ``work-precision`` (``python -m benchmarks run NAME``): configurations with the median,
  min and max wall time of ``repeats`` runs, an error and further columns;
* ``mkl-gain`` (``python -m benchmarks.mkl_gain``): the main job with and without MKL's
  pardiso, interleaved in one process;
* ``linear-solvers`` (``python -m benchmarks run linear-solvers``): the direct solvers on
  Case I's tangents;
* ``compile-modes`` (``python -m benchmarks.compile_modes``): residual and tangent per block
  with the forms compiled by NGSolve or built as C++;
* ``case1-scaling`` (``python -m benchmarks run case1-scaling [--fixed-dt S]``): Case I's
  wall per block against the unknowns, with the log-log exponents fitted here;
* ``case4-memory`` (``python -m benchmarks run case4-memory``): Case IV's peak memory per
  phase at the paper's mesh size;
* ``case1-window`` (``python -m benchmarks run case1-window``): the same steps from a
  checkpoint per solver configuration;
* ``case1-cost`` (``python -m benchmarks run case1-cost``): cost per call of each solver
  operation and its projection on a whole run;
* ``solvers-3d`` (``python -m benchmarks.solvers_3d``): direct against Krylov solvers
  per block on the tangents of the 3D kidney solid, with the fitted exponents;
* ``kidney-3d`` (``python -m benchmarks.kidney_3d``): whole runs of the shipped 3D kidney
  scene against the mesh size (rendered by ``benchmarks.kidney_3d.render``);
* ``step-threads`` (``python -m benchmarks.step_threads``): Case I per size with the BLAS
  pools threaded or not and the steps under the TaskManager or not (rendered by
  ``benchmarks.step_threads.render``);
* tables of runs, one row each (:func:`render_runs`, columns in :data:`COLUMNS`):
  ``whole-runs`` (``python -m benchmarks.whole_runs``: whole runs at the paper's
  resolution), ``time-resolution`` (``python -m benchmarks.time_convergence ... --record
  LABEL``: Case I's max d against mesh and time resolution), ``step-predictor``
  (``python -m benchmarks.step_predictor``) and ``scheme-cost``
  (``python -m benchmarks.scheme_cost``).
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"

STANDARD = ("config", "wall_median_s", "wall_min_s", "wall_max_s", "error", "steps")


def machine() -> str:
    """The machine line of a record: architecture, cores, RAM, Python and NGSolve."""
    import os
    import platform

    import ngsolve

    return (f"{platform.machine()}, {os.cpu_count()} cores, "
            f"{os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES') / 1024 ** 3:.0f} GB "
            f"RAM, Python {platform.python_version()}, NGSolve {ngsolve.__version__}")


def context() -> dict:
    """What a new record stores about its run besides the data: machine, date, the code's
    commit and the load average on the cores when the record is written."""
    import os
    import subprocess
    from datetime import date

    try:
        code = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, text=True,
                              capture_output=True, check=False).stdout.strip()
    except OSError:
        code = ""
    return {"machine": machine(), "date": date.today().isoformat(), "code": code,
            "load": round(os.getloadavg()[0], 1)}


def write(name: str, rec: dict, results: Path = RESULTS) -> Path:
    """Store ``rec`` as ``results/<name>.json`` and render the page (``main([])``)."""
    results.mkdir(parents=True, exist_ok=True)
    path = Path(results) / f"{name}.json"
    path.write_text(json.dumps(rec, indent=1) + "\n")
    main(["--results", str(results)])
    return path


def write_rows(name: str, rows: list, replaces, new: dict, update: dict | None = None,
               results: Path = RESULTS) -> Path:
    """Put ``rows`` into the record ``name`` (``new`` when there is none yet) in place of its
    rows for which ``replaces(row)`` holds, update its fields by ``update``, then store it and
    render the page (:func:`write`): a record of runs made one command at a time."""
    path = Path(results) / f"{name}.json"
    rec = json.loads(path.read_text()) if path.exists() else {**new, "rows": []}
    rec.update(update or {})
    rec["rows"] = [r for r in rec["rows"] if not replaces(r)] + list(rows)
    return write(name, rec, results)


def _conditions(rec: dict) -> str:
    """The run's conditions: the code it ran, the load on the machine, stated conditions, and
    for a record made from an earlier page, where its values come from."""
    parts = []
    if rec.get("code"):
        parts.append(f"code at {rec['code']}")
    if rec.get("load") is not None:
        parts.append(f"load average {rec['load']:g} when written")
    if rec.get("conditions"):
        parts.append(rec["conditions"])
    line = "; ".join(parts)
    line = (line[0].upper() + line[1:] + ".") if line else ""
    if rec.get("provenance"):
        which = ("the stored runs of the commands above" if len(
            {r.get("command") for r in rec.get("rows", [])} - {None}) > 1
            else "that command's stored run")
        line += (" " if line else "") + (f"The values are from {which} (the record was made "
                                         "from the page's earlier table).")
    return line


def _table(head: list, rows: list) -> list:
    """Markdown table lines: a header of ``head`` and one line per row of cells."""
    return (["| " + " | ".join(head) + " |", "| --- " * len(head) + "|"]
            + ["| " + " | ".join(f"{c}" for c in r) + " |" for r in rows])


def _page(*parts) -> str:
    """Paragraphs (strings, or lists of lines such as tables) joined by blank lines; empty
    parts left out, trailing blanks stripped."""
    out = []
    for part in parts:
        if part:
            out.append(part if isinstance(part, str) else "\n".join(part))
    return "\n".join(line.rstrip() for line in "\n\n".join(out).splitlines())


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

    run = rec.get("run", "Case I on the uniform 32 x 32 square")
    lines = [f"{run} (all outputs written), run alternately with "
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


def render_compile_modes(rec: dict) -> str:
    """Residual and tangent per block with the forms compiled by NGSolve or built as C++."""
    rows = {(r["mode"], r["block"]): r for r in rec["rows"]}
    table = []
    for r in rec["rows"]:
        if r["mode"] == "real":
            f = rows[("fast", r["block"])]
            table.append([r["block"], f"{r['ndof']:,}", f"{f['apply']:.4f}", f"{r['apply']:.4f}",
                          f"{f['apply'] / r['apply']:.1f}", f"{f['tangent']:.4f}",
                          f"{r['tangent']:.4f}", f"{f['tangent'] / r['tangent']:.1f}"])
    build = {r["mode"]: r["build"] for r in rec["rows"]}
    return _page(
        f"One residual evaluation (`Apply`) and one tangent (`AssembleLinearization`) per block "
        f"of Case I at {rec['n']} x {rec['n']} cells, forms compiled by NGSolve "
        f"(`compile=\"fast\"`) or built as C++ (`compile=\"real\"`), same process and state "
        f"(t = 0, dt = {rec['dt']:g} s); medians of {rec['repeats']}.",
        f"Command: `{rec['command']}`; machine: {rec['machine']}. {_conditions(rec)}",
        _table(["block", "unknowns", "Apply fast [s]", "Apply real [s]", "ratio",
                "tangent fast [s]", "tangent real [s]", "ratio"], table),
        f"Simulation build (spaces, forms, initial data): fast {build['fast']:.1f} s, real "
        f"{build['real']:.1f} s (the C++ build of every form).")


def render_case1_scaling(rec: dict) -> str:
    """Case I's wall per block against the unknowns, and the fitted log-log exponents."""
    from .scaling import _fits

    rows = rec["rows"]
    table = []
    for r in rows:
        nf = max(r["mech_factorizations"], 1)
        table.append([
            r["n"], f"{r['dofs_total']:,}",
            f"{r['tp_dofs']:,} / {r['mech_dofs']:,} / {r['dam_dofs']:,}",
            f"{r['wall_median_s']:.1f} ({r['wall_min_s']:.1f}-{r['wall_max_s']:.1f})",
            f"{r['build_s']:.1f}", f"{r['steps']} ({r['step_retries']})",
            f"{r['substeps']} ({r['substep_retries']})",
            f"{r['tp_solve_s']:.1f}, {r['per_substep_s']:.3f}",
            f"{r['mech_solve_s']:.1f}, {r['mech_iterations']}, {r['mech_factorizations']}",
            f"{r['mech_linearize_s'] / nf:.2f} + {r['mech_factorize_only_s'] / nf:.2f}",
            f"{r['dam_solve_s']:.1f}, {r['dam_iterations']}", f"{r['other_s']:.1f}",
            f"{r['per_step_s']:.2f}", f"{r['peak_rss_gb']:.2f}", r["threaded"]])
    fits = _fits(rows)
    unit = [v for k, v in fits.items() if " per " in k and not k.startswith("wall")]
    reps = ", ".join(f"{r['n']}$^2$: {r['repeats']}" for r in rows)
    steps = sorted({r["steps"] for r in rows})
    stem = "case1-scaling" + (f"-fixed{rec['fixed_dt']:g}" if rec["fixed_dt"] > 0 else "")
    return _page(
        f"{rec['description']}.",
        f"Command: `{rec['command']}`; machine: {rec['machine']}; medians of runs per size "
        f"({reps}). {_conditions(rec)}",
        _table(["N", "dofs total", "(T,phi) / mech / damage dofs", "wall median [s] (min-max)",
                "build [s]", "steps (retries)", "substeps (failed)",
                "(T,phi) wall, per substep [s]", "mech wall [s], its, facts",
                "mech lin + fact per fact [s]", "damage wall [s], its", "other [s]",
                "per step [s]", "peak RSS [GB]", "threaded"], table),
        fits and "Fitted exponents (log-log least squares over the sizes above; "
                 "`python -m benchmarks.scaling replot END_TIME [STEM]` recomputes them with "
                 "the CSV and PNG from the runs):",
        fits and _table(["quantity", "exponent"], [[k, f"{v:.2f}"] for k, v in fits.items()]),
        unit and f"Per unit of work (substep, Newton iteration, factorization) the "
                          f"exponents are {min(unit):.2f}-{max(unit):.2f}"
                          + ("." if len(steps) == 1 else
                             f"; the sizes take {', '.join(str(r['steps']) for r in rows)} "
                             f"accepted steps over the same {rec['end_time']:g} s, so the "
                             "exponent of the whole run's wall is not a cost per unknown."),
        f"Files: `benchmarks/results/{stem}.{{csv,png}}`, every run in `{stem}-raw.json`.")


def render_case4_memory(rec: dict) -> str:
    """Case IV's peak resident memory and wall after each phase of one fresh process."""
    r = rec
    stopped = r.get("stopped_step") or {}
    how = ""
    if "step_timed_out_after_s" in r:
        how = (f"; the worker took longer than {r['step_timed_out_after_s']:g} s and was "
               "stopped in the first step" + (", so the last phase is one mechanics assembly "
                                              "+ factorization instead"
                                              if r["phase"] == "factorize" else ""))
    rows = [["interpreter + imports", "-", f"{r['rss_start_gb']:.2f}"],
            ["meshing (kidney_mesh)", f"{r['mesh_s']:.1f}", f"{r['rss_mesh_gb']:.2f}"]]
    if "case_s" in r:
        rows += [["case4(): mesh again + initial phi distance field", f"{r['case_s']:.1f}",
                  f"{r['rss_case_gb']:.2f}"],
                 ["Simulation(): spaces, forms, initial data", f"{r['build_s']:.1f}",
                  f"{r['rss_build_gb']:.2f}"]]
    if r["phase"] == "step":
        rows.append([f"first time step (dt = {r['step_dt']:.4g} s, {r['substeps']} substeps, "
                     f"Newton its {r['newton_iterations']}, {r['factorizations']} "
                     f"factorizations, {r['passes']} passes, {r['step_retries']} retries)",
                     f"{r['step_s']:.1f}", f"{r['rss_step_gb']:.2f}"])
    elif r["phase"] == "factorize":
        rows.append([f"one mechanics assembly ({r['linearize_s']:.1f} s) + "
                     f"{r.get('inverse', 'sparsecholesky')} factorization "
                     f"({r['factorize_s']:.1f} s)", f"{r['step_s']:.1f}",
                     f"{r['rss_step_gb']:.2f}"])
    if "step_running_s" in stopped:
        rows.append([f"first time step, stopped after {stopped['step_running_s']:.0f} s (last "
                     f"progress report)", f"> {stopped['step_running_s']:.0f}",
                     f">= {stopped['rss_step_gb']:.2f}"])
    blocks = stopped.get("blocks") or r.get("blocks") or {}
    dofs = ", ".join(f"{k} {v['ndof']:,}" for k, v in r.get("dofs", {}).items())
    return _page(
        f"Case IV (`case4(maxh=L_R/{r['divisor']:g})`) at the paper's mesh size, in one fresh "
        "process: peak resident memory (`ru_maxrss`) after each phase (cumulative peaks) and "
        "the wall of each phase.",
        f"Command: `{r['command']}`; machine: {r['machine']}; one run{how}. {_conditions(r)}",
        f"Mesh: {r['ne']:,} triangles, {r['nv']:,} vertices"
        + (f"; dofs per block: {dofs}; threaded: {r['threaded']}." if dofs else "."),
        _table(["phase", "wall [s]", "peak RSS after [GB]"], rows),
        blocks and "Per block in the first step: " + "; ".join(
            f"{k}: wall {v['solve_s']:.1f} s, {v['iterations']} its, {v['factorizations']} "
            f"factorizations ({v['factorize_s']:.1f} s incl. {v['linearize_s']:.1f} s "
            "assembly)" for k, v in blocks.items()) + ".")


def render_case1_window(rec: dict) -> str:
    """The same steps of Case I from a checkpoint per solver configuration."""
    rows = rec["rows"]
    r0 = rows[0]
    table = [[r["config"], f"{r['wall_median_s']:.1f} ({r['wall_min_s']:.1f}-"
              f"{r['wall_max_s']:.1f})", f"{r0['wall_median_s'] / r['wall_median_s']:.2f}x",
              " / ".join(str(r["iterations"].get(b, 0)) for b in
                         ("thermal+freezing", "mechanics", "damage")),
              r["factorizations"], f"{r['d_max']:.10g}"] for r in rows]
    return _page(
        f"Case I at {r0['n']}^2, {rec['steps']} steps from the checkpoint at t = "
        f"{r0['t_start']:.4g} s (to {r0['t_end']:.4g} s, {r0['substeps']} (T, phi) substeps), "
        "after one warm-up step; each run in a fresh process; parts of the solver switched "
        "off again in the worker only; \"vs first\": the first configuration's wall over "
        "the row's.",
        f"Command: `{rec['command']}`; machine: {rec['machine']}; medians of "
        f"{rec['repeats']} runs. {_conditions(rec)}",
        _table(["configuration", "wall median [s] (min-max)", "vs first",
                "Newton its (T,phi) / mech / damage", "factorizations", "max d"], table))


def render_case1_cost(rec: dict) -> str:
    """Cost per call of each solver operation per block, and its projection on a whole run."""
    from .cost_model import projection, unit_costs

    runs = rec["runs"]
    r0 = runs[0]
    costs = unit_costs(runs)
    table = []
    for name, c in costs.items():
        k, cost = c["calls"], c["cost"]
        table.append([name, f"{c['ndof']:,}", c["unit"],
                      f"{k['iterations']:.2f} / {k['applies']:.2f} / {k['factorizations']:.2f} "
                      f"/ {k['history_updates']:.2f}", f"{cost['apply']:.3f}",
                      *((f"{cost['assembly']:.3f}", f"{cost['factorization']:.3f}")
                        if k["factorizations"] else ("–", "–")),
                      f"{cost['history']:.3f}" if k["history_updates"] else "–",
                      f"{c['other']:.3f}", f"{c['wall']:.3f}"])
    parts = [
        f"Case I at {r0['n']}^2, {rec['steps']} steps from the checkpoint at t = "
        f"{r0['t_start']:.4g} s (to {r0['t_end']:.4g} s: {r0['substeps']} (T, phi) substeps, "
        f"{r0['passes']} staggered passes, {r0['retries']} retried steps), after one warm-up "
        "step, each repeat in a fresh process; operations timed by wrappers in the worker "
        "(benchmarks/cost_model.py). Calls are per unit of work ((T, phi): substep; "
        "mechanics, damage: staggered pass; the units of retried attempts included); costs "
        "are medians over the repeats of the mean per call; \"other\" (back-solves, norms, "
        "predictors, boundary data) and the block's wall are per unit.",
        f"Command: `{rec['command']}`; machine: {rec['machine']}; {rec['repeats']} runs, "
        f"window wall median {statistics.median(r['wall_s'] for r in runs):.1f} s, max d "
        f"{r0['d_max']:.10g}. {_conditions(rec)}",
        _table(["block", "unknowns", "unit", "per unit: Newton its / residuals / "
                "factorizations / psi_0 updates", "apply [s]", "tangent assembly [s]",
                "numeric factorization [s]", "psi_0 update [s]", "other per unit [s]",
                "wall per unit [s]"], table)]
    s = rec.get("summary")
    if s:
        proj = projection({name: c["wall"] for name, c in costs.items()}, s)
        units = {"substep": s["substeps"], "pass": s["passes"]}
        rows = [[name, f"{units[c['unit']]} {c['unit']}{'es' if c['unit'] == 'pass' else 's'}",
                 f"{proj[name][0]:.0f}", f"{proj[name][1]:.0f}",
                 f"{proj[name][1] / proj[name][0]:.2f}"] for name, c in costs.items()]
        projected, measured = (sum(v[i] for v in proj.values()) for i in (0, 1))
        rows.append(["all blocks", "", f"{projected:.0f}", f"{measured:.0f}",
                     f"{measured / projected:.2f}"])
        parts += [f"Projection on the whole run of `{rec['summary_path']}` ({s['steps']} "
                  f"steps, {s['substeps']} substeps, {s['passes']} passes, {s['retries']} "
                  f"retries; its time stepping {s['step_wall']:.0f} s):",
                  _table(["block", "units", "projected [s]", "measured [s]",
                          "measured / projected"], rows)]
    return _page(*parts)


def render_solvers_3d(rec: dict) -> str:
    """Direct and Krylov solvers per block of the 3D kidney solid, against the unknowns."""
    from .solvers_3d import converged
    from .solvers_3d import fits as fit

    rows = rec["rows"]
    states = rec["states"]

    def done(r):
        return converged(r, rec["tolerance"], rec["maxiter"])

    # (ne, block) -> the direct solver's setup + solve, and its Update() + solve
    cost, recost = {}, {}
    for r in rows:
        if r["kind"] == "direct" and r.get("setup_s") is not None:
            cost[(r["ne"], r["block"])] = r["setup_s"] + r["solve_s"]
            if r["update_s"] is not None:
                recost[(r["ne"], r["block"])] = r["update_s"] + r["solve_s"]

    def ratio(r, ref):
        key = (r["ne"], r["block"])
        return (f"{ref[key] / (r['setup_s'] + r['solve_s']):.2g}x"
                if done(r) and key in ref and r["setup_s"] + r["solve_s"] > 0 else "–")

    table = []
    for r in rows:
        table.append([
            f"{r['ne']:,}", f"{r['block']} ({r['free']:,})", r["config"],
            *((f"{r['setup_s']:.3g}", _n(r["update_s"], ".3g"), f"{r['solve_s']:.3g}",
               r["iterations"] if r["kind"] != "direct" else "–", f"{r['residual']:.1e}",
               f"{r['memory_mb']:.0f}", _n(r["factor_nnz"]), f"{r['assembly_s']:.3g}",
               ratio(r, cost), ratio(r, recost))
              if r.get("setup_s") is not None
              else (f"failed: {r['error']}", *["–"] * 10))])
    largest = max(s["ne"] for s in states)
    best = []
    for block in dict.fromkeys(r["block"] for r in rows):
        ok = [r for r in rows if r["ne"] == largest and r["block"] == block and done(r)]
        if not ok or (largest, block) not in cost:
            continue
        top = min(ok, key=lambda r: r["setup_s"] + r["solve_s"])
        t = top["setup_s"] + top["solve_s"]
        best.append(f"{block}: {top['config']}"
                    + ("" if top["kind"] == "direct" else
                       f", {cost[(largest, block)] / t:.2g}x faster than the direct solver's "
                       "factorization + solve"
                       + (f" and {recost[(largest, block)] / t:.2g}x faster than its "
                          "refactorization + solve" if (largest, block) in recost else "")))
    fits = fit(rows, rec["tolerance"], rec["maxiter"])
    return _page(
        f"The 3D kidney solid (`kidney_solid_mesh`, L_R = 10 mm) with Case IV's material and "
        f"data, {states[0]['steps_before']} steps from t = 0, then in the next step the first "
        "Newton solve of each block is intercepted and its tangent system A x = r (the "
        "residual at that state and time) solved by each configuration in one process. "
        "Setup: a direct solver's first factorization (\"Update\": its refactorization in "
        "place, what Newton does on later tangents); a preconditioner's construction, for "
        "one built from the element matrices during the tangent's assembly (bddc, h1amg) "
        "the extra time of that assembly over a plain one measured just before it. Krylov "
        f"solves to the relative tolerance {rec['tolerance']:g} in the method's own norm, "
        f"at most {rec['maxiter']} iterations; \"residual\" is the true |r - A x| / |r| on the "
        "free dofs; memory is the growth of the resident set while the object is built and "
        "held. \"vs direct\": the direct solver's setup + solve over the row's, \"vs "
        "Update\": the direct solver's Update + solve over the row's setup + solve, for rows "
        f"that reached the tolerance (true residual within 10x). Medians of {rec['repeats']}"
        " (a configuration that hits the iteration cap is run once); "
        f"{rec['threads']} thread(s).",
        f"Command: `{rec['command']}`; machine: {rec['machine']}; whole benchmark "
        f"{rec['wall_s']:.0f} s. {_conditions(rec)}",
        _table(["maxh [m]", "tetrahedra", "vertices", "t measured [s]", "frozen fraction",
                "max d"],
               [[f"{s['maxh']:g}", f"{s['ne']:,}", f"{s['nv']:,}", f"{s['t_measured']:.4g}",
                 f"{s['frozen_fraction']:.2f}", f"{s['d_max']:.3f}"] for s in states]),
        _table(["tetrahedra", "block (free dofs)", "configuration", "setup [s]",
                "Update [s]", "solve [s]", "its", "residual", "memory [MB]", "factor nnz",
                "tangent assembly [s]", "vs direct", "vs Update"], table),
        fits and "Exponent of setup + solve against the block's free dofs (log-log least "
                 "squares over the sizes at which the configuration reached the tolerance):",
        fits and _table(["block", "configuration", "exponent", "sizes"],
                        [[b, c, f"{e:.2f}", n] for (b, c), (e, n) in fits.items()]),
        best and f"Fastest configuration at the tolerance on the largest mesh "
                 f"({largest:,} tetrahedra), setup + solve: " + "; ".join(best) + ".")


def _n(v, fmt=",") -> str:
    """``v`` formatted by ``fmt``, or a dash for a value not measured (None)."""
    return "–" if v is None else format(v, fmt)


def _duration(seconds: float) -> str:
    """``1,914 s (31 min 54 s)``; from an hour on, ``3,788 s (1 h 3 min)``."""
    m, sec = divmod(round(seconds), 60)
    h, m = divmod(m, 60)
    return f"{seconds:,.0f} s (" + (f"{h} h {m} min" if h else f"{m} min {sec} s") + ")"


def _blocks(values, fmt=",") -> str:
    """Per-block values (thermal+freezing / mechanics / damage), or a dash."""
    if not values:
        return "–"
    return " / ".join(_n(values.get(b), fmt) for b in ("thermal+freezing", "mechanics",
                                                        "damage"))


#: kind -> the table's columns (header, cell of a row) of :func:`render_runs`
COLUMNS = {
    "whole-runs": [
        ("case", lambda r: r["label"]), ("code", lambda r: r["code"]),
        ("steps (retries)", lambda r: f"{r['steps']} ({r['retries']})"),
        ("substeps (retried)", lambda r: f"{r['substeps']}" + (
            "" if r["substep_retries"] is None else f" ({r['substep_retries']})")),
        ("Newton its (T,φ) / mech / damage", lambda r: _blocks(r["newton_iterations"])),
        ("time stepping [s]", lambda r: f"{r['step_wall']:,.0f}"),
        ("block walls (T,φ) / mech / damage [s]", lambda r: _blocks(r["block_wall"], ",.0f")),
        ("whole process", lambda r: _duration(r["process_wall_s"])),
        ("CPU [s]", lambda r: f"{r['cpu_s']:,.0f}"),
        ("peak RSS [GB]", lambda r: f"{r['peak_rss_gb']:.2f}"),
        ("max d", lambda r: f"{r['d_max']:.5g}")],
    "time-resolution": [
        ("run", lambda r: r["label"]), ("N", lambda r: r["n"]),
        ("largest substep H [s]", lambda r: f"{r['substep']:g}"),
        ("d increment per step", lambda r: f"{r['d_target']:g}"),
        ("steps", lambda r: r["steps"]), ("substeps", lambda r: r["substeps"]),
        *((f"max d at {t} s" if t == "0.5" else f"at {t} s",
           lambda r, t=t: _n(r["d_at"].get(t), ".5f")) for t in ("0.5", "1", "3")),
        ("wall [s]", lambda r: f"{r['wall']:,.0f}")],
    "step-predictor": [
        ("run", lambda r: f"{r['label']}, {'on' if r['predictor'] else 'off'}"),
        ("mechanics its", lambda r: f"{r['newton_iterations']['mechanics']:,}"),
        ("mechanics factorizations", lambda r: r["block_factorizations"]["mechanics"]),
        ("mechanics wall [s]", lambda r: _n(r["block_wall_s"]["mechanics"], ".1f")),
        ("max d", lambda r: f"{r['d_max']:.10g}")],
    "scheme-cost": [
        ("scheme", lambda r: r["config"]),
        ("wall median [s] (runs)", lambda r: f"{statistics.median(r['walls']):.1f} ("
                                             + ", ".join(f"{w:.1f}" for w in r["walls"]) + ")"),
        ("steps", lambda r: r["steps"]), ("substeps", lambda r: r["substeps"]),
        ("max d", lambda r: f"{r['d_max']:.6f}")],
}


def _scheme_cost_ratio(rec: dict) -> str:
    """The second configuration's median wall over the first's, against the runs' spread."""
    med = [statistics.median(r["walls"]) for r in rec["rows"]]
    spread = max(abs(w / m - 1.0) for r, m in zip(rec["rows"], med) for w in r["walls"])
    return (f"{rec['rows'][1]['config']} over {rec['rows'][0]['config']}: ratio of the median "
            f"walls {med[1] / med[0]:.2f}; the runs lie within ±{100 * spread:.0f} % of their "
            "medians.")


def _row_conditions(rec: dict) -> str:
    """One line per row that states its own conditions."""
    return "\n".join(f"* {r['label']}: {r['conditions']}." for r in rec["rows"]
                      if r.get("conditions"))


def _time_resolution_spread(rec: dict) -> str:
    """The spread of max d over the time resolutions on the finest mesh, and the change of
    max d per mesh halving at the first row's time resolution."""
    rows = rec["rows"]
    finest = max(r["n"] for r in rows)
    spread = []
    for t in rows[0]["d_at"]:
        d = [r["d_at"][t] for r in rows if r["n"] == finest and r["d_at"].get(t) is not None]
        if len(d) > 1:
            spread.append(f"±{50 * (max(d) - min(d)) / (sum(d) / len(d)):.0f} % at {t} s")
    ref = {k: rows[0][k] for k in ("substep", "d_target")}
    last = list(rows[0]["d_at"])[-1]
    mesh = sorted((r["n"], r["d_at"][last]) for r in rows
                  if all(r[k] == v for k, v in ref.items()) and r["d_at"].get(last) is not None)
    out = []
    if spread:
        out.append(f"At {finest}² the time resolutions give max d within " + ", ".join(spread)
                   + " of their mean.")
    if len(mesh) > 2:
        out.append(f"At the time resolution of the first row, max d at {last} s changes by "
                   + ", ".join(f"{b[1] - a[1]:+.3f}" for a, b in zip(mesh, mesh[1:]))
                   + " per halving of the mesh size ("
                   + ", ".join(f"{n}²: {d:.3f}" for n, d in mesh) + ").")
    return " ".join(out)


#: kind -> a paragraph after the table, computed from the record
AFTER = {"scheme-cost": _scheme_cost_ratio, "whole-runs": _row_conditions,
         "time-resolution": _time_resolution_spread}


def render_runs(rec: dict) -> str:
    """A table of runs, one row each, with the columns :data:`COLUMNS` gives its kind: the
    description, the command(s) (the rows' own when each row is one command) and the
    machine, then the table and what :data:`AFTER` computes from it."""
    commands = list(dict.fromkeys(r["command"] for r in rec["rows"] if "command" in r))
    cols = COLUMNS[rec["kind"]]
    return _page(
        f"{rec['description']}" + (":" if commands else "."),
        commands and ["    " + c for c in commands],
        ("Machine" if commands else f"Command: `{rec['command']}`; machine")
        + f": {rec['machine']}. {_conditions(rec)}",
        _table([h for h, _ in cols], [[cell(r) for _, cell in cols] for r in rec["rows"]]),
        AFTER.get(rec["kind"], lambda r: "")(rec))


def render_step_threads(rec: dict) -> str:
    """Case I per thread configuration (:func:`benchmarks.step_threads.render`)."""
    from .step_threads import render

    return render(rec)


def render_kidney_3d(rec: dict) -> str:
    """Whole runs of the 3D kidney scene (:func:`benchmarks.kidney_3d.render`)."""
    from .kidney_3d import render

    return render(rec)


RENDERERS = {"work-precision": render_work_precision, "mkl-gain": render_mkl_gain,
             "linear-solvers": render_linear_solvers, "compile-modes": render_compile_modes,
             "case1-scaling": render_case1_scaling, "case4-memory": render_case4_memory,
             "case1-window": render_case1_window, "case1-cost": render_case1_cost,
             "solvers-3d": render_solvers_3d, "kidney-3d": render_kidney_3d,
             "step-threads": render_step_threads,
             **{kind: render_runs for kind in COLUMNS}}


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


def sections_without_records(text: str) -> list:
    """The ``## `` headings of ``text`` whose section holds no ``<!-- results:NAME -->``
    marker (a table not rendered from a record)."""
    parts = re.split(r"(?m)^(?=## )", text)[1:]
    return [part.splitlines()[0] for part in parts if "<!-- results:" not in part]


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
        bare = sections_without_records(new)
        if bare:
            print(f"{page}: sections without a record: {', '.join(bare)}", file=sys.stderr)
        if new != text:
            print(f"{page}: out of date; run python -m benchmarks report", file=sys.stderr)
        return 1 if bare or new != text else 0
    if new != text:
        page.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
