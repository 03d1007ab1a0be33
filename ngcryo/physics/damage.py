"""AT2 phase-field damage with a history variable (paper §3.2, eq. history_var).

Energy minimized in d for a frozen history field H:

    Pi(d) = G_c ( d^2/(2 l) + l/2 |grad d|^2 ) + g_d(d) H,

whose stationarity is G_c l lap d + 2 (1 - d) H - (G_c / l) d = 0 (with g_d = (1-d)^2).
H = max(H_old, psi_0) is the largest *undegraded* elastic energy seen so far: the damage
equation's driving term 2 (1 - d) H comes from -g_d'(d) psi_0.

H lives on an ``IntegrationRuleSpace`` (one value per quadrature point), so the maximum is
a true pointwise maximum, and the damage form is integrated with that same rule.
Irreversibility: after each solve d is projected nodally onto [d_old, 1], where d_old is the
damage at the start of the time step; the projection is reported (``last_projection``).
"""

from __future__ import annotations

import numpy as np
from ngsolve import H1, CoefficientFunction, GridFunction, dx
from ngsolve.comp import IntegrationRuleSpace

from ..compiling import compiled
from ..constitutive import crack_density, degradation
from .base import Context, Field, State

__all__ = ["DamageField"]


class DamageField(Field):
    """Damage d in [0, 1], P``order`` Lagrange, natural boundary conditions."""

    name = "damage"
    symbols = ("d",)
    bounds = {"d": (0.0, 1.0)}
    initial_range = {"d": (0.0, 1.0)}
    reads = ("T", "phi", "u", "p")
    couples = ("mechanics",)  # psi_0, the energy that drives damage (of T, phi, u, p)
    requires = ("mechanics",)
    transient = False
    quantities = ("H",)
    samples_substeps = True

    def __init__(self, order: int = 1, history_order: int = 2):
        self.order = order
        self.history_order = history_order
        self.history = None  # GridFunction on the IntegrationRuleSpace
        self.history_old = None
        self.last_projection = 0.0
        self.psi0 = None

    @classmethod
    def from_scene(cls, scene) -> "DamageField":
        return cls(history_order=2 * scene.displacement_order)

    @classmethod
    def inactive_value(cls, symbol: str, ctx: Context):
        """d = 0: intact."""
        return CoefficientFunction(0.0)

    def initial_values(self, ctx: Context) -> dict:
        return {"d": 0.0}

    def check(self, store, full: bool):
        """A non-finite history H (e.g. ln J of an inverted element), at full steps; it is
        blamed on the mechanics block, whose state defines it."""
        from ..parallel import gsum
        h = self.history.vec.FV().NumPy()
        if not full:
            return None
        bad = int(gsum(store.mesh, float(np.sum(~np.isfinite(h)))))  # MPI: on every rank
        if not bad:
            return None
        return ("H", f"the damage history H has {bad} non-finite "
                f"values of {int(gsum(store.mesh, h.size))} (integration points)", "u")

    def quantity(self, name: str, state: State, ctx: Context):
        if name == "H":
            return self.history
        return super().quantity(name, state, ctx)

    def spaces(self, mesh):
        self._irs = IntegrationRuleSpace(mesh, order=self.history_order)
        self.history = GridFunction(self._irs, name="H")
        self.history_old = GridFunction(self._irs, name="H_old")
        return {"d": H1(mesh, order=self.order)}

    def energy_measure(self, ctx: Context):
        return dx(intrules=self._irs.GetIntegrationRules())

    def energy(self, state: State, old: State, ctx: Context):
        dmg = ctx.material.damage
        return crack_density(state["d"], state.grad("d"), dmg) + degradation(
            state["d"], dmg) * self.history

    def before_solve(self, store, ctx: Context) -> bool:
        """Update H from the current undegraded elastic energy (and, with
        ``ctx.extras["history_samples"]``, at the substep instants inside the step); skip
        if H did not grow. psi_0 is compiled like the forms (``ctx.extras["compile"]``:
        C++ above ``AUTO_REAL_NDOF`` unknowns, where its evaluation at every quadrature
        point and history sample is a large part of the damage block's cost)."""
        mechanics = self.partners.get("mechanics")
        if mechanics is None:
            return False
        if self.psi0 is None:
            self.psi0 = compiled(mechanics.undegraded_energy(store.state(field=self), ctx),
                                 ctx.extras.get("compile", "fast"))
        return self.update_history(self.psi0, store,
                                   ctx.extras.get("history_samples")) > 0.0

    def after_solve(self, store, ctx: Context) -> None:
        self.enforce_irreversibility(store.gf["d"], store.gf_old["d"])

    def update_history(self, psi0, store=None, samples=None) -> float:
        """H = max(H_old, psi_0) pointwise at the quadrature points; returns max H growth.

        ``samples``: [(theta, {symbol: values})] of states inside the step, at the fraction
        theta of it (the (T, phi) substep ends, ``TimeStepOptions.sample_history``): psi_0
        is also taken there, with those values and u = u_old + theta (u - u_old) (and the
        pressure p alike), the mechanics linear in time between the step's solutions; the
        fields are restored afterwards."""
        work = GridFunction(self._irs)
        work.Interpolate(psi0)
        peak = work.vec.FV().NumPy().copy()
        if samples:
            mech = [s for s in ("u", "p") if s in store.gf]  # linear in time in a step
            current = {s: store.gf[s].vec.FV().NumPy().copy() for s in (*mech, *samples[0][1])}
            old = {s: store.gf_old[s].vec.FV().NumPy() for s in mech}
            try:
                for theta, values in samples:
                    for s, v in values.items():
                        store.gf[s].vec.FV().NumPy()[:] = v
                    for s in mech:
                        store.gf[s].vec.FV().NumPy()[:] = old[s] + theta * (current[s] - old[s])
                    work.Interpolate(psi0)
                    np.maximum(peak, work.vec.FV().NumPy(), out=peak)
            finally:
                for s, v in current.items():
                    store.gf[s].vec.FV().NumPy()[:] = v
        new = np.maximum(self.history_old.vec.FV().NumPy(), peak)
        from ..parallel import gmax
        # MPI: the block is solved on every rank or on none (before_solve)
        growth = gmax(self._irs.mesh, float(np.max(new - self.history.vec.FV().NumPy(),
                                                   initial=-np.inf)))
        if growth == -np.inf:  # (no integration point on any rank)
            growth = 0.0
        self.history.vec.FV().NumPy()[:] = new
        return growth

    def state_dict(self) -> dict:
        return {"H": self.history.vec.FV().NumPy().copy(),
                "H_old": self.history_old.vec.FV().NumPy().copy(),
                "last_projection": float(self.last_projection)}

    def load_state_dict(self, state: dict) -> None:
        for gf, key in ((self.history, "H"), (self.history_old, "H_old")):
            values = gf.vec.FV().NumPy()
            if values.shape != state[key].shape:
                raise ValueError(f"checkpoint: {key} has {state[key].size} values, this "
                                 f"scene {values.size}")
            values[:] = state[key]
        self.last_projection = float(state["last_projection"])

    def accept_step(self) -> None:
        self.accept_history()

    def restore_step(self) -> None:
        self.restore_history()

    def accept_history(self) -> None:
        """Make the converged H of this step the history of the next (end of a time step)."""
        self.history_old.vec.data = self.history.vec

    def restore_history(self) -> None:
        """Discard this step's H (a time step is being retried)."""
        self.history.vec.data = self.history_old.vec

    def enforce_irreversibility(self, gf_d, d_old) -> None:
        """Project d nodally onto [d_old, 1]; record the largest correction."""
        d = gf_d.vec.FV().NumPy()
        lo = d_old.vec.FV().NumPy()
        projected = np.clip(np.maximum(d, lo), 0.0, 1.0)
        from ..parallel import gmax
        self.last_projection = gmax(gf_d.space.mesh, float(np.max(np.abs(projected - d),
                                                                  initial=0.0)))
        d[:] = projected

