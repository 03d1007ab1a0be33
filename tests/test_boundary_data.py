"""Dirichlet data given as CoefficientFunctions (spatially varying) or as f(t) returning
one: the constrained dofs carry the analytic values.

A CoefficientFunction is callable (on mesh points), so it must not be taken for f(t)."""

from __future__ import annotations

import numpy as np
import pytest
from ngsolve import VERTEX, CoefficientFunction, NodeId, x, y

import ngcryo as nc
from ngcryo.geometry import square_mesh
from ngcryo.solvers.block import DirichletBC

L = 1e-2  #: side of the square [m]


def _vertex_values(sim, symbol, region, component=None):
    """(vertex points, dof values) of ``symbol`` at the vertices of ``region``."""
    mesh = sim.mesh
    gf = sim.store.gf[symbol]
    vertices = sorted({v.nr for el in mesh.Boundaries(region).Elements() for v in el.vertices})
    pts = np.array([mesh.vertices[v].point for v in vertices])
    dofs = [gf.space.GetDofNrs(NodeId(VERTEX, v))[0 if component is None else component]
            for v in vertices]
    return pts, gf.vec.FV().NumPy()[dofs]


def test_coefficient_function_is_not_time_dependent():
    cf = 250.0 + 1000.0 * y
    assert callable(cf)  # the trap: a CF is callable on mesh points
    bc = DirichletBC("T", "left", cf)
    assert not bc.time_dependent and bc.evaluate(3.0) is cf
    ramp = DirichletBC("T", "left", lambda t: 250.0 - t)
    assert ramp.time_dependent and ramp.evaluate(3.0) == 247.0


def test_spatially_varying_temperature_is_imposed():
    """T = 250 K + 1000 K/m * X2 on the left edge (250 .. 260 K): after two steps the left
    vertices hold exactly that linear function (P1 interpolation of a linear function)."""
    mesh = square_mesh(L, n=4)
    scene = nc.Scene(mesh=mesh, material=nc.representative_cases(), physics=["thermal"],
                     end_time=0.2, dt=0.1, temperature={"left": 250.0 + 1000.0 * y})
    sim = nc.Simulation(scene)
    sim.run()
    pts, T = _vertex_values(sim, "T", "left")
    assert len(T) == 5 and np.allclose(pts[:, 0], 0.0)
    assert T == pytest.approx(250.0 + 1000.0 * pts[:, 1], rel=1e-12)
    assert T.max() - T.min() == pytest.approx(10.0, rel=1e-12)


def test_spatially_varying_displacement_component_is_imposed():
    """u_2 = 1e-5 m + 1e-3 X1 on the top edge (a CF), and u_2 = t * 1e-3 X1 as f(t)
    returning a CF on the bottom edge: at t = 0.5 and t = 1 the edge vertices carry them."""
    mesh = square_mesh(L, n=4)
    top = CoefficientFunction(1e-5 + 1e-3 * x)
    scene = nc.Scene(mesh=mesh, material=nc.representative_cases(), physics=["mechanics"],
                     end_time=1.0, dt=0.5,
                     displacement=[nc.DisplacementBC("top", 1, top),
                                   nc.DisplacementBC("bottom", 1, lambda t: t * 1e-3 * x)],
                     pins=[nc.Pin((0.0, 0.0), (0,))])
    sim = nc.Simulation(scene)
    for info in sim.steps():
        pts, u_top = _vertex_values(sim, "u", "top", component=1)
        assert np.allclose(pts[:, 1], L)
        assert u_top == pytest.approx(1e-5 + 1e-3 * pts[:, 0], rel=1e-10, abs=1e-18)
        pts, u_bottom = _vertex_values(sim, "u", "bottom", component=1)
        assert np.allclose(pts[:, 1], 0.0)
        assert u_bottom == pytest.approx(info.time * 1e-3 * pts[:, 0], rel=1e-10, abs=1e-18)
    assert sim.step_count == 2
