"""Meshes that follow the front (ngcryo.adaptivity): the mesh builder, the front finder and
the transfer of the restartable state between meshes, against exact values."""

import dataclasses

import numpy as np
import pytest
from ngsolve import H1, GridFunction, Mesh, VectorH1, x, y
from ngsolve.comp import IntegrationRuleSpace

from ngcryo.adaptivity import (AdaptOptions, AdaptiveRun, _move_history, adapted_mesh,
                               front_points, history_transfer_error, transfer)
from ngcryo.cases import L_R, case1
from ngcryo.geometry import square_mesh
from ngcryo.simulation import Simulation


def _case1_on_triangles(n, end_time):
    case = case1(n=n, grading=1.5, end_time=end_time)
    return dataclasses.replace(case.scene, mesh=square_mesh(L_R, n=n, grading=1.5,
                                                            quads=False))


@pytest.fixture(scope="module")
def stepped():
    """Case I on 8 x 8 graded triangles after a few steps (damage and history non-zero)."""
    sim = Simulation(_case1_on_triangles(8, 0.2))
    for info in sim.steps():
        if info.step == 3:
            break
    assert sim.fields["damage"].history.vec.FV().NumPy().max() > 0
    return sim


def test_transfer_to_the_same_mesh_is_the_identity(stepped):
    new = transfer(stepped, Mesh(stepped.mesh.ngmesh.Copy()))
    for sym, gf in stepped.store.gf.items():
        a, b = gf.vec.FV().NumPy(), new.store.gf[sym].vec.FV().NumPy()
        assert np.max(np.abs(a - b)) <= 1e-12 * max(np.max(np.abs(a)), 1e-300), sym
    for name in ("history", "history_old"):
        a = getattr(stepped.fields["damage"], name).vec.FV().NumPy()
        b = getattr(new.fields["damage"], name).vec.FV().NumPy()
        assert np.array_equal(a, b), name
    assert (new.t, new.step_count) == (stepped.t, stepped.step_count)
    assert new.controller.state_dict() == stepped.controller.state_dict()


def test_fields_move_exactly_to_a_refined_mesh(stepped):
    """Nodal interpolation of a P2 (u) or P1 (T, phi, d) field onto a refinement of its
    mesh reproduces it: the old field is a polynomial on each new cell."""
    fine = Mesh(stepped.mesh.ngmesh.Copy())
    fine.Refine()
    new = transfer(stepped, fine)
    rng = np.random.default_rng(1)
    pts = rng.uniform(0.01 * L_R, 0.99 * L_R, size=(200, 2))
    for sym in ("T", "phi", "u", "d"):
        a = np.asarray(stepped.store.gf[sym](stepped.mesh(pts[:, 0], pts[:, 1])))
        b = np.asarray(new.store.gf[sym](fine(pts[:, 0], pts[:, 1])))
        assert np.max(np.abs(a - b)) <= 1e-10 * max(np.max(np.abs(a)), 1e-300), sym


def test_history_of_a_polynomial_moves_exactly():
    """H fitted per cell by a polynomial of the history's order: a quartic H is moved to a
    refined mesh without error (and a round trip of a rough H is measured, not zero)."""
    mesh = square_mesh(1.0, n=4, quads=False)
    fine = Mesh(mesh.ngmesh.Copy())
    fine.Refine()
    quartic = 1.0 + x ** 4 + 2 * x * y ** 3 + y ** 2
    old = GridFunction(IntegrationRuleSpace(mesh, order=4))
    old.Interpolate(quartic)
    new = GridFunction(IntegrationRuleSpace(fine, order=4))
    _move_history(old, new, 4)
    exact = GridFunction(new.space)
    exact.Interpolate(quartic)
    assert np.max(np.abs(new.vec.FV().NumPy() - exact.vec.FV().NumPy())) < 1e-10


def test_history_round_trip_error_is_measured(stepped):
    fine = Mesh(stepped.mesh.ngmesh.Copy())
    fine.Refine()
    err = history_transfer_error(stepped, fine)
    assert 0.0 <= err["mean_relative_change"] <= err["max_relative_change"] < 0.1


def test_front_points_lie_on_the_front():
    """phi = a steep profile across x = 0.37: every front point is within a cell of the
    line, and the front is found across the whole height."""
    mesh = square_mesh(1.0, n=16, quads=False)
    phi = GridFunction(H1(mesh, order=1))
    phi.Interpolate(0.5 + 0.5 * (x - 0.37) / (0.001 + ((x - 0.37) ** 2) ** 0.5))
    pts = front_points(phi, mesh)
    h = 1.0 / 16
    assert np.all(np.abs(pts[:, 0] - 0.37) <= h)
    assert np.ptp(pts[:, 1]) >= 1.0 - 2 * h


def test_adapted_mesh_meets_the_size_near_the_front():
    base = square_mesh(1.0, n=8, quads=False)
    cells = base.ne
    options = AdaptOptions(h_front=0.02, band=0.05)
    front = np.column_stack([np.full(50, 0.5), np.linspace(0, 1, 50)])
    from ngcryo.adaptivity import _cell_sizes, _cells, _size_function

    mesh = adapted_mesh(base, _size_function(options, front))
    assert base.ne == cells  # the base is not changed
    centres, longest = _cell_sizes(*_cells(mesh))
    near = np.abs(centres[:, 0] - 0.5) < options.band
    assert near.any() and np.all(longest[near] <= options.h_front * (1 + 1e-9))
    assert longest[np.abs(centres[:, 0] - 0.5) > 0.4].min() > 4 * options.h_front


def test_adaptive_run_without_refinement_is_the_static_run():
    """h_front above every cell: the adaptive run never changes the mesh and repeats the
    static run exactly."""
    scene = _case1_on_triangles(8, 0.15)
    static = Simulation(scene)
    d_static = [float(np.max(static.store.gf["d"].vec.FV().NumPy()))
                for _ in static.steps()]
    run = AdaptiveRun(scene, AdaptOptions(h_front=L_R))
    d_adapt = [float(np.max(run.sim.store.gf["d"].vec.FV().NumPy())) for _ in run.steps()]
    assert run.sim.mesh.ne == scene.mesh.ne
    assert d_adapt == d_static


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match="h_front"):
        AdaptOptions(h_front=-1.0)
    with pytest.raises(ValueError, match="phi_band"):
        AdaptOptions(h_front=1e-4, phi_band=(0.6, 0.9))
    with pytest.raises(ValueError, match="triangles"):
        AdaptiveRun(case1(n=4, end_time=0.1).scene, AdaptOptions(h_front=1e-4))


def test_adaptive_run_follows_the_front():
    """A refined band that the front leaves: the mesh is re-built, the front stays in cells
    of at most h_front, phi and d stay in [0, 1], d never decreases, and each transfer
    changes max H by less than 5 %."""
    options = AdaptOptions(h_front=4e-4, band=2e-4)
    scene = _case1_on_triangles(8, 0.4)
    run = AdaptiveRun(scene, options)
    from ngcryo.adaptivity import _cell_sizes, _cells

    tol = scene.bounds_tol  # (the simulation's own bound check)
    d_prev = 0.0
    for _ in run.steps():
        d = run.sim.store.gf["d"].vec.FV().NumPy()
        phi = run.sim.store.gf["phi"].vec.FV().NumPy()
        assert 0.0 <= d.min() and d.max() <= 1.0
        assert -tol <= phi.min() and phi.max() <= 1.0 + tol
        assert d.max() >= d_prev
        d_prev = d.max()
    assert run.adaptations, "the front never left its band"
    assert all(abs(a.max_history_change) < 0.05 for a in run.adaptations)
    front = front_points(run.sim.store.gf["phi"], run.sim.mesh)
    centres, longest = _cell_sizes(*_cells(run.sim.mesh))
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(front).query(centres)
    assert np.all(longest[dist < 0.5 * options.band] <= options.h_front * (1 + 1e-9))
