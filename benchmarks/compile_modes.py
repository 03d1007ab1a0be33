"""Cost of one residual evaluation (Apply) and one tangent (AssembleLinearization) per block
of Case I at N x N cells, with the forms compiled by NGSolve (``compile="fast"``) or built
as C++ (``compile="real"``), and the build time of the Simulation in each mode.

    python -m benchmarks.compile_modes --n 100 --repeats 5

Prints a Markdown table (medians of ``repeats`` evaluations, in the same process and state:
the initial state with dt = 0.02 s) for benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import time

import ngsolve

from ngcryo import cases
from ngcryo.simulation import Simulation


def measure(n: int, repeats: int) -> list[dict]:
    rows = []
    for mode in ("fast", "real"):
        t0 = time.perf_counter()
        sim = Simulation(dataclasses.replace(cases.case1(n=n, end_time=1.0).scene,
                                             compile=mode))
        sim.initialise()
        build = time.perf_counter() - t0
        sim.dt.Set(0.02)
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


def table(rows: list[dict]) -> str:
    fast = {r["block"]: r for r in rows if r["mode"] == "fast"}
    lines = ["| block | unknowns | Apply fast [s] | Apply real [s] | ratio | tangent fast [s] "
             "| tangent real [s] | ratio |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        if r["mode"] != "real":
            continue
        f = fast[r["block"]]
        lines.append(f"| {r['block']} | {r['ndof']:,} | {f['apply']:.4f} | {r['apply']:.4f} | "
                     f"{f['apply'] / r['apply']:.1f} | {f['tangent']:.4f} | {r['tangent']:.4f} "
                     f"| {f['tangent'] / r['tangent']:.1f} |")
    builds = {r["mode"]: r["build"] for r in rows}
    lines.append("")
    lines.append(f"Simulation build (spaces, forms, initial data): fast {builds['fast']:.1f} s, "
                 f"real {builds['real']:.1f} s (the C++ build of every form).")
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=100)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    rows = measure(args.n, args.repeats)
    print(f"Case I {args.n}x{args.n}; {platform.machine()}, Python {platform.python_version()}, "
          f"NGSolve {ngsolve.__version__}; medians of {args.repeats}")
    print(table(rows))


if __name__ == "__main__":
    main()
