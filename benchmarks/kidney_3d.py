"""Whole runs of the shipped 3D kidney scene against the mesh size: cost and memory.

    python -m benchmarks.kidney_3d --maxh A,B,C [--end-time S] [--threads 2] [--project MAXH]
                                   [--mechanics direct|direct-gmres] [--record NAME]
                                   [--out benchmarks/results]

Runs ``ngcryo/scenes/kidney.toml`` (Case IV in 3D: the kidney-like solid with Case IV's
material, held and cooled to 193 K on its surface, the (T, phi) and damage blocks by
GMRes / CG with Jacobi, mechanics by the direct solver) at each ``--maxh`` (the file's
``mesh_size``) to ``--end-time`` (default the file's, 1.21752 s) through
:func:`ngcryo.case_runner.run_case`, each size in its own process (its peak memory is its
own) with ``ngsolve.SetNumThreads(--threads)``. Each run's outputs and checkpoint are in
``OUT/kidney-3d-runs/maxh-<maxh>/``: a killed benchmark started again resumes every
unfinished run from its checkpoint (``run_case(..., resume=True)``) and reuses the
finished ones. Per size the record holds the tetrahedra, the unknowns per block, the
steps, the wall time (the run's own, resumed parts included), the CPU time and the peak
resident memory (``resource.getrusage``: the CPU summed, the memory the largest over the
processes that ran it, a killed one's CPU time lost), the wall per block (the summary's ``block_wall``), max d and the
frozen fraction at the end; the renderer fits the exponent of the CPU time against the
total unknowns (log-log least squares over the finished runs) and, with ``--project MAXH``,
projects the CPU time at MAXH (its unknowns counted from the scene's spaces, no run). The
record is
``OUT/<NAME>.json`` (``--record``, default ``kidney-3d``); with the default ``--out``
``python -m benchmarks report`` renders it into benchmarks/RESULTS.md, section NAME.

``--mechanics`` replaces the scene's linear solver of the u--p block
(``NewtonOptions.linear_solver``: ``direct``, the file's, or ``direct-gmres``, later fresh
tangents by GMRes on the kept factorization); such runs keep their own folders
(``maxh-<maxh>-<solver>``), and their rows, added to the record NAME beside those of the
other solver (the rows of the same size, solver and end time replaced), carry the solver,
the u--p factorizations and the lagged solves.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: block -> the symbols it solves (the cases' grouping)
BLOCKS = {"thermal+freezing": ("T", "phi"), "mechanics": ("u", "p"), "damage": ("d",)}


#: --mechanics: the u--p block's NewtonOptions.linear_solver (None: the scene file's)
MECHANICS_SOLVERS = ("direct", "direct-gmres")


def run_folder(out: Path, maxh: float, mechanics: str | None = None) -> Path:
    """Where the run at ``maxh`` (with the u--p solver ``mechanics``, None: the file's)
    keeps its outputs, checkpoint and measurements."""
    return Path(out) / "kidney-3d-runs" / (f"maxh-{maxh:g}"
                                           + (f"-{mechanics}" if mechanics else ""))


#: the scene file's end time [s] (``--end-time`` by default)
END_TIME = 1.21752


def _finished(folder: Path, end_time: float | None) -> bool:
    """A complete run to ``end_time`` (default :data:`END_TIME`) is in ``folder``."""
    summary = folder / "summary.json"
    if not summary.is_file():
        return False
    s = json.loads(summary.read_text())
    return s.get("status") == "complete" and abs(s["time"] - (end_time or END_TIME)) < 1e-9


def run_one(maxh: float, end_time: float | None, threads: int, folder: Path,
            mechanics: str | None = None) -> dict:
    """Run (or resume) the kidney scene at ``maxh`` (the u--p block by ``mechanics``, None:
    the file's solver) in this process; append this process's CPU time and peak memory to
    ``folder/segments.json``; returns the run's summary."""
    import dataclasses

    import ngsolve

    from ngcryo.case_runner import run_case
    from ngcryo.scene_file import _with_linear_solvers, load_scene, shipped_scenes

    ngsolve.SetNumThreads(threads)
    case = load_scene(shipped_scenes()["kidney"], mesh_size=maxh, end_time=end_time)
    if mechanics is not None:  # as a scene file's solver.linear_solver.mechanics
        def fail(entry, value, allowed):
            raise ValueError(f"{entry} = {value!r}: {allowed}")

        case = dataclasses.replace(case, scene=_with_linear_solvers(
            case.scene, {"mechanics": mechanics}, fail))
    resume = (folder / "checkpoint").is_dir()
    segments_file = folder / "segments.json"
    if not resume:
        segments_file.unlink(missing_ok=True)
    t0 = time.perf_counter()
    try:  # (an interrupted run, SIGINT/SIGTERM, writes its checkpoint and its segment)
        return run_case(case, folder, resume=resume, overwrite=not resume, progress=False,
                        options={"benchmark": "kidney_3d", "maxh": maxh, "end_time": end_time,
                                 "mechanics": mechanics})
    finally:
        usage = resource.getrusage(resource.RUSAGE_SELF)
        segments = json.loads(segments_file.read_text()) if segments_file.is_file() else []
        segments.append({"resumed": resume, "wall_s": time.perf_counter() - t0,
                         "cpu_s": usage.ru_utime + usage.ru_stime,
                         "peak_rss_mb": usage.ru_maxrss / 1024, "threads": threads})
        folder.mkdir(parents=True, exist_ok=True)
        segments_file.write_text(json.dumps(segments, indent=1) + "\n")


def row(maxh: float, folder: Path, mechanics: str | None = None) -> dict:
    """The record's row of a finished run at ``maxh`` (from its summary and segments)."""
    s = json.loads((folder / "summary.json").read_text())
    segments = json.loads((folder / "segments.json").read_text())
    unknowns = {b: sum(s["ndof"][sym] for sym in syms if sym in s["ndof"])
                for b, syms in BLOCKS.items()}
    frozen = s.get("frozen_fraction") or {}
    return {"maxh": maxh, "tetrahedra": s["elements"], "vertices": s["vertices"],
            "unknowns": unknowns, "unknowns_total": sum(unknowns.values()),
            "time": s["time"], "steps": s["steps"], "wall_s": s["wall_time"],
            "cpu_s": sum(g["cpu_s"] for g in segments),
            "peak_rss_mb": max(g["peak_rss_mb"] for g in segments),
            "segments": len(segments), "block_wall": s.get("block_wall", {}),
            "factorizations": s.get("block_factorizations", {}),
            "newton_iterations": s.get("newton_iterations", {}),
            "d_max": s.get("d_max"), "frozen_fraction": frozen.get("end"),
            "status": s["status"],
            **({} if mechanics is None else {
                "mechanics": mechanics,
                "lagged_solves": s.get("block_lagged_solves", {}).get("mechanics", 0)})}


def cost_fit(rows: list) -> tuple[float, float] | None:
    """(exponent, log factor) of the CPU time against the total unknowns (log-log least
    squares) over the finished rows; None below two sizes. The CPU time, not the wall:
    with one thread it is the run's work, which a shared machine's load (or a run stopped
    for a while) leaves unchanged."""
    pts = [(r["unknowns_total"], r["cpu_s"]) for r in rows
           if r["status"] == "complete" and r["cpu_s"] > 0]
    if len({n for n, _ in pts}) < 2:
        return None
    k, c = np.polyfit(np.log([n for n, _ in pts]), np.log([w for _, w in pts]), 1)
    return float(k), float(c)


def cost_exponent(rows: list) -> float | None:
    """The exponent of :func:`cost_fit` (None below two sizes)."""
    fit = cost_fit(rows)
    return None if fit is None else fit[0]


def scene_unknowns(maxh: float | None = None) -> dict:
    """Tetrahedra and unknowns of the kidney scene at ``maxh`` (default the file's), from
    its mesh and spaces (no run)."""
    from ngcryo import Simulation
    from ngcryo.scene_file import load_scene, shipped_scenes

    sim = Simulation(load_scene(shipped_scenes()["kidney"], mesh_size=maxh).scene)
    unknowns = {b.name: int(b.fes.ndof) for b in sim.blocks}
    return {"maxh": maxh, "tetrahedra": int(sim.mesh.ne), "unknowns": unknowns,
            "unknowns_total": sum(unknowns.values())}


def render(rec: dict) -> str:
    """The "kidney-3d" section of benchmarks/RESULTS.md: a row per size, the exponent."""
    from .report import _conditions, _duration, _page, _table

    blocks = list(BLOCKS)
    solvers = any("mechanics" in r for r in rec["rows"])
    table = []
    for r in rec["rows"]:
        walls = r["block_wall"]
        solver = ([f"{r.get('mechanics', 'direct')} ({r['factorizations'].get('mechanics', 0)}"
                   f" / {r.get('lagged_solves', 0)})"] if solvers else [])
        table.append(solver + [
            f"{r['maxh']:g}", f"{r['tetrahedra']:,}",
            " / ".join(f"{r['unknowns'][b]:,}" for b in blocks), f"{r['unknowns_total']:,}",
            r["steps"], _duration(r["wall_s"]), f"{r['cpu_s']:,.0f}",
            f"{r['peak_rss_mb'] / 1024:.2f}",
            " / ".join(f"{walls.get(b, 0.0):,.0f}" for b in blocks),
            "–" if r["d_max"] is None else f"{r['d_max']:.4f}",
            "–" if r["frozen_fraction"] is None else f"{r['frozen_fraction']:.3f}",
            r["status"]])
    k = rec.get("cost_exponent")
    fit = cost_fit(rec["rows"])
    target = rec.get("target")
    projection = ""
    if fit is not None and target is not None and not any(
            r["unknowns_total"] == target["unknowns_total"] for r in rec["rows"]):
        cpu = float(np.exp(fit[1]) * target["unknowns_total"] ** fit[0])
        projection = (f" Projected from that fit for the scene file's size (maxh "
                      f"{target['maxh']:g} m, {target['tetrahedra']:,} tetrahedra, "
                      f"{target['unknowns_total']:,} unknowns): {cpu / 3600:.1f} CPU hours "
                      "on one thread.")
    mechanics = ("mechanics by the solver of the first column (`--mechanics`)" if solvers
                 else "mechanics by the direct solver")
    return _page(
        "The shipped 3D kidney scene (`ngcryo/scenes/kidney.toml`: Case IV's material and "
        "data on the kidney-like solid, the (T, phi) and damage blocks by GMRes / CG with "
        f"Jacobi, {mechanics}) run to "
        f"{rec['end_time']:g} s at each element size by `run_case`, each size in its own "
        f"process with {rec['threads']} thread(s). Wall: the run's own (resumed parts "
        "included); CPU: user + system of its processes; memory: their largest peak "
        "resident set; unknowns and wall per block in the order (T, phi) / (u, p) / d; "
        "max d and the frozen fraction at the end.",
        f"Command: `{rec['command']}`; machine: {rec['machine']}; whole benchmark "
        f"{rec['wall_s']:.0f} s. {_conditions(rec)}",
        _table((["u-p solver (factorizations / lagged solves)"] if solvers else [])
               + ["maxh [m]", "tetrahedra", "unknowns per block", "unknowns", "steps", "wall",
                "CPU [s]", "peak RSS [GB]", "wall per block [s]", "max d",
                "frozen fraction", "status"], table),
        "" if k is None else
        f"CPU time against the total unknowns (log-log least squares over the complete "
        f"runs): exponent {k:.2f}.{projection}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.kidney_3d",
                                description=__doc__.splitlines()[0])
    p.add_argument("--maxh", required=True, help="element sizes [m], comma separated")
    p.add_argument("--end-time", type=float, default=None,
                   help="end time [s] (default the scene file's, 1.21752)")
    p.add_argument("--threads", type=int, default=2, help="ngsolve.SetNumThreads")
    p.add_argument("--out", default=str(HERE / "results"))
    p.add_argument("--project", type=float, default=None, metavar="MAXH",
                   help="also count the unknowns at MAXH (no run) and project the CPU time "
                        "there from the fit")
    p.add_argument("--mechanics", choices=MECHANICS_SOLVERS, default=None,
                   help="the u-p block's linear solver (default: the scene file's, direct)")
    p.add_argument("--record", default="kidney-3d", metavar="NAME",
                   help="the record's name (OUT/NAME.json, RESULTS section NAME)")
    p.add_argument("--one", action="store_true", help=argparse.SUPPRESS)  # a size's process
    args = p.parse_args(argv)
    try:
        sizes = [float(v) for v in args.maxh.split(",")]
    except ValueError:
        sizes = []
    if not sizes or any(not h > 0 for h in sizes) or args.threads < 1 or (
            args.end_time is not None and not args.end_time > 0):
        print("kidney_3d: error: --maxh must be positive numbers, --threads >= 1, "
              "--end-time > 0", file=sys.stderr)
        return 2
    out = Path(args.out)
    if args.one:
        run_one(sizes[0], args.end_time, args.threads,
                run_folder(out, sizes[0], args.mechanics), args.mechanics)
        return 0
    start = time.perf_counter()
    rows = []
    for maxh in sizes:
        folder = run_folder(out, maxh, args.mechanics)
        if not _finished(folder, args.end_time):
            cmd = [sys.executable, "-m", "benchmarks.kidney_3d", "--one", "--maxh", repr(maxh),
                   "--threads", str(args.threads), "--out", str(out)]
            if args.end_time is not None:
                cmd += ["--end-time", repr(args.end_time)]
            if args.mechanics is not None:
                cmd += ["--mechanics", args.mechanics]
            subprocess.run(cmd, check=True, cwd=HERE.parent,
                           env={**os.environ, "PYTHONPATH": str(HERE.parent)})
        rows.append(row(maxh, folder, args.mechanics))
        print(json.dumps(rows[-1]), flush=True)
    from . import report

    cmd = ("python -m benchmarks.kidney_3d " + " ".join(argv if argv is not None
                                                       else sys.argv[1:])).strip()
    rec = {"kind": "kidney-3d", "command": cmd, **report.context(), "threads": args.threads,
           "end_time": args.end_time or rows[0]["time"],
           "env": {k: os.environ.get(k) for k in ("MKL_NUM_THREADS", "OMP_NUM_THREADS")},
           "wall_s": time.perf_counter() - start, "rows": rows,
           "cost_exponent": cost_exponent(rows),
           "target": scene_unknowns(args.project) if args.project else None}
    path = out / f"{args.record}.json"
    if args.mechanics is not None and path.is_file():  # beside the other solver's rows
        kept = [r for r in json.loads(path.read_text())["rows"]
                if not any(_same_run(r, new) for new in rows)]
        rec["rows"] = kept + rows
        rec["command"] = " ; ".join(dict.fromkeys(
            [json.loads(path.read_text())["command"], cmd]))
        rec["cost_exponent"] = None  # (rows of two solvers)
    if out.resolve() == (HERE / "results").resolve():
        report.write(args.record, rec, out)  # and renders benchmarks/RESULTS.md
    else:  # a record elsewhere leaves benchmarks/RESULTS.md alone
        out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(rec, indent=1) + "\n")
    return 0


def _same_run(a: dict, b: dict) -> bool:
    """Rows of the same size, u--p solver and end time."""
    return (a["maxh"] == b["maxh"] and a.get("mechanics") == b.get("mechanics")
            and abs(a["time"] - b["time"]) <= 1e-9 * b["time"])


if __name__ == "__main__":
    sys.exit(main())
