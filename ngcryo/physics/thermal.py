"""Heat conduction with latent heat (paper eq. temp_evol; §4.3 for the thermal-only form).

    C_v dT/dt = K_R lap T - T ds/dt,   s = L/T_m p(phi) [+ thermo-elastic part]

There is no potential for this equation, so the field gives the residual of an implicit
step of length ``dt`` directly and NGSolve linearizes it (``AssembleLinearization``).

Discretization of the latent term: T (s(phi) - s(phi_old)) / dt, i.e. the latent power
T L/T_m p'(phi) phi_dot in the discrete chain-rule form (p(phi) - p(phi_old)) / dt. It is
exact for the heat released when the front crosses a point, whatever the step, which keeps
the Stefan front speed independent of dt; the p'(phi) (phi - phi_old) form is not.
With BDF2 substeps (``TimeStepOptions.substep_scheme``) ``old`` is a two-level
:class:`~ngcryo.physics.base.TwoStepState` and ``dt`` the effective step h/a0: the capacity
term takes the combined T, the latent term the same combination of the two levels' entropies
(``old.combine``), i.e. BDF2 applied to s itself, which keeps the discrete chain rule's
telescoping over a run of equal substeps.
Capacity and latent terms are mass-lumped (vertex quadrature, ``lumped=True``), so that the
discrete heat equation obeys a maximum principle (no undershoot below the boundary
temperature next to a cold wall).

The thermo-elastic terms of eq. temp_evol (T ds/dC^e : dC^e/dt and T ds/dd dd/dt, from the
entropy part 3 J^ph^(-1/3) K g_d ln J^e alpha(phi)) are an option (``thermoelastic=True``),
off by default: with the representative-case parameters their power is about
3 T K alpha |d ln J^e/dt| ~ 1e3 W/m^3 against a latent power L |dphi/dt| ~ 1e7-1e8 W/m^3 in
the front, so they change T by far less than the discretization error while making the
(T, phi) linearization about 3x dearer. The paper also drops the
(1/M) phi_dot^2 dissipation term (its footnote); so does ngcryo.
"""

from __future__ import annotations

from ngsolve import H1, CoefficientFunction, Grad, dx

from ..constitutive import entropy
from .base import Context, Field, State, lumped_dx

__all__ = ["ThermalField"]


class ThermalField(Field):
    """Temperature T [K], continuous P``order`` Lagrange, Dirichlet on ``dirichlet`` regions."""

    name = "thermal"
    symbols = ("T",)
    initial_range = {"T": (0.0, float("inf"))}
    reads = ("phi", "u", "d")
    couples = ("mechanics",)  # the thermo-elastic entropy

    def __init__(self, order: int = 1, dirichlet: str = "", thermoelastic: bool = False,
                 lumped: bool = True):
        self.order = order
        self.lumped = lumped
        self.dirichlet = dirichlet
        self.thermoelastic = thermoelastic

    @classmethod
    def from_scene(cls, scene) -> "ThermalField":
        return cls(dirichlet="|".join(scene.temperature), thermoelastic=scene.thermoelastic)

    @classmethod
    def inactive_value(cls, symbol: str, ctx: Context):
        """``T_reference`` (default T_m: no thermal strain)."""
        return CoefficientFunction(ctx.extras.get("T_reference", ctx.material.thermal.T_m))

    def initial_values(self, ctx: Context) -> dict:
        return {"T": ctx.material.thermal.T_m}

    def dirichlet_bcs(self, scene) -> list:
        from ..solvers.block import DirichletBC

        return [DirichletBC("T", region, value) for region, value in scene.temperature.items()]

    def spaces(self, mesh):
        return {"T": H1(mesh, order=self.order, dirichlet=self.dirichlet)}

    def _entropy(self, state: State, ctx: Context):
        thermal = ctx.material.thermal
        extra = None
        mechanics = self.partners.get("mechanics")
        if self.thermoelastic and mechanics is not None:
            extra = mechanics.thermoelastic_entropy(state, ctx)
        return entropy(state["phi"], thermal, extra)

    def residual_terms(self, state: State, tests, old: State, ctx: Context):
        """Terms ``capacity``, ``conduction`` and ``latent`` (with the thermo-elastic part
        when switched on); capacity and latent are lumped when ``lumped``."""
        th = ctx.material.thermal
        T, v = state["T"], tests["T"]
        local = lumped_dx() if self.lumped else dx
        terms = {"capacity": (th.C_v * (T - old["T"]) / ctx.dt * v, local),
                 "conduction": (th.K_R * state.grad("T") * Grad(v), dx)}
        if "freezing" in ctx.active or self.thermoelastic:
            old_entropy = old.combine(lambda level: self._entropy(level, ctx))
            latent = T * (self._entropy(state, ctx) - old_entropy) / ctx.dt * v
            terms["latent"] = (latent, local)
        return terms

    def scale(self, symbol: str, ctx: Context) -> float:
        return ctx.material.thermal.T_m

