"""The freezing equation's mechanical driving force is the derivative of the one psi_el.

Requirement: ``MechanicsField.phase_energy`` (the phi- and T-dependent part of psi_el that
the Allen-Cahn potential and the heat equation read, paper §3.3: the pbar dJ^ph/dphi term)
shall have the same derivatives in phi and T as the stored energy ``stored_energy`` that
mechanics minimizes, so that it is a cheaper form of the same energy, not a second copy.

Truth: central differences of ``stored_energy`` itself, on a state with every field
non-trivial (u, p, T, phi, d varying in space), for the paper's degraded compression and
Case IV's intact one; the two derivatives agree to the difference quotient's O(eps^2).
"""

import numpy as np
import pytest
from ngsolve import CoefficientFunction, Integrate, cos, sin, x, y

import ngcryo as nc
from ngcryo.cases import case1


def _state(compression):
    sim = nc.Simulation(case1(n=4, end_time=0.01, compression=compression).scene)
    sim.initialise()
    g = sim.store.gf
    g["u"].Set(CoefficientFunction((1e-4 * sin(300 * x) * cos(200 * y), 2e-4 * cos(250 * x))))
    g["p"].Set(500 * sin(400 * x + 100 * y))
    g["T"].Set(250 + 20 * cos(300 * y))
    g["phi"].Set(0.5 + 0.4 * sin(5e5 * x * y))
    g["d"].Set(0.3 + 0.2 * cos(700 * x))
    return sim


def _central(sim, energy, sym, eps):
    """Integral of (E(sym + eps) - E(sym - eps)) / (2 eps) times a smooth weight."""
    vec = sim.store.gf[sym].vec.FV().NumPy()
    base = vec.copy()
    w = 1 + 0.5 * sin(900 * x)
    vals = []
    for s in (1, -1):
        vec[:] = base + s * eps
        vals.append(Integrate(w * energy(), sim.mesh, order=8))
    vec[:] = base
    return (vals[0] - vals[1]) / (2 * eps)


@pytest.mark.parametrize("compression", ["degraded", "intact"])
@pytest.mark.parametrize("sym, eps", [("phi", 1e-5), ("T", 1e-3)])
def test_phase_energy_has_the_derivatives_of_the_stored_energy(compression, sym, eps):
    sim = _state(compression)
    mech, ctx = sim.fields["mechanics"], sim.ctx
    full = _central(sim, lambda: mech.stored_energy(sim.store.state(), ctx), sym, eps)
    part = _central(sim, lambda: mech.phase_energy(sim.store.state(), ctx), sym, eps)
    assert abs(full) > 0
    assert part == pytest.approx(full, rel=1e-6)
