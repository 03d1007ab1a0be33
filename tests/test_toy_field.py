"""A field added from outside the package: its own class and one registration line.

Requirement: a new scalar field is defined by its ``Field`` subclass alone (symbols, space,
energy, initial values) and, once registered with ``ngcryo.physics.register_field``, runs in
a ``Scene`` like the built-in fields -- no registry elsewhere names it.

The toy is linear reaction--diffusion, c_t = D lap c - k c with zero flux on the boundary of
the square [0, L]^2, as the incremental potential of a backward-Euler step,
(c - c_old)^2 / (2 dt) + D/2 |grad c|^2 + k/2 c^2. From c_0 = cos(pi x / L) cos(pi y / L)
the exact solution is c = exp(-lambda t) c_0 with lambda = 2 D pi^2 / L^2 + k: the run
must approach it at backward Euler's first order in dt (P2 in space on 8 x 8 cells, whose
error is 1e-4 of the time error's).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ngsolve import H1, CoefficientFunction, GridFunction, cos, dx, pi, x, y

import ngcryo as nc
from ngcryo.geometry import square_mesh
from ngcryo.physics import Field, register_field, unregister_field

L = 1.0  #: side [m]
D = 0.25 / math.pi ** 2  #: diffusivity [m^2/s]: 2 D pi^2 / L^2 = 0.5 / s
K = 0.5  #: reaction rate [1/s]
RATE = 2 * D * math.pi ** 2 / L ** 2 + K  #: lambda = 1 / s
END = 1.0  #: [s]
C0 = cos(pi * x / L) * cos(pi * y / L)  #: the initial field, also the exact solution's shape


class ReactionDiffusion(Field):
    """Scalar c, P2, natural boundary conditions."""

    name = "reaction_diffusion"
    symbols = ("c",)

    def spaces(self, mesh):
        return {"c": H1(mesh, order=2)}

    def initial_values(self, ctx):
        return {"c": C0}

    def energy(self, state, old, ctx):
        c, grad_c = state["c"], state.grad("c")
        return ((c - old["c"]) ** 2 / (2 * ctx.dt) + 0.5 * D * grad_c * grad_c
                + 0.5 * K * c * c)


@pytest.fixture
def toy():
    register_field(ReactionDiffusion)  # the one registration line
    yield ReactionDiffusion
    unregister_field(ReactionDiffusion)


def _error(dt: float) -> float:
    """Largest nodal error at END relative to the initial amplitude 1."""
    mesh = square_mesh(L, n=8)
    sim = nc.Simulation(nc.Scene(mesh=mesh, material=nc.representative_cases(),
                                 physics=["reaction_diffusion"], end_time=END, dt=dt))
    sim.run()
    assert sim.step_count == round(END / dt) and sim.blocks[0].symbols == ["c"]
    exact = GridFunction(sim.store.spaces["c"])
    exact.Set(CoefficientFunction(math.exp(-RATE * END) * C0))
    return float(np.max(np.abs(sim.store.gf["c"].vec.FV().NumPy()
                               - exact.vec.FV().NumPy())))


def test_registered_toy_field_matches_the_exact_solution_at_first_order(toy):
    """Errors at dt = 0.05 and 0.025 s: observed order within 0.1 of 1 (backward Euler),
    and at most 6e-3 of the initial amplitude at the finer step (measured 8.9e-3 and
    4.5e-3: the exact decay factor is exp(-1) = 0.3679, backward Euler's (1 + dt)^(-1/dt)
    0.3724 at dt = 0.025 s)."""
    coarse, fine = _error(0.05), _error(0.025)
    print(f"errors: {coarse:.3e}, {fine:.3e}")
    order = math.log2(coarse / fine)
    assert abs(order - 1.0) < 0.1, order
    assert fine < 6e-3


def test_unregistered_field_is_refused(toy):
    """The field exists only while registered: a scene naming it is refused afterwards."""
    unregister_field(ReactionDiffusion)
    scene = nc.Scene(mesh=square_mesh(L, n=2), material=nc.representative_cases(),
                     physics=["reaction_diffusion"], end_time=END, dt=0.5)
    with pytest.raises(ValueError, match="Scene.physics"):
        scene.validate()
    register_field(ReactionDiffusion)  # (the fixture unregisters it again)
