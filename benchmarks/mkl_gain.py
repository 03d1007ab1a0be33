"""What MKL's pardiso gains on Case I, on the uniform 32 x 32 square.

    python -m benchmarks.mkl_gain [--repeats 3] [--end-time S] [--out benchmarks/results]

Runs ``run_case(make_case("case1", 32, grading=0, quarter=False))`` (all outputs
written, into a temporary folder)
alternately with the blocks' default direct solvers (pardiso / pardiso-symmetric when MKL
loads) and with the solvers ngcryo falls back to without MKL (umfpack for the (T, phi)
block, sparsecholesky for the symmetric ones), ``--repeats`` times each, in one process, so
that both see the same machine load. Writes ``mkl-gain.json``: per solver choice the median
wall time and CPU time (``time.process_time``, all threads of the process) of the whole
run, the median wall of the steps, max d and the step counts. On a machine shared with
other jobs the CPU time is the steadier measure. ``python -m benchmarks
report`` renders it into benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import tempfile
import time
from datetime import date
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _one_run(pardiso: bool, end_time: float | None) -> dict:
    from ngcryo.case_runner import make_case, run_case
    from ngcryo.solvers import block

    block._PARDISO = None
    if pardiso and block.available_inverse(False) != "pardiso":
        raise RuntimeError("pardiso is not available (MKL not loadable): nothing to compare")
    block._PARDISO = bool(pardiso)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t0, c0 = time.perf_counter(), time.process_time()
            case = make_case("case1", 32, end_time=end_time, grading=0.0, quarter=False)
            s = run_case(case, Path(tmp) / "run",
                         progress=False, handle_signals=False)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        block._PARDISO = None
    return {"wall": wall, "cpu": cpu, "step_wall": s["step_wall"], "d_max": s["d_max"],
            "steps": s["steps"], "substeps": s["substeps"]}


def measure(repeats: int, end_time: float | None) -> dict:
    runs = {"pardiso": [], "without-mkl": []}
    for _ in range(repeats):  # interleaved: both choices under the same load
        for label, flag in (("pardiso", True), ("without-mkl", False)):
            runs[label].append(_one_run(flag, end_time))
    out = {}
    for label, rs in runs.items():
        out[label] = {"wall_median": statistics.median(r["wall"] for r in rs),
                      "cpu_median": statistics.median(r["cpu"] for r in rs),
                      "cpus": [r["cpu"] for r in rs],
                      "step_wall_median": statistics.median(r["step_wall"] for r in rs),
                      "walls": [r["wall"] for r in rs], "d_max": rs[0]["d_max"],
                      "steps": rs[0]["steps"], "substeps": rs[0]["substeps"]}
    out["ratio_wall"] = out["without-mkl"]["wall_median"] / out["pardiso"]["wall_median"]
    out["ratio_step_wall"] = (out["without-mkl"]["step_wall_median"]
                              / out["pardiso"]["step_wall_median"])
    out["ratio_cpu"] = out["without-mkl"]["cpu_median"] / out["pardiso"]["cpu_median"]
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.mkl_gain", description=__doc__)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--end-time", type=float, default=None,
                   help="simulated end time [s] (default: the case's, 34.2 s)")
    p.add_argument("--out", default=str(HERE / "results"))
    args = p.parse_args(argv)
    import ngsolve

    result = measure(args.repeats, args.end_time)
    result.update(kind="mkl-gain", run="Case I on the uniform 32 x 32 square "
                  "(`make_case(\"case1\", 32, grading=0, quarter=False)`)",
                  command="python -m benchmarks.mkl_gain" + (
        f" --repeats {args.repeats}" + (f" --end-time {args.end_time:g}"
                                        if args.end_time else "")),
        date=date.today().isoformat(), machine=platform.processor() or platform.machine(),
        ngsolve=ngsolve.__version__, repeats=args.repeats)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "mkl-gain.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
