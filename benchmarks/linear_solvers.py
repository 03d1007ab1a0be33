"""Direct solvers for Case I's tangents: factorization, refactorization and solve times.

    python -m benchmarks run linear-solvers [--sizes 200] [--repeats 5]

After one step of Case I at N x N (so that the tangents are those of a running case), the
(T, phi) and mechanics tangents are assembled once and factorized by every configuration
below, in one process: the first factorization (ordering + symbolic + numeric), the
refactorization of the same matrix in place (``Update()``, what Newton does after the first
solve) and one solve, each the median of ``--repeats`` runs, with the relative residual of
the solve ``|A x - b| / |b|`` on the free dofs (b = 1) and pardiso's factor size. The
``ngcryo`` rows are what the blocks use (``Block.inverse``, ``newton.DIRECT_SOLVERS``).
"""

from __future__ import annotations

import json
import statistics
import time
from datetime import date
from pathlib import Path

import numpy as np

#: (block symbol, label, NGSolve inverse, flags); inverse None: the block's own solver
#: (what ngcryo uses, ``newton.DIRECT_SOLVERS``)
CONFIGS = [
    ("T", "pardiso, wrapper defaults (minimum degree, <= 16 refinement steps)", "pardiso", {}),
    ("T", "pardiso, METIS", "pardiso", {"ordering": "metis"}),
    ("T", "pardiso, no refinement", "pardiso", {"refinement": 0}),
    ("T", "umfpack", "umfpack", {}),
    ("T", "ngcryo", None, None),
    ("u", "sparsecholesky", "sparsecholesky", {}),
    ("u", "ngcryo", None, None),
    ("d", "sparsecholesky", "sparsecholesky", {}),
    ("d", "ngcryo", None, None),
]


def _inverse(block, inverse, flags):
    from ngcryo.solvers.newton import _new_inverse, as_flags

    if inverse is None:
        return _new_inverse(block.a.mat, block.freedofs, block.inverse)
    return block.a.mat.Inverse(block.freedofs, inverse=inverse, flags=as_flags(flags))


def _median_time(func, repeats):
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        func()
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def measure(n: int, repeats: int) -> list[dict]:
    from ngsolve import TaskManager

    from ngcryo import Simulation
    from ngcryo.cases import WHOLE_SQUARE, case1
    from ngcryo.solvers.newton import DIRECT_SOLVERS

    sim = Simulation(case1(**WHOLE_SQUARE, n=n).scene)
    next(sim.steps())
    rows = []
    with TaskManager():  # as the cases run at this size (Simulation.threaded)
        for symbol, label, inverse, flags in CONFIGS:
            block = next(b for b in sim.blocks if symbol in b.symbols)
            block.a.AssembleLinearization(block.gf.vec)
            mat, free = block.a.mat, block.freedofs
            b = block.gf.vec.CreateVector()
            b[:] = 1.0
            x = b.CreateVector()
            res = b.CreateVector()
            holder = {}

            def first():
                holder["inv"] = _inverse(block, inverse, flags)

            def solve():
                x.data = holder["inv"] * b

            t_first = _median_time(first, min(repeats, 3))
            t_update = _median_time(lambda: holder["inv"].Update(), repeats)
            t_solve = _median_time(solve, repeats)
            res.data = mat * x
            res.data -= b
            mask = np.array(list(free), dtype=bool)
            rel = float(np.linalg.norm(np.asarray(res.FV())[mask])
                        / np.linalg.norm(np.asarray(b.FV())[mask]))
            params = getattr(holder["inv"], "_params", None)
            if inverse is None:
                label = f"ngcryo: {block.inverse} {DIRECT_SOLVERS[block.inverse][1]}"
            rows.append({"block": block.name, "ndof": block.fes.ndof, "config": label,
                         "first_s": t_first, "update_s": t_update, "solve_s": t_solve,
                         "residual": rel,
                         "factor_nnz": int(params[17]) if params is not None else None})
            print(json.dumps(rows[-1]), flush=True)
    return rows


def run_linear_solvers(sizes, repeats: int, out: Path, cmd: str) -> list[dict]:
    import json

    from ngcryo.io import write_csv

    from . import report

    rows = [dict(r, n=n) for n in sizes for r in measure(n, repeats)]
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "linear-solvers.csv", {k: [r[k] for r in rows] for k in rows[0]})
    rec = {"kind": "linear-solvers", "command": cmd, "machine": report.machine(),
           "repeats": repeats, "date": date.today().isoformat(), "rows": rows}
    (out / "linear-solvers.json").write_text(json.dumps(rec, indent=2) + "\n")
    report.main(["--results", str(out)])
    return rows
