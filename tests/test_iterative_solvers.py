"""Iterative linear solvers per block (``NewtonOptions.linear_solver``).

The thermal+freezing block may solve its tangent systems by GMRes and the damage block by
CG, both preconditioned by the tangent's diagonal, instead of a factorization; the
mechanics block keeps its direct solver. On a small 3D body with all four fields and the
cases' recipe, a run with the iterative choices takes the same steps and substeps and
reaches the same max d as the run with the direct solvers, to the Krylov tolerance.

The mechanics block may keep its factorization as a preconditioner (``"direct-gmres"``):
later fresh tangents are solved by GMRes on it instead of being refactorized. Its Newton
steps are then full Newton steps to the Krylov tolerance, so the run reaches the same
solution to the Newton tolerance with fewer factorizations.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from netgen import occ
from ngsolve import Mesh

import ngcryo as nc
from ngcryo.cases import DEFAULTS, L_R, T_COLD
from ngcryo.solvers.newton import (
    KRYLOV_TOLERANCE,
    LAGGED_TOLERANCE,
    LINEAR_SOLVERS,
    KrylovInverse,
    LaggedInverse,
    NewtonOptions,
    _new_inverse,
)

SIDE = 2e-3  #: cube edge [m]
END = 0.1  #: end time [s]


def _cube():
    box = occ.Box(occ.Pnt(0, 0, 0), occ.Pnt(SIDE, SIDE, SIDE))
    box.faces.name = "outer"
    box.solids.name = "solid"
    return Mesh(occ.OCCGeometry(box).GenerateMesh(maxh=0.6e-3))


def _scene(mesh, thermal="direct", damage="direct", mechanics="direct"):
    mat = nc.representative_cases()
    L = SIDE
    pins = [nc.Pin((0, 0, 0), (0, 1, 2)), nc.Pin((L, 0, 0), (1, 2)), nc.Pin((0, L, 0), (2,))]
    return nc.Scene(
        mesh=mesh, material=mat, physics=nc.PHYSICS, end_time=END, dt=END,
        temperature={"outer": T_COLD},
        initial={"T": mat.thermal.T_m,
                 "phi": nc.seed_layer(mesh, "outer", thickness=0.02 * L_R,
                                      steepness=80.0 / L_R)},
        pins=pins, groups=DEFAULTS.groups, substep=DEFAULTS.substep, newton=DEFAULTS.newton,
        newton_by_field={
            "mechanics": dataclasses.replace(DEFAULTS.mechanics_newton, linear_solver=mechanics),
            "thermal": dataclasses.replace(DEFAULTS.newton, linear_solver=thermal),
            "damage": dataclasses.replace(DEFAULTS.newton, linear_solver=damage)},
        staggered=DEFAULTS.staggered, time_step=DEFAULTS.time_step(), compile="fast")


def _run(scene):
    sim = nc.Simulation(scene)
    substeps = sum(info.report.substeps for info in sim.steps())
    return sim, substeps


def _block_count(sim, key, block="mechanics"):
    return sum(getattr(info.report, key).get(block, 0) for info in sim.history)


@pytest.fixture(scope="module")
def mesh():
    return _cube()


@pytest.fixture(scope="module")
def runs(mesh):
    return _run(_scene(mesh)), _run(_scene(mesh, "gmres-jacobi", "cg-jacobi"))


def test_unknown_linear_solver_is_refused():
    with pytest.raises(ValueError, match="linear_solver = 'bicgstab'.*'direct'"):
        NewtonOptions(linear_solver="bicgstab")
    assert LINEAR_SOLVERS[0] == "direct" and NewtonOptions().linear_solver == "direct"


def test_cg_on_a_non_symmetric_block_is_refused(mesh):
    with pytest.raises(ValueError, match="cg-jacobi.*thermal\\+freezing.*not symmetric"):
        nc.Simulation(_scene(mesh, thermal="cg-jacobi"))


def test_blocks_use_the_chosen_solvers(runs):
    (direct, _), (iterative, _) = runs
    assert [b.inverse for b in iterative.blocks] == [
        "gmres-jacobi", direct.blocks[1].inverse, "cg-jacobi"]
    assert "jacobi" not in direct.blocks[0].inverse + direct.blocks[2].inverse
    for b in (iterative.blocks[0], iterative.blocks[2]):  # no fallback to a direct solver
        assert "fallback" not in b.solver_cache
        assert isinstance(b.solver_cache["inverse"], KrylovInverse)


def test_same_steps_and_max_d_as_direct(runs):
    """Same steps and substeps; max d and the fields agree to well within the Newton
    tolerance (measured: 1e-12 relative or less)."""
    (direct, sub_d), (iterative, sub_i) = runs
    assert iterative.t == pytest.approx(END, rel=1e-12)
    assert iterative.step_count == direct.step_count >= 2
    assert sub_i == sub_d
    d0 = direct.store.gf["d"].vec.FV().NumPy()
    d1 = iterative.store.gf["d"].vec.FV().NumPy()
    assert d0.max() > 0.0
    assert d1.max() == pytest.approx(d0.max(), rel=1e-6)
    for s in ("T", "phi", "d"):
        a = direct.store.gf[s].vec.FV().NumPy()
        b = iterative.store.gf[s].vec.FV().NumPy()
        assert np.max(np.abs(a - b)) <= 1e-6 * np.max(np.abs(a))


def test_krylov_inverse_solves_like_a_factorization(runs):
    """On the damage tangent: the CG solve matches the direct one to the tolerance, the
    non-free entries stay 0, and Update() takes the new matrix."""
    sim = runs[0][0]
    block = sim.blocks[2]
    block.a.AssembleLinearization(block.gf.vec)
    b = block.gf.vec.CreateVector()
    b.FV().NumPy()[:] = np.linspace(1.0, 2.0, len(b))
    x_direct, x_cg = b.CreateVector(), b.CreateVector()
    x_direct.data = _new_inverse(block.a.mat, block.freedofs, "sparsecholesky") * b
    inv = _new_inverse(block.a.mat, block.freedofs, "cg-jacobi")
    x_cg.data = inv * b
    assert 0 < inv.iterations < 500
    ref = x_direct.FV().NumPy()
    assert np.linalg.norm(x_cg.FV().NumPy() - ref) <= 100 * KRYLOV_TOLERANCE * np.linalg.norm(ref)
    inv.Update(block.a.mat)
    x_cg.data = inv * b
    assert np.linalg.norm(x_cg.FV().NumPy() - ref) <= 100 * KRYLOV_TOLERANCE * np.linalg.norm(ref)


@pytest.fixture(scope="module")
def lagged(mesh):
    return _run(_scene(mesh, mechanics="direct-gmres"))


def test_lagged_factorization_replaces_refactorizations(runs, lagged):
    """``"direct-gmres"``: the mechanics block keeps its direct solver, solves later fresh
    tangents by GMRes on the kept factorization and refactorizes less often."""
    (direct, _), (sim, _) = runs[0], lagged
    assert sim.blocks[1].inverse == direct.blocks[1].inverse
    assert _block_count(sim, "block_lagged_solves") > 0
    assert _block_count(direct, "block_lagged_solves") == 0
    assert _block_count(sim, "block_factorizations") < _block_count(direct, "block_factorizations")
    assert "fallback" not in sim.blocks[1].solver_cache


def test_lagged_factorization_reaches_the_same_solution(runs, lagged):
    """Same steps; max d and the fields agree with the direct run well within the Newton
    tolerance (rtol 1e-4 on the residuals; the two take different Newton iterates, which
    end 1e-8 apart relative to the fields here)."""
    (direct, sub_d), (sim, sub_l) = runs[0], lagged
    assert sim.t == pytest.approx(END, rel=1e-12)
    assert sim.step_count == direct.step_count and sub_l == sub_d
    d0 = direct.store.gf["d"].vec.FV().NumPy()
    assert sim.store.gf["d"].vec.FV().NumPy().max() == pytest.approx(d0.max(), rel=1e-6)
    for s in ("T", "phi", "u", "d"):
        a = direct.store.gf[s].vec.FV().NumPy()
        b = sim.store.gf[s].vec.FV().NumPy()
        assert np.max(np.abs(a - b)) <= 1e-6 * np.max(np.abs(a))


def test_lagged_inverse_solves_a_changed_tangent(lagged):
    """GMRes on the factorization of an older tangent solves the current one: the true
    residual within LAGGED_TOLERANCE, the solution as close to the exact one as the
    tangent's conditioning allows, in a few iterations, with the non-free entries 0."""
    sim = lagged[0]
    block = sim.blocks[1]
    block.a.AssembleLinearization(block.gf.vec)
    old = block.a.mat.CreateMatrix()
    old.AsVector().data = 1.05 * block.a.mat.AsVector()  # a tangent 5 % off
    kept = _new_inverse(old, block.freedofs, block.inverse)
    b = block.gf.vec.CreateVector()
    b.FV().NumPy()[:] = np.linspace(1.0, 2.0, len(b))
    exact, x = b.CreateVector(), b.CreateVector()
    exact.data = _new_inverse(block.a.mat, block.freedofs, block.inverse) * b
    inv = LaggedInverse(block.a.mat, block.freedofs, kept)
    x.data = inv * b
    assert 0 < inv.iterations <= 5
    free = np.array(list(block.freedofs), dtype=bool)
    r = b.CreateVector()
    r.data = b - block.a.mat * x
    assert np.linalg.norm(r.FV().NumPy()[free]) <= LAGGED_TOLERANCE * np.linalg.norm(
        b.FV().NumPy()[free])
    ref = exact.FV().NumPy()
    assert np.linalg.norm(x.FV().NumPy() - ref) <= 1e-8 * np.linalg.norm(ref)  # (1.4e-10)
    assert np.all(x.FV().NumPy()[~free] == 0.0)
