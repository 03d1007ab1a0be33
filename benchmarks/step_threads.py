"""The threads of a step (:mod:`ngcryo.threads`) on Case I, against its size.

    python -m benchmarks.step_threads [--sizes 16,32,64,128] [--repeats 3] [--end-time 0.5]
                                   [--threads 2] [--out benchmarks/results]

Runs Case I's default mesh (the quarter of N x N cells graded towards the cooled edges;
N = 128 is the default) to ``--end-time`` through ``run_case`` (all outputs written, into a
temporary folder) in three configurations, alternately, ``--repeats`` times each, in one
process with ``ngsolve.SetNumThreads(--threads)``:

* ``blas-threads``: the BLAS pools as loaded (one thread per core) and no TaskManager;
* ``serial``: the BLAS pools at one thread, no TaskManager;
* ``taskmanager``: the BLAS pools at one thread, the steps under NGSolve's TaskManager.

Per size and configuration the record holds the median wall and CPU time
(``time.process_time``: all threads), every run's values, the steps and max d (the same in
every configuration: the threads change the order of sums only). The wall on a quiet
machine is the quantity compared; the CPU time shows the threads' spinning. Writes
``OUT/step-threads.json``, keeping its rows of other sizes (made with the same end time,
repeats and threads); ``python -m benchmarks report`` renders it into
benchmarks/RESULTS.md, "step-threads" (:func:`render`).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import tempfile
import time
from datetime import date
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: configuration -> (BLAS pools at one thread, steps under the TaskManager)
CONFIGS = {"blas-threads": (False, False), "serial": (True, False),
           "taskmanager": (True, True)}


def _one_run(n: int, config: str, end_time: float) -> dict:
    from ngcryo import threads
    from ngcryo.case_runner import make_case, run_case
    from ngcryo.simulation import Simulation

    limit, threaded = CONFIGS[config]
    threads.LIMIT_BLAS = limit
    threads.THREADED_NDOF = -1 if threaded else 1 << 62
    ndof = {}
    original_init = Simulation.__init__

    def init(self, *args, **kwargs):  # the largest block's size, for the record
        original_init(self, *args, **kwargs)
        ndof["max"] = self.ndof_max

    Simulation.__init__ = init
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t0, c0 = time.perf_counter(), time.process_time()
            s = run_case(make_case("case1", n, end_time=end_time), Path(tmp) / "run",
                         progress=False, handle_signals=False)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        Simulation.__init__ = original_init
    return {"wall": wall, "cpu": cpu, "steps": s["steps"], "d_max": s["d_max"],
            "ndof_max": ndof["max"]}


def measure(sizes, repeats: int, end_time: float) -> list[dict]:
    rows = []
    for n in sizes:
        runs = {c: [] for c in CONFIGS}
        for _ in range(repeats):  # interleaved: every configuration under the same load
            for config in CONFIGS:
                runs[config].append(_one_run(n, config, end_time))
        row = {"n": n, "ndof_max": runs["serial"][0]["ndof_max"]}
        for config, rs in runs.items():
            row[config] = {"wall_median": statistics.median(r["wall"] for r in rs),
                           "cpu_median": statistics.median(r["cpu"] for r in rs),
                           "walls": [r["wall"] for r in rs], "cpus": [r["cpu"] for r in rs],
                           "steps": rs[0]["steps"], "d_max": rs[0]["d_max"]}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def render(rec: dict) -> str:
    """The medians per size and configuration, and the ratios against ``serial``."""
    lines = [f"Case I's default mesh (the quarter of N x N cells, graded) to t = "
             f"{rec['end_time']:g} s, all outputs written, in three thread configurations "
             f"run alternately, {rec['repeats']} times each, in one process with "
             f"{rec['threads']} NGSolve threads: `blas-threads` (the BLAS pools as loaded, "
             "no TaskManager: ngcryo before `ngcryo.threads`), `serial` (BLAS at one "
             "thread, no TaskManager) and `taskmanager` (BLAS at one thread, steps under "
             "the TaskManager). CPU time is `time.process_time()` (all threads); "
             "ratios are of the wall medians, against `serial`.", "",
             f"Command: `{rec['command']}`; machine: {rec['machine']}, NGSolve "
             f"{rec['ngsolve']}; {rec['date']}; the load average when each size was started is "
             "in its row.", "",
             "| N | load | largest block [unknowns] | configuration | wall median [s] | walls [s] | "
             "CPU median [s] | wall / serial | steps | max d |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in rec["rows"]:
        base = row["serial"]["wall_median"]
        for config in CONFIGS:
            r = row[config]
            lines.append(f"| {row['n']} | {row.get('load', '')} | {row['ndof_max']:,} | "
                         f"{config} | "
                         f"{r['wall_median']:.1f} | "
                         + ", ".join(f"{w:.1f}" for w in r["walls"])
                         + f" | {r['cpu_median']:.1f} | {r['wall_median'] / base:.2f} | "
                         f"{r['steps']} | {r['d_max']:.10g} |")
    return "\n".join(lines)


def _kept_rows(path: Path, sizes, args) -> list[dict]:
    """The stored record's rows of other sizes, when it was made with the same end time,
    repeats and threads (each row's ratios are within its own interleaved runs)."""
    if not path.is_file():
        return []
    rec = json.loads(path.read_text())
    same = (rec.get("end_time"), rec.get("repeats"), rec.get("threads")) == (
        args.end_time, args.repeats, args.threads)
    return [r for r in rec["rows"] if r["n"] not in sizes] if same else []


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.step_threads", description=__doc__)
    p.add_argument("--sizes", default="16,32,64,128", help="N, comma separated")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--end-time", type=float, default=0.5)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default=str(HERE / "results"))
    args = p.parse_args(argv)
    import ngsolve

    ngsolve.SetNumThreads(args.threads)
    sizes = [int(s) for s in args.sizes.split(",")]
    load = os.getloadavg()[0]
    out = Path(args.out)
    rows = measure(sizes, args.repeats, args.end_time)
    for row in rows:
        row["load"] = f"{load:.1f}"
    kept = _kept_rows(out / "step-threads.json", sizes, args)
    code = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True, cwd=HERE).stdout.strip()
    rows = sorted(kept + rows, key=lambda r: r["n"])
    record = {"kind": "step-threads", "rows": rows, "end_time": args.end_time,
              "repeats": args.repeats, "threads": args.threads,
              "command": (f"python -m benchmarks.step_threads --sizes "
                          + ",".join(str(r["n"]) for r in rows) + " --repeats "
                          f"{args.repeats} --end-time {args.end_time:g} --threads "
                          f"{args.threads}"),
              "date": date.today().isoformat(), "code": code,
              "machine": f"{platform.machine()}, {os.cpu_count()} cores",
              "ngsolve": ngsolve.__version__}
    out.mkdir(parents=True, exist_ok=True)
    (out / "step-threads.json").write_text(json.dumps(record, indent=2) + "\n")
    print(render(record))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
