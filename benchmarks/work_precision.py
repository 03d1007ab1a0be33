"""Case I's max d and crack energy against run time: uniform, edge-graded and front-adaptive
meshes, each on a sequence of levels, timed in one run of this command.

    python -m benchmarks.work_precision run [--end-time 3] [--out benchmarks/results]
    python -m benchmarks.work_precision report [--end-time 3] [--out benchmarks/results] [--write docs/accuracy.md]

``run`` runs every (method, level) of ``LEVELS`` that is not yet stored, one after the
other in this process, and stores one JSON record per run in
``<out>/work-precision-case1-<T>s/`` (a killed run resumes). Times are only compared
within one ``run``: the records carry its ``batch`` id, and ``report`` uses the newest
complete batch. The cost is the process's CPU time (all threads), which other jobs on a
shared machine disturb far less than the wall time; both are stored.

``report`` takes as the reference the Richardson limit of the finest graded levels found in
``<out>/case1-diagnosis/`` (``python -m benchmarks.accuracy diagnose --grid full`` and
``--grid fine``) at the window's end, writes ``work-precision-case1-<T>s.json`` (errors and ratios) and the figure
``work-precision-case1-<T>s.png``, and prints the table (with ``--write PAGE``: puts it
between the page's ``<!-- accuracy:work-precision -->`` markers and copies the figure to
its ``figures/`` folder).

All runs use the case's default time-step control; the time error of that control is
measured separately (``python -m benchmarks.accuracy diagnose --grid time``).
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

#: method -> levels: cells per side (uniform, graded quads, beta 1.5) or the front cell size
#: [m] of the adaptive triangles (base: 16 x 16 graded, cut in triangles)
LEVELS = {"uniform": (16, 32, 64), "graded": (16, 32, 64),
          "adaptive": (400e-6, 200e-6, 100e-6)}
GRADING = 1.5
ADAPTIVE_BASE = 16


def _folder(out: Path, end: float) -> Path:
    return out / f"work-precision-case1-{end:g}s"


def _key(method: str, level) -> str:
    return f"{method}_{level:g}"


def _crack_energy(sim) -> float:
    """Gamma of the current state, as series.csv gives it."""
    from ngcryo.output import SeriesRecorder

    return SeriesRecorder(sim).values()["crack_energy"]


def one_run(method: str, level, end: float) -> dict:
    """Case I to ``end`` with ``method`` at ``level``: max d, Gamma, cells, steps, wall."""
    from ngsolve import TaskManager

    from ngcryo import Simulation
    from ngcryo.adaptivity import AdaptiveRun, AdaptOptions
    from ngcryo.cases import L_R, case1
    from ngcryo.geometry import square_mesh

    t0, cpu0 = time.perf_counter(), time.process_time()
    cells = []
    with TaskManager():
        if method == "adaptive":
            case = case1(n=ADAPTIVE_BASE, grading=GRADING, quarter=False, end_time=end)
            base = square_mesh(L_R, n=ADAPTIVE_BASE, grading=GRADING, quads=False)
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
                         quarter=False, end_time=end)
            sim = Simulation(case.scene)
            for _ in sim.steps():
                cells.append(sim.mesh.ne)
            adaptations, adapt_wall, history_change = 0, 0.0, 0.0
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    return {"method": method, "level": level, "end_time": end,
            "d_max": float(np.max(sim.store.gf["d"].vec.FV().NumPy())),
            "crack_energy": _crack_energy(sim), "steps": sim.step_count,
            "cells_mean": float(np.mean(cells)), "cells_max": int(np.max(cells)),
            "adaptations": adaptations, "adaptation_wall": adapt_wall,
            "max_history_change": history_change, "wall": wall, "cpu": cpu}


def run(end: float, out: Path) -> None:
    folder = _folder(out, end)
    folder.mkdir(parents=True, exist_ok=True)
    batch_file = folder / "batch"
    batch = batch_file.read_text().strip() if batch_file.exists() else uuid.uuid4().hex[:8]
    batch_file.write_text(batch)
    for method, levels in LEVELS.items():
        for level in levels:
            path = folder / f"{_key(method, level)}.json"
            if path.exists():
                continue
            result = dict(one_run(method, level, end), batch=batch)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(result))
            tmp.replace(path)
            print(f"{method:9s} {level:<8g} max d {result['d_max']:.5f}  Gamma "
                  f"{result['crack_energy']:.4e}  cells {result['cells_mean']:.0f}  "
                  f"steps {result['steps']}  wall {result['wall']:.0f} s", flush=True)
    batch_file.unlink()  # the batch is complete: the next run starts a new one


def reference(out: Path, end: float) -> dict:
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
    est = richardson([by_n[n][0] for n in finest])
    return {"levels": finest, "values": [by_n[n][0] for n in finest],
            "files": [by_n[n][1] for n in finest], **est}


def report(end: float, out: Path) -> str:
    from ngcryo.io.plots import figure, save_figure

    folder = _folder(out, end)
    records = [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))]
    if not records:
        raise SystemExit(f"no records in {folder}: run python -m benchmarks.work_precision run")
    batches = {}
    for r in records:
        batches.setdefault(r["batch"], []).append(r)
    complete = [b for b in batches.values()
                if len(b) == sum(len(v) for v in LEVELS.values())]
    records = complete[-1] if complete else max(batches.values(), key=len)
    ref = reference(out, end)
    limit = ref["limit"]
    base = next((r["cpu"] for r in records if r["method"] == "graded"
                 and r["level"] == LEVELS["graded"][0]), records[0]["cpu"])
    rows = []
    order = {m: k for k, m in enumerate(LEVELS)}
    records = sorted(records, key=lambda r: (order.get(r["method"], 99),
                                             r["level"] if r["method"] != "adaptive"
                                             else -r["level"]))
    for r in records:
        rows.append(dict(r, error=(r["d_max"] - limit) / limit, time_ratio=r["cpu"] / base))
    lines = ["| method | level | cells (mean) | steps | max d | error vs limit | CPU time (x "
             f"graded {LEVELS['graded'][0]}²) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        level = f"{r['level'] * 1e6:g} µm" if r["method"] == "adaptive" else f"{r['level']}²"
        lines.append(f"| {r['method']} | {level} | {r['cells_mean']:.0f} | {r['steps']} | "
                     f"{r['d_max']:.5f} | {100 * r['error']:+.1f} % | {r['time_ratio']:.2f} |")
    spread = abs(ref["values"][-1] - ref["values"][-2]) / abs(limit)
    lines.append(f"\nReference: max d at t = {end:g} s, Richardson limit {limit:.5f} of graded "
                 f"{ref['levels']} (order {ref['order'] or float('nan'):.2f}; the last change "
                 f"of that sequence is {100 * spread:.1f} % of it, so errors below that are "
                 "not resolved).")
    table = "\n".join(lines)
    (out / f"work-precision-case1-{end:g}s.json").write_text(json.dumps(
        {"end_time": end, "reference": ref, "rows": rows}, indent=1))
    fig, ax = figure((5.5, 4.0))
    for method, marker in (("uniform", "o"), ("graded", "s"), ("adaptive", "^")):
        pts = sorted((r["time_ratio"], abs(r["error"])) for r in rows if r["method"] == method)
        if pts:
            ax.loglog(*zip(*pts), marker=marker, label=method)
    ax.set_xlabel(f"CPU time / graded {LEVELS['graded'][0]}² run's (same batch)")
    ax.set_ylabel(f"|max d error| at t = {end:g} s")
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
        s.add_argument("--end-time", type=float, default=3.0)
        s.add_argument("--out", default=str(HERE / "results"))
        if name == "report":
            s.add_argument("--write", default=None, metavar="PAGE")
    args = p.parse_args(argv)
    out = Path(args.out)
    if args.command == "run":
        run(args.end_time, out)
    else:
        table = report(args.end_time, out)
        if args.write:
            from benchmarks.accuracy import write_tables

            write_tables(Path(args.write), {"work-precision": table})
            import shutil  # the figure beside the page's others

            name = f"work-precision-case1-{args.end_time:g}s.png"
            shutil.copy(out / name, Path(args.write).parent / "figures" / name)
        else:
            print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
