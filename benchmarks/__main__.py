"""Work-precision benchmarks: error against an independent truth versus wall time.

    python -m benchmarks run stefan|case1 [--quick] [--repeats 3] [--out benchmarks/results]
    python -m benchmarks run sent|case4|case4-full [--quick] [--repeats 3]
                                                        (benchmarks/validations.py)
    python -m benchmarks run case1-solver|case1-substep|case1-substep-full|case1-substep-front
                          [--quick] [--repeats 3]
    python -m benchmarks run case1-scaling [--sizes 50,100,200] [--end-time 0.3] [--repeats 3]
                                           [--large-repeats 1] [--fixed-dt S]
    python -m benchmarks run case4-memory [--maxh-divisor 585] [--phase step|factorize|mesh]
                                          [--timeout 1200] [--no-fallback]
    python -m benchmarks run linear-solvers [--sizes 200] [--repeats 5]
    python -m benchmarks run case1-window --checkpoint DIR [--steps 6] [--repeats 3] [--last K]
    python -m benchmarks run case1-cost --checkpoint DIR [--steps 6] [--repeats 3]
                                        [--summary RUN/summary.json]   (benchmarks/cost_model.py)
    python -m benchmarks.time_convergence fixed|adaptive N END ... [--record LABEL]
                                                        (one Case I run, JSON)
    python -m benchmarks.merge_point [--substep H] [--dt DT] ...   (one Case II run, JSON)
    python -m benchmarks.scheme_cost REPEATS N END   (backward Euler vs BDF2 + sampling, medians)
    python -m benchmarks.step_predictor CASE [--size S] [--steps N]   (predictor off and on)
    python -m benchmarks.compile_modes [--n 100] [--repeats 5]   (forms: fast vs C++)
    python -m benchmarks.whole_runs LABEL RUN/summary.json TIME.log --command CMD
                                                        (a whole run at the paper's resolution)
    python -m benchmarks.mkl_gain [--repeats 3]   (the main job with and without MKL's pardiso)
    python -m benchmarks.step_threads [--sizes 16,32,64,128]   (BLAS pools, TaskManager)
    python -m benchmarks report [--check]   (RESULTS.md from results/*.json)

Each configuration is run ``--repeats`` times; the median wall time is reported with the
error (deterministic). Writes ``<name>.csv``, ``<name>.png`` (log-log error vs wall time) in
the output folder and the record ``benchmarks/results/<name>.json`` (rows, machine,
versions, command), from which ``python -m benchmarks report`` renders the table of
``benchmarks/RESULTS.md`` (benchmarks/report.py). Run on an otherwise idle machine.

``case1-scaling`` and ``case4-memory`` (``benchmarks/scaling.py``) measure cost against
problem size instead of error: Case I wall time per block against the number of unknowns
(fitted log-log exponents; sizes above 100 are run ``--large-repeats`` times), and the peak
resident memory of Case IV at the paper's mesh size, each run in a fresh subprocess.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from datetime import date
from pathlib import Path

from . import solver_options, validations

HERE = Path(__file__).resolve().parent


def _stefan_configs(quick: bool):
    """(label, kwargs): mesh n and dt refined together, for M = 1e-6."""
    ns = (100, 200, 400) if quick else (100, 200, 400, 800)
    return [(f"n={n} dt={20.0 / n:g}", dict(M=1e-6, n=n, dt=20.0 / n)) for n in ns]


def _stefan_run(M, n, dt):
    from ngcryo.validation.stefan import run_stefan

    r = run_stefan(M, n, dt, taus=(1.0,))
    return {"error": abs(r["front"][-1] / r["neumann"][-1] - 1.0), "steps": r["steps"],
            "front": r["front"][-1]}


def _case1_configs(quick: bool):
    """Time-stepping strategies for Case I on one mesh (the error is the time error)."""
    n, end = (24, 2.0) if quick else (40, 3.0)
    base = dict(n=n, end_time=end)
    if (n, end) not in _CASE1_REFERENCE:  # made here, before the timed runs
        _CASE1_REFERENCE[(n, end)] = _case1_profile(_case1_scene(n, end, "single",
                                                                 dt=0.0025))[0]
    return [("single rate dt=0.01", dict(base, mode="single", dt=0.01)),
            ("multirate fixed step 0.05", dict(base, mode="fixed", dt=0.05)),
            ("multirate d-target 0.005 (default)", dict(base, mode="target", target=0.005)),
            ("multirate d-target 0.0025", dict(base, mode="target", target=0.0025))]


_CASE1_REFERENCE: dict = {}


def _case1_scene(n, end_time, mode, dt=0.25, target=0.005):
    import dataclasses

    from ngcryo.cases import WHOLE_SQUARE, case1
    from ngcryo.scene import TimeStepOptions

    scene = case1(**WHOLE_SQUARE, n=n, dt=dt, end_time=end_time).scene
    if mode == "single":
        return dataclasses.replace(scene, substep=None, time_step=TimeStepOptions())
    if mode == "fixed":
        return dataclasses.replace(scene, time_step=TimeStepOptions(
            substep_scheme="backward-euler"))
    return dataclasses.replace(scene, time_step=TimeStepOptions(
        target_change={"d": target}, substep_scheme="backward-euler"))


def _case1_profile(scene):
    import numpy as np

    from ngcryo import Simulation
    from ngcryo.cases import L_R

    sim = Simulation(scene)
    sim.run()
    xs = np.linspace(0.0, L_R, 201)
    d = np.asarray(sim.quantity("d")(sim.mesh(xs, 0.5 * L_R + 0 * xs))).ravel()
    return d, sim.step_count


def _case1_run(n, end_time, mode, dt=0.25, target=0.005):
    """Max d on the line X2 = L_R/2 vs a single-rate run with dt = 0.0025 s (same mesh)."""
    import numpy as np

    ref = _CASE1_REFERENCE[(n, end_time)]  # made by _case1_configs, not timed
    d, steps = _case1_profile(_case1_scene(n, end_time, mode, dt, target))
    return {"error": abs(d.max() / ref.max() - 1.0), "steps": steps,
            "profile_error": float(np.max(np.abs(d - ref)) / ref.max()),
            "d_max": float(d.max()), "d_max_reference": float(ref.max())}


BENCHMARKS = {
    "case1-solver": (solver_options.configs, solver_options.run, solver_options.DESCRIPTION),
    "case1-substep": (solver_options.substep_configs, solver_options.substep_run,
                      solver_options.SUBSTEP_DESCRIPTION),
    "case1-substep-full": (solver_options.substep_full_configs, solver_options.substep_run,
                           solver_options.SUBSTEP_FULL_DESCRIPTION),
    "case1-substep-front": (solver_options.substep_front_configs, solver_options.substep_run,
                            solver_options.SUBSTEP_FRONT_DESCRIPTION),
    "case1": (_case1_configs, _case1_run,
              "Case I time stepping (one mesh): max d on the line X2 = L_R/2 against a "
              "single-rate run with dt = 0.0025 s on the same mesh; --quick: 24^2 to 2 s, "
              "else 40^2 to 3 s (the phase where d grows)"),
    "stefan": (_stefan_configs, _stefan_run,
               "front position at tau = 1 vs the Neumann solution (paper 4.3), M = 1e-6; "
               "the error includes the diffuse-interface model error (~0.6 %), so the "
               "curve flattens there"),
    "sent": (validations.sent_configs, validations.sent_run, validations.SENT_DESCRIPTION),
    "case4": (validations.case4_configs, validations.case4_run,
              validations.CASE4_DESCRIPTION),
    "case4-full": (validations.case4_full_configs, validations.case4_full_run,
                   validations.CASE4_FULL_DESCRIPTION),
}


def _case1_scaling(args, out: Path, cmd: str) -> int:
    from .scaling import run_case1_scaling

    sizes = [int(v) for v in args.sizes.split(",")]
    run_case1_scaling(sizes, args.end_time, args.repeats, args.large_repeats, out, cmd,
                      args.fixed_dt)
    return 0


def _case4_memory(args, out: Path, cmd: str) -> int:
    from .scaling import run_case4_memory

    run_case4_memory(args.maxh_divisor, args.phase, out, cmd, args.timeout,
                     not args.no_fallback)
    return 0


def _linear_solvers(args, out: Path, cmd: str) -> int:
    from .linear_solvers import run_linear_solvers

    sizes = [int(v) for v in (args.sizes if args.sizes != SIZES_DEFAULT else "200").split(",")]
    run_linear_solvers(sizes, args.repeats, out, cmd)
    return 0


def _case1_window(args, out: Path, cmd: str) -> int:
    from .window import run_window

    run_window(args.checkpoint, args.steps, args.repeats, cmd, args.last)
    return 0


def _case1_cost(args, out: Path, cmd: str) -> int:
    from .cost_model import run_cost

    run_cost(args.checkpoint, args.steps, args.repeats, cmd, args.summary, out)
    return 0


#: benchmarks that start from a Case I run's checkpoint (--checkpoint DIR)
FROM_CHECKPOINT = ("case1-window", "case1-cost")


#: benchmarks with their own runner and table (benchmarks/scaling.py, linear_solvers.py,
#: window.py)
SCALING = {"case1-scaling": _case1_scaling, "case4-memory": _case4_memory,
           "linear-solvers": _linear_solvers, "case1-window": _case1_window,
           "case1-cost": _case1_cost}
SIZES_DEFAULT = "50,100,200"


def run(name: str, quick: bool, repeats: int, out: Path) -> list[dict]:
    configs, func, what = BENCHMARKS[name]
    rows = []
    for label, kw in configs(quick):
        walls, result = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            result = func(**kw)
            walls.append(time.perf_counter() - t0)
        rows.append({"config": label, "wall_median_s": statistics.median(walls),
                     "wall_min_s": min(walls), "wall_max_s": max(walls), **result})
        print(f"{name} {label}: median {rows[-1]['wall_median_s']:.2f} s, "
              f"error {result['error']:.3e}", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    _write_csv(out / f"{name}.csv", rows)
    _plot(out / f"{name}.png", rows, name, what)
    _append_results(name, rows, what, quick, repeats)
    return rows


def _write_csv(path: Path, rows: list[dict]) -> None:
    from ngcryo.io import write_csv

    write_csv(path, {k: [r[k] for r in rows] for k in rows[0]})


def _plot(path: Path, rows, name, what) -> None:
    from ngcryo.io import figure, save_figure

    fig, ax = figure((5, 3.6))
    ax.loglog([r["wall_median_s"] for r in rows], [r["error"] for r in rows], "o-")
    for r in rows:
        ax.annotate(r["config"], (r["wall_median_s"], r["error"]), fontsize=7)
    ax.set_xlabel("wall time, median [s]")
    ax.set_ylabel("relative error")
    ax.set_title(name, fontsize=9)
    save_figure(fig, path)


def _append_results(name, rows, what, quick, repeats) -> None:
    """Store the run as ``results/<name>.json`` and render it into RESULTS.md
    (``python -m benchmarks report``)."""
    import json

    import ngsolve

    from . import report

    cmd = "python -m benchmarks run " + name + (" --quick" if quick else "") + \
        f" --repeats {repeats}"
    rec = {"kind": "work-precision", "name": name, "description": what, "command": cmd,
           "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
                      f"{platform.python_version()}, NGSolve {ngsolve.__version__}",
           "repeats": repeats, "date": date.today().isoformat(), "rows": rows}
    (HERE / "results" / f"{name}.json").write_text(json.dumps(rec, indent=2) + "\n")
    report.main([])


def main(argv=None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    if argv[:1] == ["report"]:
        from . import report

        return report.main(argv[1:])
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("report", help="render RESULTS.md's tables from results/*.json "
                   "(python -m benchmarks report --help)")
    r = sub.add_parser("run")
    r.add_argument("name", choices=sorted(BENCHMARKS) + sorted(SCALING))
    r.add_argument("--quick", action="store_true")
    r.add_argument("--repeats", type=int, default=3)
    r.add_argument("--out", default=str(HERE / "results"))
    g = r.add_argument_group("case1-scaling / case4-memory / linear-solvers")
    g.add_argument("--sizes", default=SIZES_DEFAULT,
                   help="case1-scaling: cells per side (linear-solvers: default 200)")
    g.add_argument("--end-time", type=float, default=0.3, help="case1-scaling: simulated s")
    g.add_argument("--fixed-dt", type=float, default=0.0,
                   help="case1-scaling: fixed steps and substeps of this size [s] instead "
                        "of the case's step control (same work at every N)")
    g.add_argument("--large-repeats", type=int, default=1,
                   help="case1-scaling: runs of the sizes above 100")
    g.add_argument("--maxh-divisor", type=float, default=585.0,
                   help="case4-memory: maxh = L_R / this (585: ~317k triangles)")
    g.add_argument("--phase", choices=("step", "factorize", "mesh"), default="step",
                   help="case4-memory: last phase measured")
    g.add_argument("--timeout", type=float, default=1200.0,
                   help="case4-memory: longest worker (meshing, set-up, first step) [s]; "
                        "then one mechanics factorization is measured instead")
    g.add_argument("--no-fallback", action="store_true",
                   help="case4-memory: after --timeout, report the stopped step only")
    g.add_argument("--checkpoint", default="",
                   help="case1-window / case1-cost: a Case I run's checkpoint folder")
    g.add_argument("--steps", type=int, default=6,
                   help="case1-window / case1-cost: steps timed")
    g.add_argument("--summary", default="",
                   help="case1-cost: a whole run's summary.json to project the costs on")
    g.add_argument("--last", type=int, default=0,
                   help="case1-window: only the last K configurations (0: all)")
    args = p.parse_args(argv)
    if args.repeats < 1 or args.large_repeats < 1:
        print("benchmarks: error: --repeats must be >= 1", file=sys.stderr)
        return 2
    if args.name in FROM_CHECKPOINT and not args.checkpoint:
        print(f"benchmarks: error: {args.name} needs --checkpoint DIR", file=sys.stderr)
        return 2
    if args.steps < 1:
        print(f"benchmarks: error: --steps {args.steps}: must be >= 1", file=sys.stderr)
        return 2
    if args.summary and not Path(args.summary).is_file():
        print(f"benchmarks: error: --summary {args.summary}: no such file (a run's "
              "summary.json)", file=sys.stderr)
        return 2
    if args.last < 0:
        print(f"benchmarks: error: --last {args.last}: must be >= 0 (0: all configurations)",
              file=sys.stderr)
        return 2
    if args.name in SCALING:
        cmd = "python -m benchmarks " + " ".join(argv)
        return SCALING[args.name](args, Path(args.out), cmd)
    run(args.name, args.quick, args.repeats, Path(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
