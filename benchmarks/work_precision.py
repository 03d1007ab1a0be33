"""Case I's max d and crack energy against run time: uniform, edge-graded and front-adaptive
meshes, each on a sequence of levels, timed in one run of this command.

    python -m benchmarks.work_precision run [--end-time 0.5 | --whole] [--threads 1] [--out benchmarks/results]
    python -m benchmarks.work_precision report [--end-time 0.5 | --whole] [--out benchmarks/results] [--write docs/accuracy.md]

Two set-ups (``SETUPS``): a window ``--end-time T`` of the whole sample on the levels of
``LEVELS["window"]``, or ``--whole``: the whole run (Case I's end, 34.2 s) on the symmetric
quarter (which gives the whole sample's answer, ``tests/test_quarter_symmetry.py``) on the
levels of ``LEVELS["whole"]``, the default 128² among them.

``run`` runs every (method, level) that is not yet stored, one after the other in this
process, and stores one JSON record per run in ``<out>/work-precision-case1-<T>s/`` (a
killed run resumes). Times are only compared within one ``run``: the records carry its
``batch`` id, and ``report`` uses the newest complete batch. The cost is the process's CPU
time (all threads), which other jobs on a shared machine disturb far less than the wall
time; both are stored.

``report`` compares max d and Gamma at the end with a reference:

* a window: the Richardson limit of max d of the finest graded levels found in
  ``<out>/case1-diagnosis/`` (``python -m benchmarks.accuracy diagnose --grid full`` and
  ``--grid fine``) at the window's end (those runs store max d only);
* the whole run: Case I's reference of ``python -m benchmarks.case1_reference``
  (``<out>/case1-reference.json``: max d and Gamma, each with its estimated error).

It writes ``work-precision-case1-<T>s.json`` (errors and ratios) and the figure
``work-precision-case1-<T>s.png``, and prints the table (with ``--write PAGE``: puts it
between the page's ``<!-- accuracy:work-precision[-whole] -->`` markers and copies the
figure to its ``figures/`` folder).

All runs use the case's default time-step control (the front increment 0.2); the time
error of that control is measured separately (``python -m benchmarks.accuracy diagnose
--grid time``, and the time correction of ``case1_reference``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
import uuid
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: set-up -> method -> levels: cells per side of the whole square (uniform, graded quads,
#: beta 1.5) or the front cell size [m] of the adaptive triangles (base: 16 x 16 graded, cut
#: in triangles)
LEVELS = {"window": {"uniform": (16, 32, 64), "graded": (16, 32, 64),
                     "adaptive": (400e-6, 200e-6, 100e-6)},
          "whole": {"uniform": (32, 64, 128), "graded": (32, 64, 128),
                    "adaptive": (400e-6, 200e-6, 100e-6)}}
#: set-up -> the cost unit: the (method, level) whose CPU time the others are divided by
BASE_RUN = {"window": ("graded", 16), "whole": ("graded", 128)}
GRADING = 1.5
ADAPTIVE_BASE = 16
#: Case I's end time [s] (paper 5.1), the whole run's
WHOLE_END = 34.2


def _setup(end: float) -> str:
    return "whole" if abs(end - WHOLE_END) <= 1e-9 * WHOLE_END else "window"


def _folder(out: Path, end: float) -> Path:
    return out / f"work-precision-case1-{end:g}s"


def _key(method: str, level) -> str:
    return f"{method}_{level:g}"


def _crack_energy(sim) -> float:
    """Gamma of the current state, as series.csv gives it."""
    from ngcryo.output import SeriesRecorder

    return SeriesRecorder(sim).values()["crack_energy"]


def one_run(method: str, level, end: float, quarter: bool = False) -> dict:
    """Case I to ``end`` with ``method`` at ``level`` (on the symmetric quarter if
    ``quarter``): max d, Gamma, cells, steps, wall and CPU time."""
    from ngsolve import TaskManager

    from ngcryo import Simulation
    from ngcryo.adaptivity import AdaptiveRun, AdaptOptions
    from ngcryo.cases import L_R, case1
    from ngcryo.geometry import square_mesh

    t0, cpu0 = time.perf_counter(), time.process_time()
    cells = []
    with TaskManager():
        if method == "adaptive":
            case = case1(n=ADAPTIVE_BASE, grading=GRADING, quarter=quarter, end_time=end)
            base = square_mesh(L_R, n=ADAPTIVE_BASE, grading=GRADING, quads=False,
                               quarter=quarter)
            runner = AdaptiveRun(dataclasses.replace(case.scene, mesh=base),
                                 AdaptOptions(h_front=float(level)))
            for _ in runner.steps():
                cells.append(runner.sim.mesh.ne)
            sim = runner.sim
            adaptations = len(runner.adaptations)
            adapt_wall = float(sum(a.wall for a in runner.adaptations))
            history_change = max((abs(a.max_history_change) for a in runner.adaptations),
                                 default=0.0)
        else:
            case = case1(n=int(level), grading=GRADING if method == "graded" else 0.0,
                         quarter=quarter, end_time=end)
            sim = Simulation(case.scene)
            for _ in sim.steps():
                cells.append(sim.mesh.ne)
            adaptations, adapt_wall, history_change = 0, 0.0, 0.0
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    return {"method": method, "level": level, "end_time": end, "quarter": quarter,
            "d_max": float(np.max(sim.store.gf["d"].vec.FV().NumPy())),
            "crack_energy": _crack_energy(sim), "steps": sim.step_count,
            "cells_mean": float(np.mean(cells)), "cells_max": int(np.max(cells)),
            "adaptations": adaptations, "adaptation_wall": adapt_wall,
            "max_history_change": history_change, "wall": wall, "cpu": cpu}


def run(end: float, out: Path, threads: int = 1) -> None:
    from ngsolve import SetNumThreads

    SetNumThreads(threads)
    setup = _setup(end)
    folder = _folder(out, end)
    folder.mkdir(parents=True, exist_ok=True)
    batch_file = folder / "batch"
    batch = batch_file.read_text().strip() if batch_file.exists() else uuid.uuid4().hex[:8]
    batch_file.write_text(batch)
    for method, levels in LEVELS[setup].items():
        for level in levels:
            path = folder / f"{_key(method, level)}.json"
            if path.exists():
                continue
            result = dict(one_run(method, level, end, quarter=setup == "whole"),
                          batch=batch, threads=threads)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(result))
            tmp.replace(path)
            print(f"{method:9s} {level:<8g} max d {result['d_max']:.5f}  Gamma "
                  f"{result['crack_energy']:.4e}  cells {result['cells_mean']:.0f}  "
                  f"steps {result['steps']}  wall {result['wall']:.0f} s", flush=True)
    batch_file.unlink()  # the batch is complete: the next run starts a new one


def reference(out: Path, end: float) -> dict:
    """The reference at ``end``: quantity (``d_max``, ``crack_energy``) -> its ``limit``,
    ``relative_error`` (None where unknown) and the text saying where it comes from
    (module notes)."""
    if _setup(end) == "whole":
        return whole_reference(out)
    return {"d_max": window_reference(out, end)}


def whole_reference(out: Path) -> dict:
    """Case I's whole-run reference of ``python -m benchmarks.case1_reference``."""
    path = out / "case1-reference.json"
    if not path.exists():
        raise SystemExit(f"reference: {path} is missing: run python -m benchmarks.case1_reference")
    quantities = json.loads(path.read_text())["quantities"]
    ref = {}
    for key, name in (("d_max", "d_max"), ("crack_energy", "gamma")):
        q = quantities[name]
        levels = ", ".join(f"{n}²" for n in sorted(q["levels"], key=int))
        ref[key] = {"limit": q["reference"], "relative_error": q["relative_error"],
                    "source": f"{q['reference']:.5g} ± {100 * q['relative_error']:.1f} % "
                              f"(`python -m benchmarks.case1_reference`: graded quarters "
                              f"{levels} with the time correction)"}
    return ref


def window_reference(out: Path, end: float) -> dict:
    """Richardson limit of max d at ``end`` from the finest three graded levels stored by
    ``python -m benchmarks.accuracy diagnose --grid full`` and ``--grid fine`` (the finest
    on the symmetric quarter)."""
    from ngcryo.convergence import richardson

    diag = out / "case1-diagnosis"
    by_n = {}
    for path in sorted(diag.glob("pressure-graded*_n*_t*.json")):
        data = json.loads(path.read_text())
        if data["variant"] not in ("pressure, graded", "pressure, graded, quarter") or \
                data["end_time"] + 1e-12 < end or data.get("time_factor", 1.0) != 1.0:
            continue
        t = np.array([s[0] for s in data["series"]])
        d = np.array([s[1] for s in data["series"]])
        lands = abs(data["end_time"] - end) <= 1e-9 * end  # (a run that ends at ``end``
        if lands or data["n"] not in by_n or not by_n[data["n"]][2]:  # is preferred)
            by_n[data["n"]] = (float(np.interp(end, t, d)), path.name, lands)
    if len(by_n) < 3:
        raise SystemExit(f"reference: need three graded levels to t = {end:g} s in {diag}")
    finest = sorted(by_n)[-3:]
    values = [by_n[n][0] for n in finest]
    est = richardson(values)
    spread = abs(values[-1] - values[-2]) / abs(est["limit"])
    source = (f"Richardson limit {est['limit']:.5f} of graded {finest} (order "
              f"{est['order'] or float('nan'):.2f}; the last change of that sequence is "
              f"{100 * spread:.1f} % of it, so errors below that are not resolved)")
    return {"levels": finest, "values": values, "files": [by_n[n][1] for n in finest],
            **est, "relative_error": None, "source": source}


#: quantity -> (table column, axis label)
QUANTITIES = {"d_max": ("max d", "max d"), "crack_energy": ("Γ [J/m]", "Γ")}


def report(end: float, out: Path) -> str:
    from ngcryo.io.plots import figure, save_figure

    setup = _setup(end)
    levels = LEVELS[setup]
    folder = _folder(out, end)
    records = [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))]
    if not records:
        raise SystemExit(f"no records in {folder}: run python -m benchmarks.work_precision run")
    batches = {}
    for r in records:
        batches.setdefault(r["batch"], []).append(r)
    complete = [b for b in batches.values() if len(b) == sum(len(v) for v in levels.values())]
    records = complete[-1] if complete else max(batches.values(), key=len)
    ref = reference(out, end)
    base_method, base_level = BASE_RUN[setup]
    base = next((r["cpu"] for r in records if r["method"] == base_method
                 and r["level"] == base_level), records[0]["cpu"])
    order = {m: k for k, m in enumerate(levels)}
    records = sorted(records, key=lambda r: (order.get(r["method"], 99),
                                             r["level"] if r["method"] != "adaptive"
                                             else -r["level"]))
    rows = [dict(r, time_ratio=r["cpu"] / base,
                 **{f"error_{q}" if q != "d_max" else "error":
                    (r[q] - ref[q]["limit"]) / ref[q]["limit"] for q in ref})
            for r in records]
    single = list(ref) == ["d_max"]
    header = ["method", "level", "cells (mean)", "steps"]
    for q in ref:
        header += [QUANTITIES[q][0], "error vs limit" if single else f"{QUANTITIES[q][1]} error"]
    header.append(f"CPU time (x {base_method} {base_level}²)")
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        level = f"{r['level'] * 1e6:g} µm" if r["method"] == "adaptive" else f"{r['level']}²"
        cells = [r["method"], level, f"{r['cells_mean']:.0f}", str(r["steps"])]
        for q in ref:
            error = r["error" if q == "d_max" else f"error_{q}"]
            cells += [f"{r[q]:.5f}" if q == "d_max" else f"{r[q]:.4e}", f"{100 * error:+.1f} %"]
        cells.append(f"{r['time_ratio']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    for q in ref:
        lines.append(f"\nReference: {QUANTITIES[q][1]} at t = {end:g} s, {ref[q]['source']}.")
    table = "\n".join(lines)
    (out / f"work-precision-case1-{end:g}s.json").write_text(json.dumps(
        {"end_time": end, "reference": ref["d_max"] if single else ref, "rows": rows}, indent=1))
    fig = figure((5.5 * len(ref), 4.0))[0]
    fig.clear()
    axes = fig.subplots(1, len(ref), squeeze=False)[0]
    for ax, q in zip(axes, ref):
        key = "error" if q == "d_max" else f"error_{q}"
        for method, marker in (("uniform", "o"), ("graded", "s"), ("adaptive", "^")):
            pts = sorted((r["time_ratio"], abs(r[key])) for r in rows if r["method"] == method)
            if pts:
                ax.loglog(*zip(*pts), marker=marker, label=method)
        if ref[q]["relative_error"]:
            ax.axhline(ref[q]["relative_error"], color="0.5", ls="--", lw=1,
                       label="reference's error")
        ax.set_xlabel(f"CPU time / {base_method} {base_level}² run's (same batch)")
        ax.set_ylabel(f"|{QUANTITIES[q][1]} error| at t = {end:g} s"
                      + ("" if single else " (relative)"))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    save_figure(fig, out / f"work-precision-case1-{end:g}s.png")
    return table


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.work_precision",
                                description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    for name in ("run", "report"):
        s = sub.add_parser(name)
        window = s.add_mutually_exclusive_group()
        window.add_argument("--end-time", type=float, default=0.5,
                            help="a window of the whole sample to this time [s] (default 0.5)")
        window.add_argument("--whole", action="store_true",
                            help=f"the whole run (to {WHOLE_END:g} s) on the symmetric quarter")
        s.add_argument("--out", default=str(HERE / "results"))
        if name == "report":
            s.add_argument("--write", default=None, metavar="PAGE")
        else:
            s.add_argument("--threads", type=int, default=1,
                           help="NGSolve threads (default 1: the CPU time is the cost)")
    args = p.parse_args(argv)
    if args.whole:
        args.end_time = WHOLE_END
    out = Path(args.out)
    if args.command == "run":
        run(args.end_time, out, args.threads)
    else:
        table = report(args.end_time, out)
        if args.write:
            from benchmarks.accuracy import write_tables

            marker = "work-precision" + ("-whole" if args.whole else "")
            write_tables(Path(args.write), {marker: table})
            import shutil  # the figure beside the page's others

            name = f"work-precision-case1-{args.end_time:g}s.png"
            shutil.copy(out / name, Path(args.write).parent / "figures" / name)
        else:
            print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
