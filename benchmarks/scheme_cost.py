"""Wall time of Case I under the cases' step control, backward Euler with step-end history
against BDF2 with substep sampling (the cases' default); one line per run,
then medians.

    python -m benchmarks.scheme_cost REPEATS N END     # e.g. 3 24 1.0
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time

CONFIGS = (("backward-euler", False), ("bdf2", True))


def run(scheme: str, sample: bool, n: int, end: float):
    from ngcryo.cases import case1
    from ngcryo.simulation import Simulation

    scene = case1(n=n, end_time=end).scene
    scene = dataclasses.replace(scene, time_step=dataclasses.replace(
        scene.time_step, substep_scheme=scheme, sample_history=sample))
    sim = Simulation(scene)
    start = time.perf_counter()
    sim.run()
    return (time.perf_counter() - start, len(sim.history),
            sum(i.report.substeps for i in sim.history),
            float(sim.store.gf["d"].vec.FV().NumPy().max()))


def main(argv=None):
    repeats, n, end = (lambda a: (int(a[0]), int(a[1]), float(a[2])))(argv or sys.argv[1:])
    rows = {}
    for _ in range(repeats):  # interleaved, so that a slow phase of the machine hits both
        for cfg in CONFIGS:
            result = run(*cfg, n, end)
            print(cfg, result, flush=True)
            rows.setdefault(cfg, []).append(result)
    for cfg, r in rows.items():
        print(cfg, f"median wall {statistics.median(x[0] for x in r):.1f} s, walls "
              f"{[round(x[0], 1) for x in r]}, steps {r[0][1]}, substeps {r[0][2]}, "
              f"max d {r[0][3]:.6f}")


if __name__ == "__main__":
    main()
