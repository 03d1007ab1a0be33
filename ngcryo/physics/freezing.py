"""Allen--Cahn freezing phase field phi (paper §3.3, eq. phi_evol).

    phi_dot = -M ( pbar dJ^ph/dphi + f0 g'(phi) + L (T_m - T)/T_m p'(phi) - beta lap phi )

written as the incremental potential of an implicit step of length dt

    Pi(phi) = (phi - phi_old)^2 / (2 M dt) + f0 g(phi) + Delta f(T) p(phi)
              + beta/2 |grad phi|^2 + psi_el(F, phi, T, d),

whose stationarity in phi is the equation above (with BDF2 substeps, phi_old is the
two-level combination of :class:`~ngcryo.physics.base.TwoStepState` and dt = h/a0): the
elastic energy's derivative at fixed F is exactly the paper's mechanical coupling
pbar dJ^ph/dphi (paper eq. stress_power_alternative), so the coupling term comes from
NGSolve's differentiation of the same psi_el that mechanics minimizes -- of its
phi-dependent part (``MechanicsField.phase_energy``), which differs from psi_el by a
function of (F, p, d) only and has the same phi-derivative (tests/test_phase_energy.py).
Natural (zero-flux) boundary conditions on phi (paper §5).

p(phi) is evaluated at clamp(phi, 0, 1): with the paper's parameters the barrier f0 is tiny
against the latent driving force, and an undershoot below 0 would otherwise run away
(docs/modelling-choices.md, "Freezing field"); g(phi) is left unclamped so that it
restores phi to [0, 1].
The local terms are mass-lumped (vertex quadrature, ``lumped=True``): each node then feels
only its own kinetic and reaction terms, which removes the Galerkin over/undershoots of a
steep front (a discrete maximum principle for the implicit step).
"""

from __future__ import annotations

from ngsolve import H1, CoefficientFunction, dx

from ..constitutive import clamp01, double_well, interpolation, latent_driving_force
from .base import Context, Field, State, lumped_dx

__all__ = ["FreezingField"]


class FreezingField(Field):
    """Freezing phase field phi in [0, 1] (1 unfrozen, 0 frozen), P``order`` Lagrange."""

    name = "freezing"
    symbols = ("phi",)
    bounds = {"phi": (0.0, 1.0)}
    initial_range = {"phi": (0.0, 1.0)}
    reads = ("T", "u", "p", "d")
    couples = ("mechanics",)  # the elastic driving force

    def __init__(self, order: int = 1, lumped: bool = True):
        self.order = order
        self.lumped = lumped

    @classmethod
    def inactive_value(cls, symbol: str, ctx: Context):
        """phi = 1: unfrozen, no transformation strain."""
        return CoefficientFunction(1.0)

    def initial_values(self, ctx: Context) -> dict:
        return {"phi": 1.0}

    def spaces(self, mesh):
        return {"phi": H1(mesh, order=self.order)}

    def energy_terms(self, state: State, old: State, ctx: Context):
        """Terms ``kinetic``, ``double_well``, ``latent``, ``gradient`` and, when mechanics is
        active, ``elastic``; the local ones are lumped when ``lumped``."""
        fr, th = ctx.material.freezing, ctx.material.thermal
        phi = state["phi"]
        grad_phi = state.grad("phi")
        local = lumped_dx() if self.lumped else dx
        terms = {
            "kinetic": ((phi - old["phi"]) ** 2 / (2.0 * fr.M * ctx.dt), local),
            "double_well": (fr.f0 * double_well(phi), local),
            "latent": (latent_driving_force(state["T"], th) * interpolation(clamp01(phi)), local),
            "gradient": (0.5 * fr.beta * (grad_phi * grad_phi), dx),
        }
        mechanics = self.partners.get("mechanics")
        if mechanics is not None:
            terms["elastic"] = (mechanics.phase_energy(state, ctx), local)
        return terms
