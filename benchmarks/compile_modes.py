"""Cost of one residual evaluation (Apply) and one tangent (AssembleLinearization) per block
of Case I at N x N cells, with the forms compiled by NGSolve (``compile="fast"``) or built
as C++ (``compile="real"``), and the build time of the Simulation in each mode.

    python -m benchmarks.compile_modes --n 100 --repeats 5

Medians of ``repeats`` evaluations, in the same process and state (the initial state with
dt = 0.02 s); writes the record ``benchmarks/results/compile-modes.json`` (kind
``compile-modes``), from which ``python -m benchmarks report`` renders the table of
benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

from ngcryo import cases
from ngcryo.simulation import Simulation

from . import report

#: the state the evaluations are made in: t = 0, this step [s]
DT = 0.02


def measure(n: int, repeats: int) -> list[dict]:
    rows = []
    for mode in ("fast", "real"):
        t0 = time.perf_counter()
        case = cases.case1(**cases.WHOLE_SQUARE, n=n, end_time=1.0)
        sim = Simulation(dataclasses.replace(case.scene, compile=mode))
        sim.initialise()
        build = time.perf_counter() - t0
        sim.dt.Set(DT)
        for block in sim.blocks:
            block.load()
            r = block.gf.vec.CreateVector()
            block.a.Apply(block.gf.vec, r)  # warm-up
            applies, tangents = [], []
            for _ in range(repeats):
                t = time.perf_counter()
                block.a.Apply(block.gf.vec, r)
                applies.append(time.perf_counter() - t)
                t = time.perf_counter()
                block.a.AssembleLinearization(block.gf.vec)
                tangents.append(time.perf_counter() - t)
            rows.append({"mode": mode, "block": block.name, "ndof": block.fes.ndof,
                         "apply": statistics.median(applies),
                         "tangent": statistics.median(tangents), "build": build})
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=100)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    rows = measure(args.n, args.repeats)
    report.write("compile-modes", {
        "kind": "compile-modes", "command": f"python -m benchmarks.compile_modes --n {args.n} "
        f"--repeats {args.repeats}", **report.context(), "n": args.n, "dt": DT,
        "repeats": args.repeats, "rows": rows})


if __name__ == "__main__":
    main()
