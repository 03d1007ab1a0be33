"""Convergence rates of the thermal and mechanics fields against exact solutions.

Requirement: ngcryo's heat equation (paper §3.4, the temperature evolution equation) and
its elasticity (§3.1) shall converge at the rates of their elements: L2 error O(h^2) for
P1 temperature, O(h^{p+1}) for order-p displacements.

Truths (no source terms needed):
* T = T_m + 10 exp(-2 pi^2 kappa t) sin(pi x) sin(pi y) solves C_v T_t = K_R lap T on the
  unit square with T = T_m on its boundary (kappa = K_R / C_v = 1; phi inactive, so no
  latent heat); run to t = 0.02 s with steps of 2.5e-5 s, whose time error is below the
  space error of the finest mesh.
* u = a grad(e^x sin y) is a gradient of a harmonic function, so div sigma = (lambda +
  2 mu) grad(lap) = 0: an exact solution of small-strain isotropic elasticity without body
  force, prescribed on the whole boundary.
Each rate is asserted with a tolerance and an absolute cap on the finest error.
"""

import math

import pytest
from ngsolve import CoefficientFunction, InnerProduct, Integrate, cos, exp, sin, x, y

import ngcryo as nc
from ngcryo.geometry import square_mesh
from ngcryo.parameters import ElasticParameters, FreezingParameters, Material, ThermalParameters


def _rates(errors):
    return [math.log2(a / b) for a, b in zip(errors[:-1], errors[1:])]


def thermal_error(n: int) -> float:
    mat = Material(thermal=ThermalParameters(C_v=1.0, K_R=1.0, T_m=273.0, L=1.4e8),
                   freezing=FreezingParameters())

    def exact(t):
        return 273.0 + 10.0 * math.exp(-2 * math.pi**2 * t) * sin(math.pi * x) * sin(math.pi * y)

    scene = nc.Scene(mesh=square_mesh(1.0, n=n), material=mat, physics=["thermal"],
                     end_time=0.02, dt=2.5e-5, temperature={"left|right|top|bottom": 273.0},
                     initial={"T": exact(0.0)})
    sim = nc.Simulation(scene)
    for _ in sim.steps():
        pass
    return math.sqrt(Integrate((sim.store.gf["T"] - exact(sim.t)) ** 2, sim.mesh, order=6))


def mechanics_error(n: int, order: int) -> float:
    mat = Material(thermal=ThermalParameters(),
                   elastic=ElasticParameters(mu=1.0, K=3.0, model="linear"))
    a = 1e-2
    ux, uy = a * exp(x) * sin(y), a * exp(x) * cos(y)
    scene = nc.Scene(mesh=square_mesh(1.0, n=n), material=mat, physics=["mechanics"],
                     end_time=1.0, dt=1.0, mechanics_formulation="displacement",
                     displacement_order=order,
                     displacement=[nc.DisplacementBC("left|right|top|bottom", 0, ux),
                                   nc.DisplacementBC("left|right|top|bottom", 1, uy)])
    sim = nc.Simulation(scene)
    for _ in sim.steps():
        pass
    u = sim.store.gf["u"]
    e = CoefficientFunction((u[0] - ux, u[1] - uy))
    return math.sqrt(Integrate(InnerProduct(e, e), sim.mesh, order=8))


def test_heat_equation_converges_at_second_order_in_L2():
    """Measured 0.0453, 0.0110, 0.00255 K at 8^2, 16^2, 32^2 (rates 2.04, 2.11)."""
    errors = [thermal_error(n) for n in (8, 16, 32)]
    assert all(1.8 < r < 2.3 for r in _rates(errors)), errors
    assert errors[-1] < 5e-3


@pytest.mark.parametrize("order, rate, cap", [(1, 2.0, 1e-5), (2, 3.0, 1e-7)])
def test_elasticity_converges_at_order_plus_one_in_L2(order, rate, cap):
    """Measured for P1: 8.6e-5, 2.2e-5, 5.6e-6 (rates 1.95, 1.98); P2: 2.2e-6, 2.8e-7,
    3.5e-8 (2.99, 3.00) at 4^2, 8^2, 16^2, for a = 1e-2."""
    errors = [mechanics_error(n, order) for n in (4, 8, 16)]
    assert all(abs(r - rate) < 0.2 for r in _rates(errors)), errors
    assert errors[-1] < cap
