"""Wall time of Case I under the cases' step control, backward Euler with step-end history
against BDF2 with substep sampling (the cases' default); one line per run, then the
record ``benchmarks/results/scheme-cost.json`` (kind ``scheme-cost``), from which
``python -m benchmarks report`` renders the table of benchmarks/RESULTS.md.

    python -m benchmarks.scheme_cost REPEATS N END     # e.g. 3 24 1.0
"""

from __future__ import annotations

import dataclasses
import sys
import time

from . import report

#: (substep scheme, history sampled at every substep end, label)
CONFIGS = (("backward-euler", False, "backward Euler, step-end sampling"),
           ("bdf2", True, "BDF2, substep sampling"))


def run(scheme: str, sample: bool, n: int, end: float) -> dict:
    from ngcryo.cases import WHOLE_SQUARE, case1
    from ngcryo.simulation import Simulation

    scene = case1(**WHOLE_SQUARE, n=n, end_time=end).scene
    scene = dataclasses.replace(scene, time_step=dataclasses.replace(
        scene.time_step, substep_scheme=scheme, sample_history=sample))
    sim = Simulation(scene)
    start = time.perf_counter()
    sim.run()
    return {"wall_s": time.perf_counter() - start, "steps": len(sim.history),
            "substeps": sum(i.report.substeps for i in sim.history),
            "d_max": float(sim.store.gf["d"].vec.FV().NumPy().max())}


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    repeats, n, end = int(argv[0]), int(argv[1]), float(argv[2])
    rows = {label: {"config": label, "scheme": scheme, "sample_history": sample, "walls": []}
            for scheme, sample, label in CONFIGS}
    for _ in range(repeats):  # interleaved, so that a slow phase of the machine hits both
        for scheme, sample, label in CONFIGS:
            result = run(scheme, sample, n, end)
            print(label, result, flush=True)
            rows[label]["walls"].append(result.pop("wall_s"))
            rows[label].update(result)  # counts and max d: deterministic
    report.write("scheme-cost", {
        "kind": "scheme-cost", "command": f"python -m benchmarks.scheme_cost {repeats} {n} {end:g}",
        **report.context(), "conditions": "runs interleaved",
        "description": "Backward-Euler (T, φ) substeps with the damage history sampled at the "
                       "step ends against BDF2 substeps with the history sampled at every "
                       f"substep end (the cases' scheme), Case I {n}² to t = {end:g} s",
        "n": n, "end_time": end,
        "repeats": repeats, "rows": list(rows.values())})


if __name__ == "__main__":
    main()
