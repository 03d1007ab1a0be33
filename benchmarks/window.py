"""A window of a running Case I: the same steps from a checkpoint, per solver configuration.

    python -m benchmarks run case1-window --checkpoint DIR [--steps 6] [--repeats 3] [--last K]

Loads a Case I checkpoint (``DIR``: a run's ``checkpoint/`` folder; its mesh size is read
from it), then times ``--steps`` steps of ``Simulation.steps()`` (building, loading and the
first factorizations excluded: one warm-up step is taken first) in a fresh subprocess per
run, for each configuration below (the repeats interleaved). A configuration switches
parts of the solver off again in the worker only (nothing in the package changes), so the
table shows what each part buys on the same steps; the iteration counts and max d show that
the answer is the same.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: label -> (pardiso flags on, symmetric blocks on pardiso, mechanics first_step_growth on,
#: mechanics step predictor on)
CONFIGS = {
    "baseline solver (wrapper's pardiso defaults, sparsecholesky, monotone first step)":
        (False, False, False, False),
    "+ pardiso METIS, no refinement": (True, False, False, False),
    "+ symmetric blocks on pardiso": (True, True, False, False),
    "+ mechanics first_step_growth = 10": (True, True, True, False),
    "+ mechanics step predictor (current)": (True, True, True, True),
}


def load_case1(folder: str):
    """(Simulation, metadata, n): Case I with the defaults at the checkpoint's mesh size,
    resumed from the checkpoint ``folder``."""
    from ngcryo import Simulation, checkpoint
    from ngcryo.cases import WHOLE_SQUARE, case1

    meta = checkpoint.read_metadata(folder)
    n = int(round((meta["fingerprint"]["elements"]) ** 0.5))
    sim = Simulation(case1(**WHOLE_SQUARE, n=n).scene)
    checkpoint.load(sim, folder)
    return sim, meta, n


def worker(folder: str, steps: int, flags: bool, symmetric: bool, first_step: bool,
           predictor: bool) -> dict:
    import numpy as np

    from ngcryo.solvers import newton

    sim, meta, n = load_case1(folder)
    if not flags:
        newton.DIRECT_SOLVERS["pardiso"] = ("pardiso", {})
    for block in sim.blocks:
        if block.symmetric and not symmetric:
            block.inverse = "sparsecholesky"
        if not first_step:
            block.options = dataclasses.replace(block.options, first_step_growth=None)
        if not predictor:
            block.predictor = None
    it = sim.steps()
    next(it)  # warm-up: the first factorizations after loading (and the predictor's level,
    # which a checkpoint of an older run does not hold)
    t0 = time.perf_counter()
    its, factorizations, substeps = {}, 0, 0
    for k, info in enumerate(it):
        for name, v in info.report.newton_iterations.items():
            its[name] = its.get(name, 0) + v
        factorizations += info.report.factorizations
        substeps += info.report.substeps
        if k + 1 >= steps:
            break
    return {"wall_s": time.perf_counter() - t0, "n": n, "t_start": meta["t"], "t_end": sim.t,
            "iterations": its, "factorizations": factorizations, "substeps": substeps,
            "d_max": float(np.max(sim.store.gf["d"].vec.FV().NumPy()))}


def run_window(folder: str, steps: int, repeats: int, cmd: str, last: int = 0) -> list[dict]:
    """Time the configurations (the last ``last`` of ``CONFIGS``, all if 0); write the record
    ``results/case1-window.json`` (kind ``case1-window``) and render RESULTS.md."""
    from . import report

    configs = list(CONFIGS.items())[-last if last else 0:]
    results = {label: [] for label, _ in configs}
    for _ in range(repeats):  # interleaved: a drift of the machine's speed hits all alike
        for label, switches in configs:
            p = subprocess.run([sys.executable, "-m", "benchmarks.window", folder, str(steps),
                                *(str(int(on)) for on in switches)],
                               cwd=HERE.parent, capture_output=True, text=True)
            if p.returncode != 0:
                raise RuntimeError(f"case1-window worker failed:\n{p.stderr[-4000:]}")
            results[label].append(json.loads(p.stdout.strip().splitlines()[-1]))
            print(label, json.dumps(results[label][-1]), flush=True)
    rows = []
    for label, _ in configs:
        walls = [r["wall_s"] for r in results[label]]
        rows.append({"config": label, **results[label][-1],
                     "wall_median_s": statistics.median(walls),
                     "wall_min_s": min(walls), "wall_max_s": max(walls)})
    report.write("case1-window", {"kind": "case1-window", "command": cmd, **report.context(),
                                  "steps": steps, "repeats": repeats, "rows": rows})
    return rows


if __name__ == "__main__":
    folder, steps, *switches = sys.argv[1:7]
    print(json.dumps(worker(folder, int(steps), *(bool(int(on)) for on in switches))))
