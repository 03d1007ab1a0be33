"""The freezing equation's mechanical driving force is the derivative of the one psi_el.

Requirement: ``MechanicsField.phase_energy`` (the phi- and T-dependent part of psi_el that
the Allen-Cahn potential and the heat equation read, paper §3.3: the pbar dJ^ph/dphi term)
shall have the same derivatives in phi and T as the stored energy ``stored_energy`` that
mechanics minimizes, so that it is a cheaper form of the same energy, not a second copy.

Truths, on a state with every field non-trivial (u, p, T, phi, d varying in space), for the
paper's degraded compression and Case IV's intact one: central differences of
``stored_energy`` itself agree with those of ``phase_energy`` to the difference quotient's
O(eps^2); NGSolve's symbolic derivatives of the two, as the blocks assemble them, agree to
round-off.
"""

import dataclasses

import numpy as np
import pytest
from ngsolve import BilinearForm, CoefficientFunction, Integrate, cos, dx, sin, x, y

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


def _residual(sim, energy, sym):
    """The weak derivative of ``energy`` in ``sym`` at the current state, as the blocks
    form it (``CF.Diff`` with respect to the trial function, against the test functions)."""
    V = sim.store.spaces[sym]
    trial, test = V.TnT()
    a = BilinearForm(V)
    a += energy(sim.store.state({sym: trial}), sim.ctx).Diff(trial, test) * dx(bonus_intorder=4)
    r = sim.store.gf[sym].vec.CreateVector()
    a.Apply(sim.store.gf[sym].vec, r)
    return r.FV().NumPy().copy()


@pytest.mark.parametrize("formulation", ["mixed", "displacement"])
@pytest.mark.parametrize("compression", ["degraded", "intact"])
@pytest.mark.parametrize("sym", ["phi", "T"])
def test_phase_energy_derivative_equals_the_stored_energy_derivative(formulation,
                                                                     compression, sym):
    """NGSolve's symbolic derivatives of ``phase_energy`` and ``stored_energy`` in phi and
    T, assembled against every test function, agree to round-off (1e-12 of the largest
    entry; measured 1e-15 .. 3e-15) in both formulations and compression models."""
    sim = nc.Simulation(dataclasses.replace(
        case1(n=4, end_time=0.01, compression=compression).scene,
        mechanics_formulation=formulation))
    sim.initialise()
    g = sim.store.gf
    g["u"].Set(CoefficientFunction((1e-4 * sin(300 * x) * cos(200 * y), 2e-4 * cos(250 * x))))
    if "p" in g:
        g["p"].Set(500 * sin(400 * x + 100 * y))
    g["T"].Set(250 + 20 * cos(300 * y))
    g["phi"].Set(0.5 + 0.4 * sin(5e5 * x * y))
    g["d"].Set(0.3 + 0.2 * cos(700 * x))
    mech = sim.fields["mechanics"]
    full = _residual(sim, mech.stored_energy, sym)
    part = _residual(sim, mech.phase_energy, sym)
    assert np.max(np.abs(full)) > 0
    assert np.max(np.abs(part - full)) <= 1e-12 * np.max(np.abs(full))
