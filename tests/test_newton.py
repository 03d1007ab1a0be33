"""The Newton solver's economies leave the solution unchanged.

* ``Inverse.Update()`` (symbolic analysis reused) solves the *re-assembled* tangent exactly,
  for every direct solver that uses it (sparsecholesky; pardiso, non-symmetric and on a
  symmetric form's stored triangle): the residual of the solve is round-off, while the
  stale factorization's is not.
* The residual norms per symbol are those of its free entries.
* ``first_step_growth`` takes a time step's first full step although it raises the residual
  (a load step) and reaches the analytical solution in two iterations, where a monotone
  line search halves it and needs four.
* Every fresh factorization's solve is checked: an inaccurate direct solver (pardiso's
  perturbed pivots on a millimetre-size 3D u--p system) is replaced by an exact one, so
  that a linear system still takes one Newton step.
* ``monotonicity="correction"`` takes undamped Newton steps on a badly scaled system where
  the residual test cuts them, with the iterates of plain Newton (affine covariance).
* Modified Newton (a kept factorization's step taken while it decreases the residual) and the
  (T, phi) substep predictor change the iterates, not the solution: on the same steps the
  fields agree with full Newton from the last substep to the Newton tolerance.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from ngsolve import H1, BilinearForm, GridFunction, Variation, dx, grad, x, y
from ngsolve.meshes import MakeStructured2DMesh

from ngcryo import Simulation
from ngcryo.cases import case1
from ngcryo.solvers.block import available_inverse
from ngcryo.solvers.newton import (
    UPDATABLE,
    NewtonOptions,
    _factorize,
    _norm_selectors,
    _norms,
    matching_available,
    newton_solve,
)


def _nonlinear_form(symmetric: bool):
    """On the unit square, u = 0 on the boundary, a tangent that depends on the state:
    symmetric, the energy (1 + u^2) |grad u|^2 / 2 + u^4 / 4 - u (a ``Variation``); else the
    residual of -lap u + u^3 + 5 u du/dx = 1."""
    mesh = MakeStructured2DMesh(quads=True, nx=12, ny=12)
    V = H1(mesh, order=2, dirichlet=".*")
    u, v = V.TnT()
    a = BilinearForm(V, symmetric=symmetric)
    if symmetric:
        a += Variation((0.5 * (1 + u * u) * grad(u) * grad(u) + u ** 4 / 4 - u) * dx)
    else:
        a += (grad(u) * grad(v) + u ** 3 * v + 5.0 * u * grad(u)[0] * v - v) * dx
    return V, a


@pytest.mark.parametrize("solver", UPDATABLE)
def test_update_refactorizes_the_reassembled_tangent(solver):
    symmetric = solver != "pardiso"
    if solver.startswith("pardiso") and available_inverse(False) != "pardiso":
        pytest.skip("MKL pardiso not loadable")
    if solver == "pardiso-matching" and not matching_available():
        pytest.skip("no NGSolve MKL pardiso wrapper")
    V, a = _nonlinear_form(symmetric)
    gf = GridFunction(V)
    cache: dict = {}
    first = _factorize(a, gf.vec, V.FreeDofs(), solver, cache)
    gf.Set(10 * x * (1 - x) * y * (1 - y) * (1 + x))  # a state with another tangent
    rhs = gf.vec.CreateVector()
    rhs.FV().NumPy()[:] = np.random.default_rng(0).standard_normal(V.ndof)
    free = np.array(list(V.FreeDofs()), dtype=bool)
    rhs.FV().NumPy()[~free] = 0.0
    sol, check = rhs.CreateVector(), rhs.CreateVector()

    def residual(inverse) -> float:
        sol.data = inverse * rhs
        check.data = a.mat * sol
        return float(np.max(np.abs((check.FV().NumPy() - rhs.FV().NumPy())[free])))

    a.AssembleLinearization(gf.vec)
    stale = residual(first)
    updated = _factorize(a, gf.vec, V.FreeDofs(), solver, cache)
    assert updated is first  # the same object, refactorized in place
    assert stale > 1e-2 and residual(updated) < 1e-11, (stale, residual(updated))


def test_residual_norms_are_those_of_the_free_entries():
    """The per-symbol norms (slices and 0/1 masks) equal the norms of each symbol's free
    entries taken one by one; a fully free symbol and one with fixed entries (whose residual
    is large, as at Dirichlet dofs) both."""
    rng = np.random.default_rng(1)
    ranges = [slice(0, 7), slice(7, 20)]
    free = np.ones(20, dtype=bool)
    free[[8, 11, 19]] = False
    vec = rng.standard_normal(20)
    vec[~free] = 1e8
    expected = [float(np.sqrt(sum(vec[i] ** 2 for i in range(r.start, r.stop) if free[i])))
                for r in ranges]
    assert _norms(vec, _norm_selectors(free, ranges)) == pytest.approx(expected, rel=1e-14)


def _case1_lines(predictor: bool, full_newton: bool = False):
    """Case I, 12^2, to 0.4 s on fixed steps (0.05 s, (T, phi) substeps 0.01 s): T, phi, d
    and the (T, phi) Newton iterations; ``full_newton``: a fresh tangent every iteration."""
    scene = case1(n=12, dt=0.05, end_time=0.4).scene
    newton = {}
    if full_newton:
        newton = dict(newton=dataclasses.replace(scene.newton, reuse_factorization=False),
                      newton_by_field={k: dataclasses.replace(v, reuse_factorization=False)
                                       for k, v in scene.newton_by_field.items()})
    scene = dataclasses.replace(scene, substep=0.01, **newton, time_step=dataclasses.replace(
        scene.time_step, target_change={}, adapt_substeps=False, predictor=predictor,
        substep_tolerance={}, first_step_fraction=1.0))
    sim = Simulation(scene)
    its = substeps = 0
    for info in sim.steps():
        its += info.report.newton_iterations["thermal+freezing"]
        substeps += info.report.substeps
    return ({s: sim.store.gf[s].vec.FV().NumPy().copy() for s in ("T", "phi", "d")},
            its, substeps)


def test_predictor_and_modified_newton_keep_the_solution():
    full, _, n_full = _case1_lines(predictor=False, full_newton=True)
    plain, its_plain, n_plain = _case1_lines(predictor=False)
    predicted, its_predicted, n_predicted = _case1_lines(predictor=True)
    assert n_full == n_plain == n_predicted == 40
    assert its_predicted < its_plain  # what the predictor is for
    for s, ref in full.items():  # rtol = xtol = 1e-4 of the cases
        scale = max(np.max(np.abs(ref)), 1e-300)
        for run in (plain, predicted):
            diff = np.max(np.abs(run[s] - ref)) / scale
            assert diff < 1e-5, (s, diff)



def _load_step_problem(first_step_growth):
    """Two global unknowns, r1 = u1 - u2^2 - 1, r2 = u2 - 3 (unit square, so the integrals
    are the residuals), from (0, 0): solution (10, 3). The full first Newton step, to (1, 3),
    balances r2 -- the "load" -- and raises |r| from 3.2 to 9, as a step of Case I's
    mechanics moves its
    eigenstrain increment from the pressure to the force equation; Newton then ends in one
    step. A monotone line search halves that first step instead, and stalls."""
    from ngsolve import NumberSpace

    mesh = MakeStructured2DMesh(quads=True, nx=1, ny=1)
    V = NumberSpace(mesh) * NumberSpace(mesh)
    (u1, u2), (v1, v2) = V.TnT()
    a = BilinearForm(V)
    a += ((u1 - u2 * u2 - 1.0) * v1 + (u2 - 3.0) * v2) * dx
    gf = GridFunction(V)
    opts = NewtonOptions(rtol=1e-12, xtol=1e-12, max_growth=1.0,
                         first_step_growth=first_step_growth)
    report = newton_solve(a, gf, V.FreeDofs(), [slice(0, 1), slice(1, 2)], [1.0, 1.0],
                          available_inverse(False), opts, cache={})
    return [gf.components[k].vec[0] for k in range(2)], report


def test_first_step_growth_takes_the_load_step():
    (u1, u2), first = _load_step_problem(10.0)
    assert (u1, u2) == pytest.approx((10.0, 3.0), rel=1e-10)
    assert first.residuals[1] == pytest.approx([9.0, 0.0], abs=1e-12)  # the full step taken
    assert first.iterations == 2
    # monotone: the first step is halved, and Newton needs twice the iterations
    _, monotone = _load_step_problem(None)
    assert monotone.residuals[1] == pytest.approx([2.75, 1.5], abs=1e-12)
    assert monotone.iterations == 4


def _small_pressure_system(side: float):
    """The linear u--p saddle point of slightly compressible elasticity on a cube of edge
    ``side`` (P2 x P1 on 162 tetrahedra, u = 0 on one face, mu = 10 kPa, K = 1000 mu), with a
    load in the pressure rows only (as an eigenstrain gives): its p--p block ~h^3/K lies
    ~1e-16 below the u--u block ~mu h at side = 2 mm, 1e-10 at 1 m."""
    from ngsolve import H1, InnerProduct, VectorH1, div
    from ngsolve import Grad as G
    from ngsolve.meshes import MakeStructured3DMesh

    mesh = MakeStructured3DMesh(hexes=False, nx=3, ny=3, nz=3,
                                mapping=lambda a, b, c: (side * a, side * b, side * c))
    V = VectorH1(mesh, order=2, dirichlet="left") * H1(mesh, order=1)
    (u, p), (v, q) = V.TnT()
    mu, K = 1e4, 1e7
    a = BilinearForm(V, symmetric=True)
    a += (mu * InnerProduct(G(u), G(v)) + p * div(v) + q * div(u) - p * q / K
          - 1e-3 * (1 + x / side) * q) * dx
    gf = GridFunction(V)
    n_u = V.components[0].ndof
    return a, gf, V.FreeDofs(), [slice(0, n_u), slice(n_u, V.ndof)], [side, mu]


@pytest.mark.parametrize("solver", ["pardiso-symmetric", "pardiso-matching",
                                    "sparsecholesky"])
def test_newton_solves_a_millimetre_3d_pressure_system_in_one_step(solver, caplog):
    """A linear system is solved by one Newton step whatever the direct solver: a solver
    whose solve misses ``SOLVE_TOLERANCE`` (pardiso's symmetric-indefinite LDL^T perturbs the
    pressure pivots of a millimetre-size 3D u--p tangent: relative residual ~0.5) is
    replaced by its exact fallback, and the run says so once; with scaling and weighted
    matching (``pardiso-matching``, the 3D blocks' solver) pardiso needs no fallback."""
    if solver.startswith("pardiso") and available_inverse(False) != "pardiso":
        pytest.skip("MKL pardiso not loadable")
    if solver == "pardiso-matching" and not matching_available():
        pytest.skip("no NGSolve MKL pardiso wrapper")
    a, gf, free, ranges, scales = _small_pressure_system(2e-3)
    opts = NewtonOptions(rtol=1e-10, xtol=1e-12)
    cache: dict = {}
    with caplog.at_level("WARNING", logger="ngcryo"):
        report = newton_solve(a, gf, free, ranges, scales, solver, opts, cache=cache)
    # residuals weighted by the symbols' scales (work-like, comparable): one step leaves
    # round-off (u's own residual starts at 0, p's is the load)
    work = [math.hypot(*(sc * r for sc, r in zip(scales, norms))) for norms in report.residuals]
    assert work[1] <= 1e-10 * work[0], report.residuals
    switched = [rec.message for rec in caplog.records if "relative residual" in rec.message]
    if solver == "pardiso-symmetric":
        assert cache.get("fallback") == "sparsecholesky" and len(switched) == 1, switched
    else:
        assert "fallback" not in cache and not switched


def _scaled_cubic(weight, monotonicity):
    """Two global unknowns, r1 = weight (u1^3 + u2 - 2), r2 = u1 - u2, from (1.5, -1.3);
    solution (1, 1). Undamped Newton converges quadratically from there (5 iterations),
    but its first step raises |r| from 75 to 568 at weight 1e3 (the monotone residual
    test creeps: 13 iterations); Newton's iterates do not depend on the weight (affine
    covariance), a residual line search does. Full Newton (a fresh tangent every
    iteration)."""
    from ngsolve import NumberSpace

    mesh = MakeStructured2DMesh(quads=True, nx=1, ny=1)
    V = NumberSpace(mesh) * NumberSpace(mesh)
    (u1, u2), (v1, v2) = V.TnT()
    a = BilinearForm(V)
    a += (weight * (u1 ** 3 + u2 - 2.0) * v1 + (u1 - u2) * v2) * dx
    gf = GridFunction(V)
    gf.components[0].vec[0], gf.components[1].vec[0] = 1.5, -1.3
    opts = NewtonOptions(rtol=1e-12, xtol=1e-12, max_growth=1.0, max_its=40,
                         reuse_factorization=False, monotonicity=monotonicity)
    report = newton_solve(a, gf, V.FreeDofs(), [slice(0, 1), slice(1, 2)], [1.0, 1.0],
                          available_inverse(False), opts, cache={})
    return [gf.components[k].vec[0] for k in range(2)], report


def _undamped_newton_residuals(weight, steps):
    """|r1|, |r2| along plain Newton for _scaled_cubic, in numpy (the independent truth)."""
    z = np.array([1.5, -1.3])
    out = []
    for _ in range(steps):
        r = np.array([weight * (z[0] ** 3 + z[1] - 2.0), z[0] - z[1]])
        out.append(np.abs(r))
        jac = np.array([[weight * 3.0 * z[0] ** 2, weight], [1.0, -1.0]])
        z = z - np.linalg.solve(jac, r)
    return out


def test_natural_monotonicity_takes_newton_steps_whatever_the_equation_scaling():
    """``monotonicity="correction"`` (Deuflhard's test) takes the undamped Newton steps on
    the badly scaled system: its residuals are plain Newton's (numpy) and those of the
    unscaled system times the weight (affine covariance), ending at (1, 1); the monotone
    residual test cuts the first step and needs more iterations."""
    (u1, u2), natural = _scaled_cubic(1e3, "correction")
    assert (u1, u2) == pytest.approx((1.0, 1.0), abs=1e-12)
    truth = _undamped_newton_residuals(1e3, len(natural.residuals))
    assert natural.residuals[1][0] == pytest.approx(568.0, rel=2e-3)  # the step that rises
    for got, want in zip(natural.residuals, truth):
        assert got == pytest.approx(want, rel=1e-8, abs=1e-12)
    _, unscaled = _scaled_cubic(1.0, "correction")
    for k in range(3):  # the same iterates (later ones are round-off)
        assert natural.residuals[k][0] == pytest.approx(1e3 * unscaled.residuals[k][0],
                                                        rel=1e-8)
        assert natural.residuals[k][1] == pytest.approx(unscaled.residuals[k][1], rel=1e-8)
    (v1, v2), monotone = _scaled_cubic(1e3, "residual")
    assert (v1, v2) == pytest.approx((1.0, 1.0), abs=1e-10)
    assert monotone.residuals[1][0] < 0.5 * natural.residuals[1][0]  # first step cut
    assert monotone.iterations > natural.iterations


@pytest.mark.parametrize("order", [1, 2])
def test_substep_predictor_is_exact_for_polynomials_of_its_order(order):
    """The substep predictor (``TimeStepOptions.predictor_order``) extrapolates the last
    levels at unequal spacings (h = 0.03 s after 0.02 s and 0.01 s): exact for a trajectory
    of its order (to rounding), wrong for the next order (the quadratic term 7 t^2 of T
    leaves the linear predictor 7 h (h + h1) = 0.105 K off)."""
    sim = Simulation(case1(n=2, end_time=0.1).scene)
    sim.initialise()
    store = sim.store
    levels = {"now": 0.05, "before": 0.03, "before2": 0.02}
    h, t_new = 0.03, 0.08

    def trajectory(t, degree):
        return {"T": 250.0 + 40.0 * t + (7.0 * t * t if degree == 2 else 0.0),
                "phi": 0.2 + 3.0 * t + (5.0 * t * t if degree == 2 else 0.0)}

    for degree in (1, 2):
        now, before, before2 = (trajectory(levels[k], degree)
                                for k in ("now", "before", "before2"))
        for sym, value in now.items():
            store.gf_old[sym].vec.FV().NumPy()[:] = value
        sim.substepper.set_levels(before, before2)
        sim.substepper.predict(h, 0.02, 0.01 if order == 2 else None)
        exact = trajectory(t_new, degree)
        errors = {s: float(np.max(np.abs(store.gf[s].vec.FV().NumPy() - exact[s])))
                  for s in ("T", "phi")}
        if degree <= order:
            assert errors["T"] < 1e-10 and errors["phi"] < 1e-13, (degree, errors)
        else:
            assert errors["T"] == pytest.approx(7.0 * h * (h + 0.02), rel=1e-9)


def test_symmetric_blocks_on_3d_meshes_take_pardiso_with_matching():
    """A symmetric block's direct solver: pardiso-symmetric in 2D (unchanged), pardiso with
    scaling and weighted matching in 3D, where the perturbed pivots of the u--p tangent
    would make every solve miss SOLVE_TOLERANCE."""
    if available_inverse(False) != "pardiso" or not matching_available():
        pytest.skip("MKL pardiso or NGSolve's wrapper not available")
    assert available_inverse(True) == available_inverse(True, 2) == "pardiso-symmetric"
    assert available_inverse(True, 3) == "pardiso-matching"
    assert available_inverse(False, 3) == "pardiso"
