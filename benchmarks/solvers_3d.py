"""Direct against iterative solvers per block on the 3D kidney solid.

    python -m benchmarks.solvers_3d [--maxh 2e-3,3.5e-4,2.7e-4] [--steps 3] [--repeats 3]
                                    [--threads 1] [--out benchmarks/results]

The 3D kidney-like solid (``ngcryo.geometry.kidney_solid_mesh``, length L_R = 10 mm) with
Case IV's material and data (``ngcryo.cases.case4``: G_c = 1 N/m, mu = 1 kPa, beta = 8e-3
J/m, damage keeps the volumetric stiffness under compression; 193 K and u = 0 on the whole
boundary, the cases' frozen seed layer on it, the cases' solver recipe) is advanced
``--steps`` steps from t = 0, so that the front moves. In the next step the first Newton
solve of each block (thermal+freezing, mechanics, damage) is intercepted: its tangent and
residual at that state and time are taken, every solver configuration of
:data:`CONFIGS` solves ``A x = r`` on the block's free dofs, and the step then continues
with the block's own solver. Per configuration, medians of ``--repeats`` in one process:

* setup: a direct solver's first factorization (ordering, symbolic, numeric) and its
  refactorization in place (``Update()``, what Newton does on later tangents); a
  preconditioner's construction -- for one built on the tangent's form (``bddc``,
  ``h1amg``), the extra time of the tangent's assembly with the preconditioner registered
  over the plain assembly (a BDDC or AMG preconditioner is built from the element
  matrices during the assembly);
* solve: one solve of the tangent system, with the Krylov iterations to the relative
  residual 1e-8 in the solver's own (preconditioned) norm, and the true relative residual
  ``|r - A x| / |r|`` on the free dofs;
* memory: the resident-memory growth while the factorization or preconditioner is built
  and held (psutil; ~0 for small objects), and pardiso's factor size.

The cost (setup + solve) against the block's free dofs is fitted per configuration over
the ``--maxh`` sizes at which it reached the tolerance (log-log least squares; computed by
the renderer, :func:`fits`). The record is
``benchmarks/results/solvers-3d.json`` (``python -m benchmarks report`` renders it into
benchmarks/RESULTS.md, "solvers-3d").
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: relative tolerance of every Krylov solve
TOL = 1e-8
#: largest number of Krylov iterations
MAXITER = 300

#: block name -> [(configuration label, kind, Krylov method, preconditioner)]; kind
#: "direct": the block's own direct solver (``Block.inverse``, after its fallback, see
#: ``newton.FALLBACK_SOLVERS``); "direct-named": the one of ``newton.DIRECT_SOLVERS`` named
#: in the preconditioner's place, without fallback (mechanics: pardiso-symmetric, the 3D
#: blocks' pardiso-matching with scaling and weighted matching, sparsecholesky); "tangent": a
#: preconditioner registered on a copy of the block's form (``Preconditioner(a, type)``);
#: "jacobi": the diagonal of the assembled tangent; "uu-block", "up-block": block-diagonal
#: (u, p) (:func:`_block_preconditioner`) -- a preconditioner of the u-u tangent or of
#: linear elasticity 2 mu (1 - d)^2 eps(u):eps(v) on the displacement space, and for the
#: pressure the diagonal of the mass matrix scaled by 1/mu + 1/K
CONFIGS = {
    "thermal+freezing": [
        ("direct (ngcryo)", "direct", None, None),
        ("GMRes + Jacobi", "jacobi", "gmres", None),
        ("GMRes + bddc", "tangent", "gmres", "bddc"),
        ("GMRes + h1amg", "tangent", "gmres", "h1amg"),
    ],
    "mechanics": [
        ("direct (ngcryo)", "direct", None, None),
        ("direct: pardiso-symmetric", "direct-named", None, "pardiso-symmetric"),
        ("direct: pardiso-matching", "direct-named", None, "pardiso-matching"),
        ("direct: sparsecholesky", "direct-named", None, "sparsecholesky"),
        ("GMRes + Jacobi", "jacobi", "gmres", None),
        ("GMRes + bddc (u-p tangent)", "tangent", "gmres", "bddc"),
        ("MinRes + block (bddc of the u-u tangent, M_p)", "uu-block", "minres", "bddc"),
        ("MinRes + block (h1amg of the u-u tangent, M_p)", "uu-block", "minres", "h1amg"),
        ("MinRes + block (bddc of linear elasticity, M_p)", "up-block", "minres", "bddc"),
    ],
    "damage": [
        ("direct (ngcryo)", "direct", None, None),
        ("CG + Jacobi", "jacobi", "cg", None),
        ("CG + h1amg", "tangent", "cg", "h1amg"),
        ("CG + bddc", "tangent", "cg", "bddc"),
    ],
}


def kidney_3d(maxh: float, end_time: float = 1.21752, compile: str = "fast"):
    """The 3D kidney solid with Case IV's material, data and solver recipe (a Scene)."""
    import dataclasses

    import ngcryo as nc
    from ngcryo.cases import CASE_MATERIAL, L_R, T_COLD, _base_scene
    from ngcryo.geometry import kidney_solid_mesh
    from ngcryo.parameters import representative_cases

    mesh = kidney_solid_mesh(L_R, maxh=maxh)
    mat = representative_cases(**CASE_MATERIAL["case4"])
    phi0 = nc.seed_layer(mesh, "outer", thickness=0.02 * L_R, steepness=80.0 / L_R)
    disp = [nc.DisplacementBC("outer", c, 0.0) for c in range(3)]
    scene = _base_scene(mesh, mat, end_time, None, temperature={"outer": T_COLD},
                        default_dt=0.05, initial={"T": mat.thermal.T_m, "phi": phi0},
                        displacement=disp, output_times=(0.0,), name="kidney-3d")
    return dataclasses.replace(scene, compile=compile)


def _rss_mb() -> float:
    import psutil

    return psutil.Process().memory_info().rss / 2 ** 20


def _copy_form(block):
    """A new BilinearForm with the block's integrators (same tangent, no preconditioner)."""
    from ngsolve import BilinearForm

    a = BilinearForm(block.fes, symmetric=block.symmetric)
    for integ in block.a.integrators:
        a += integ
    return a


def _displacement_form(block, store, ctx, tangent: bool):
    """A BilinearForm on the displacement space: the mechanics energy at the store's
    pressure (``tangent``: its u-u tangent is the block tangent's u-u block), or linear
    elasticity 2 mu (1 - d)^2 eps(u) : eps(v)."""
    from ngsolve import BilinearForm, InnerProduct, Sym, Variation, dx, grad

    from ngcryo.solvers.block import _integrals

    Vu = store.spaces["u"]
    au = BilinearForm(Vu, symmetric=True)
    if tangent:
        f = block.fields[0]
        terms = f.energy_terms(store.state({"u": Vu.TrialFunction()}, field=f),
                               store.state(old=True, field=f), ctx)
        au += Variation(_integrals(terms, ctx.extras.get("compile", "fast")))
    else:
        mu = ctx.material.elastic.mu
        u, v = Vu.TnT()
        au += (2 * mu * (1 - store.gf["d"]) ** 2
               * InnerProduct(Sym(grad(u)), Sym(grad(v))) * dx)
    return au


def _assemble(form, store, tangent: bool):
    if tangent:
        form.AssembleLinearization(store.gf["u"].vec)
    else:
        form.Assemble()


def _block_preconditioner(block, sim, kind: str, ptype: str):
    """(operator, seconds, parts): block-diagonal (u, p) preconditioner -- ``ptype`` (an
    NGSolve preconditioner) of the displacement form of :func:`_displacement_form` (the
    u-u tangent for ``kind`` "uu-block", linear elasticity for "up-block"), and the
    diagonal of the pressure mass matrix scaled by 1/mu + 1/K (the Schur complement
    B A^-1 B^T + M/K of an elastic u-u block). The seconds are those of building it beyond
    a plain assembly of the same displacement form (measured just before)."""
    from ngsolve import BilinearForm, IntRange, Preconditioner, Projector, dx
    from ngsolve.la import Embedding

    store, tangent = sim.store, kind == "uu-block"
    mu, K = sim.scene.material.elastic.mu, sim.scene.material.elastic.K
    plain = _displacement_form(block, store, sim.ctx, tangent)
    t0 = time.perf_counter()
    _assemble(plain, store, tangent)
    t_plain = time.perf_counter() - t0
    del plain
    au = _displacement_form(block, store, sim.ctx, tangent)
    t0 = time.perf_counter()
    pre_u = Preconditioner(au, ptype)
    _assemble(au, store, tangent)
    Vp = store.spaces["p"]
    p, q = Vp.TnT()
    mp = BilinearForm(Vp, symmetric=True)
    mp += (1 / mu + 1 / K) * p * q * dx
    mp.Assemble()
    ru, rp = block.ranges
    n = block.fes.ndof
    Eu = Embedding(n, IntRange(ru.start, ru.stop))
    Ep = Embedding(n, IntRange(rp.start, rp.stop))
    jac_p = mp.mat.CreateSmoother(Vp.FreeDofs())
    proj = Projector(block.freedofs, True)
    op = proj @ (Eu @ pre_u.mat @ Eu.T + Ep @ jac_p @ Ep.T) @ proj
    seconds = max(time.perf_counter() - t0 - t_plain, 0.0)
    # (the forms and preconditioners are returned to be kept alive with the operator)
    return op, seconds, (au, pre_u, mp, jac_p)


def _krylov(method: str, mat, pre):
    from ngsolve.krylovspace import CGSolver, GMResSolver, MinResSolver

    cls = {"cg": CGSolver, "gmres": GMResSolver, "minres": MinResSolver}[method]
    return cls(mat, pre, tol=TOL, maxiter=MAXITER)


def _true_residual(mat, x, b, free, work) -> float:
    work.data = b - mat * x
    r = work.FV().NumPy()[free]
    return float(np.linalg.norm(r) / np.linalg.norm(b.FV().NumPy()[free]))


def measure_block(block, sim, w, repeats: int) -> list[dict]:
    """Every configuration of :data:`CONFIGS` on the block's tangent and residual at the
    state ``w`` (a copy of the block's vector at its solve's start)."""
    from ngsolve import Preconditioner, Projector

    from ngcryo.solvers.newton import DIRECT_SOLVERS, UPDATABLE, _new_inverse

    free = np.array(list(block.freedofs), dtype=bool)
    a = _copy_form(block)
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        a.AssembleLinearization(w)
        walls.append(time.perf_counter() - t0)
    assembly = statistics.median(walls)
    mat = a.mat
    b = w.CreateVector()
    a.Apply(w, b)
    b.FV().NumPy()[~free] = 0.0
    x = b.CreateVector()
    work = b.CreateVector()
    direct = block.solver_cache.get("fallback", block.inverse)
    rows = []
    for label, kind, method, ptype in CONFIGS[block.name]:
        row = {"block": block.name, "ndof": block.fes.ndof, "free": int(free.sum()),
               "config": label, "kind": kind, "method": method, "preconditioner": ptype,
               "assembly_s": assembly, "update_s": None, "factor_nnz": None}
        solver = ptype if kind == "direct-named" else direct
        if kind == "direct":
            row["config"] = f"direct: {direct} (ngcryo" + (
                f", after the fallback from {block.inverse})" if direct != block.inverse
                else ")")
        setups, solves, mems, its, res = [], [], [], [], []
        try:
            for _ in range(repeats):
                if its and its[-1] >= MAXITER:  # not converged: not repeated
                    break
                op = keep = None
                gc.collect()
                rss0 = _rss_mb()
                if kind in ("direct", "direct-named"):
                    t0 = time.perf_counter()
                    op = _new_inverse(mat, block.freedofs, solver)
                    setups.append(time.perf_counter() - t0)
                elif kind == "jacobi":
                    t0 = time.perf_counter()
                    op = Projector(block.freedofs, True) @ mat.CreateSmoother(block.freedofs)
                    setups.append(time.perf_counter() - t0)
                elif kind == "tangent":  # beyond a plain assembly, measured just before
                    plain = _copy_form(block)
                    t0 = time.perf_counter()
                    plain.AssembleLinearization(w)
                    t_plain = time.perf_counter() - t0
                    del plain
                    ap = _copy_form(block)
                    t0 = time.perf_counter()
                    pre = Preconditioner(ap, ptype)
                    ap.AssembleLinearization(w)
                    setups.append(max(time.perf_counter() - t0 - t_plain, 0.0))
                    op = Projector(block.freedofs, True) @ pre.mat @ Projector(
                        block.freedofs, True)
                    keep = (ap, pre)
                else:  # uu-block, up-block
                    op, seconds, keep = _block_preconditioner(block, sim, kind, ptype)
                    setups.append(seconds)
                mems.append(_rss_mb() - rss0)
                x[:] = 0.0
                if kind in ("direct", "direct-named"):
                    t0 = time.perf_counter()
                    x.data = op * b
                    solves.append(time.perf_counter() - t0)
                    its.append(0)
                else:
                    solver = _krylov(method, mat, op)
                    t0 = time.perf_counter()
                    solver.Solve(b, x)
                    solves.append(time.perf_counter() - t0)
                    its.append(solver.iterations)
                res.append(_true_residual(mat, x, b, free, work))
            if kind in ("direct", "direct-named"):
                t_up = []
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    if hasattr(op, "Update") and solver in UPDATABLE:
                        op.Update()
                        t_up.append(time.perf_counter() - t0)
                row["update_s"] = statistics.median(t_up) if t_up else None
                params = getattr(op, "_params", None)
                if params is not None:
                    row["factor_nnz"] = int(params[17])
                row["solver"] = DIRECT_SOLVERS[solver][0]
            del op, keep
            row.update(setup_s=statistics.median(setups), solve_s=statistics.median(solves),
                       total_s=assembly + statistics.median(setups) + statistics.median(solves),
                       iterations=int(statistics.median(its)), residual=max(res),
                       memory_mb=statistics.median(mems), error=None)
        except Exception as err:  # noqa: BLE001 (a preconditioner not for this space)
            row.update(setup_s=None, solve_s=None, total_s=None, iterations=None, residual=None,
                       memory_mb=None, error=f"{type(err).__name__}: {err}"[:160])
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def measure(maxh: float, steps: int, repeats: int) -> tuple[list[dict], dict]:
    """Rows of every block at one mesh size, and the mesh's and state's description."""
    import ngcryo as nc
    import ngcryo.solvers.block as block_module

    t0 = time.perf_counter()
    sim = nc.Simulation(kidney_3d(maxh))
    build = time.perf_counter() - t0
    runs = iter(sim.steps())
    for _ in range(steps):
        next(runs)
    state = {"maxh": maxh, "ne": sim.mesh.ne, "nv": sim.mesh.nv, "t": sim.t,
             "steps_before": steps, "build_s": build,
             "frozen_fraction": float(np.mean(sim.store.gf["phi"].vec.FV().NumPy() < 0.5)),
             "d_max": float(sim.store.gf["d"].vec.FV().NumPy().max())}
    rows: list = []
    done: set = set()
    original = block_module.newton_solve

    def intercept(a, gf, *args, **kw):
        name = args[6] if len(args) > 6 else kw.get("name")
        if name not in done:
            done.add(name)
            block = next(b for b in sim.blocks if b.name == name)
            w = gf.vec.CreateVector()
            w.data = gf.vec
            rows.extend(dict(r, maxh=maxh, ne=sim.mesh.ne) for r in
                        measure_block(block, sim, w, repeats))
        return original(a, gf, *args, **kw)

    block_module.newton_solve = intercept
    try:
        next(runs)
    finally:
        block_module.newton_solve = original
    state["t_measured"] = sim.t
    return rows, state


def converged(r: dict, tolerance: float = TOL, maxiter: int = MAXITER) -> bool:
    """A row's solve reached the tolerance: the block's direct solve, a named direct solve
    that passes Newton's check (``newton.SOLVE_TOLERANCE``), or Krylov iterations below the
    cap with a true relative residual within 10x the tolerance."""
    from ngcryo.solvers.newton import SOLVE_TOLERANCE

    if r.get("setup_s") is not None and r["kind"] == "direct-named":
        return r["residual"] <= SOLVE_TOLERANCE
    return r.get("setup_s") is not None and (r["kind"] == "direct" or (
        r["iterations"] < maxiter and r["residual"] <= 10 * tolerance))


def fits(rows: list, tolerance: float = TOL, maxiter: int = MAXITER) -> dict:
    """(block, configuration) -> exponent of setup + solve against the block's free dofs
    (log-log least squares), for the configurations that reached the tolerance
    (:func:`converged`) at two sizes or more."""
    out = {}
    for key in dict.fromkeys((r["block"], r["config"]) for r in rows):
        pts = [(r["free"], r["setup_s"] + r["solve_s"]) for r in rows
               if (r["block"], r["config"]) == key and converged(r, tolerance, maxiter)
               and r["setup_s"] + r["solve_s"] > 0]
        if len({n for n, _ in pts}) >= 2:
            x = np.log([n for n, _ in pts])
            y = np.log([t for _, t in pts])
            out[key] = (float(np.polyfit(x, y, 1)[0]), len(pts))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.solvers_3d",
                                description=__doc__.splitlines()[0])
    p.add_argument("--maxh", default="2e-3,3.5e-4,2.7e-4",
                   help="element sizes [m], comma separated")
    p.add_argument("--steps", type=int, default=3, help="steps run before the measured one")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1, help="ngsolve.SetNumThreads")
    p.add_argument("--out", default=str(HERE / "results"))
    args = p.parse_args(argv)
    if args.repeats < 1 or args.steps < 0 or args.threads < 1:
        print("solvers_3d: error: --repeats and --threads must be >= 1, --steps >= 0",
              file=sys.stderr)
        return 2
    import ngsolve

    from . import report

    ngsolve.SetNumThreads(args.threads)
    sizes = [float(v) for v in args.maxh.split(",")]
    rows, states = [], []
    start = time.perf_counter()
    for maxh in sizes:
        r, s = measure(maxh, args.steps, args.repeats)
        rows += r
        states.append(s)
        print(json.dumps(s), flush=True)
    cmd = ("python -m benchmarks.solvers_3d " + " ".join(argv if argv is not None
                                                            else sys.argv[1:])).strip()
    rec = {"kind": "solvers-3d", "command": cmd, **report.context(), "repeats": args.repeats,
           "threads": args.threads, "tolerance": TOL, "maxiter": MAXITER,
           "env": {k: os.environ.get(k) for k in ("MKL_NUM_THREADS", "OMP_NUM_THREADS")},
           "conditions": "small meshes (the target is ~50k tetrahedra); the 2 cores were "
                         "shared with other long computations, run with nice -n 10, so "
                         "only ratios within this run compare",
           "wall_s": time.perf_counter() - start, "states": states, "rows": rows}
    report.write("solvers-3d", rec, Path(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
