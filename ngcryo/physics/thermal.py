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

Boundaries: a prescribed temperature (Dirichlet), convection to a bath
q . n = h (T - T_bath(t)) (a Robin term, ``Scene.convection``) or a prescribed outward flux
q . n (``Scene.heat_flux``); any other boundary is insulated, the paper's natural
condition. With q = -K_R grad T the weak form gains the boundary integrals
+ int h (T - T_bath) v ds and + int (q . n) v ds, evaluated at the new time level like the
conduction term; time-dependent data are ``Parameter``s set before each solve.

The thermo-elastic terms of eq. temp_evol (T ds/dC^e : dC^e/dt and T ds/dd dd/dt, from the
entropy part 3 J^ph^(-1/3) K g_d ln J^e alpha(phi)) are an option (``thermoelastic=True``),
off by default: with the representative-case parameters their power is about
3 T K alpha |d ln J^e/dt| ~ 1e3 W/m^3 against a latent power L |dphi/dt| ~ 1e7-1e8 W/m^3 in
the front, so they change T by far less than the discretization error while making the
(T, phi) linearization about 3x dearer. The paper also drops the
(1/M) phi_dot^2 dissipation term (its footnote); so does ngcryo.
"""

from __future__ import annotations

from ngsolve import H1, CoefficientFunction, Grad, Parameter, ds, dx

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
                 lumped: bool = True, convection=None, heat_flux=None):
        """``convection``: region regex -> (h, T_bath) (a ``Convection``); ``heat_flux``:
        region regex -> outward flux q . n [W/m^2]; values as ``Scene`` takes them."""
        self.order = order
        self.lumped = lumped
        self.dirichlet = dirichlet
        self.thermoelastic = thermoelastic
        # region -> (h, boundary value); the values of f(t) live in Parameters
        self.convection = {r: (c.h, _BoundaryValue(c.T_bath))
                           for r, c in (convection or {}).items()}
        self.heat_flux = {r: _BoundaryValue(q) for r, q in (heat_flux or {}).items()}

    @classmethod
    def from_scene(cls, scene) -> "ThermalField":
        return cls(dirichlet="|".join(scene.temperature), thermoelastic=scene.thermoelastic,
                   convection=getattr(scene, "convection", None),
                   heat_flux=getattr(scene, "heat_flux", None))

    def before_solve(self, store, ctx: Context) -> bool:
        """Set the time-dependent bath temperatures and fluxes to the new time level."""
        t = ctx.time.Get()
        for _, value in self.convection.values():
            value.at(t)
        for value in self.heat_flux.values():
            value.at(t)
        return True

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
        for k, (region, (h, T_bath)) in enumerate(self.convection.items()):
            terms[f"convection:{region}" if k else "convection"] = (
                h * (T - T_bath.cf) * v, ds(region))
        for k, (region, q) in enumerate(self.heat_flux.items()):
            terms[f"heat_flux:{region}" if k else "heat_flux"] = (q.cf * v, ds(region))
        return terms

    def scale(self, symbol: str, ctx: Context) -> float:
        return ctx.material.thermal.T_m



class _BoundaryValue:
    """A boundary value of a form: a number or CF as it is, ``f(t)`` through a Parameter
    that :meth:`at` sets (PiecewiseLinear tables and plain callables alike)."""

    def __init__(self, value):
        self.function = None
        if callable(value) and not isinstance(value, CoefficientFunction):
            self.function = value
            self.cf = Parameter(float(value(0.0)))
        elif isinstance(value, CoefficientFunction):
            self.cf = value
        else:
            self.cf = Parameter(float(value))

    def at(self, t: float) -> None:
        if self.function is not None:
            self.cf.Set(float(self.function(t)))
