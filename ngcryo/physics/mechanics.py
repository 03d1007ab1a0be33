"""Quasi-static mechanics with a thermal/phase-change eigenstrain (paper §3.1, §4.1).

Unknowns: displacement ``u`` (VectorH1, order 2) and, for the slightly compressible
neo-Hookean model, a pressure-like field ``p`` (H1, order 1): the Taylor--Hood mixed u--p
formulation of the paper's §4.1, which is free of volumetric locking at K = 1000 mu. The
energy is the degraded perturbed-Lagrangian density

    psi_el = g_d(d) [ mu/2 (Ibar_1^e - 3) + p ln J^e - p^2/(2K) ],   F^e = F / (1 + eps^T),

stationary in p at p = K ln J^e, where it equals g_d(d) psi_0 with
psi_0 = mu/2 (Ibar_1^e - 3) + K/2 (ln J^e)^2 (paper §3.1). ``formulation="displacement"``
drops p (used with the small-strain ``linear`` model of the SENT validation, §4.4).

Everything is written for dim = 2 (plane strain) or 3; see ``constitutive``.
"""

from __future__ import annotations

import numpy as np
from ngsolve import (VERTEX, H1, CoefficientFunction, Det, GridFunction, Grad, Id, NodeId,
                     VectorH1, log)
from ngsolve.comp import IntegrationRuleSpace

from ..constitutive import (degradation, degraded_energy, elastic_energy,
                            expansion_coefficient, pressure_history_energy,
                            transformation_strain, volumetric_degradation)
from .base import Context, Field, State

__all__ = ["MechanicsField", "HISTORY_ENERGIES"]

#: evaluations of the damage-driving psi_0 in the mixed formulation (MechanicsField)
HISTORY_ENERGIES = ("pressure", "displacement")


class MechanicsField(Field):
    """Displacement (and pressure) field.

    Args:
        order: polynomial order of u (pressure, if any, has order - 1).
        formulation: ``"mixed"`` (u--p Taylor--Hood) or ``"displacement"``.
        dirichlet: region regex per displacement component, e.g. ``("", "bottom|top")``
            fixes u_2 on bottom and top only.
        dim: spatial dimension of the mesh.
        history_energy: how psi_0, the energy that drives damage, is evaluated in the mixed
            formulation: ``"pressure"`` (default; its volumetric part p^2/(2K) from the
            discrete pressure, see ``constitutive.pressure_history_energy``) or
            ``"displacement"`` (K/2 (ln J^e)^2 pointwise from u). The displacement
            formulation and the linear model always use the displacement.
    """

    name = "mechanics"
    symbols = ("u", "p")
    reads = ("T", "phi", "d")
    transient = False
    quantities = ("P", "psi_el")
    lifts_dirichlet = True
    extrapolated = True

    def __init__(self, dim: int = 2, order: int = 2, formulation: str = "mixed",
                 dirichlet: tuple[str, ...] | None = None, history_energy: str = "pressure"):
        if formulation not in ("mixed", "displacement"):
            raise ValueError(f"MechanicsField.formulation = {formulation!r}: "
                             "must be 'mixed' or 'displacement'")
        if formulation == "mixed" and order < 2:
            raise ValueError(f"MechanicsField.order = {order}: the mixed (Taylor-Hood) "
                             "formulation needs order >= 2")
        if history_energy not in HISTORY_ENERGIES:
            raise ValueError(f"MechanicsField.history_energy = {history_energy!r}: must be "
                             f"one of {HISTORY_ENERGIES}")
        self.history_energy = history_energy
        self.dim = dim
        self.order = order
        self.formulation = formulation
        self.dirichlet = tuple(dirichlet) if dirichlet else ("",) * dim
        self.symbols = ("u", "p") if formulation == "mixed" else ("u",)
        self._det_F = None  # (GridFunction on an IntegrationRuleSpace, det F), see check

    @classmethod
    def from_scene(cls, scene) -> "MechanicsField":
        dim = scene.mesh.dim
        regions = ["|".join(bc.region for bc in scene.displacement if bc.component == k)
                   for k in range(dim)]
        return cls(dim, scene.displacement_order, scene.mechanics_formulation, tuple(regions),
                   history_energy=scene.history_energy)

    @classmethod
    def inactive_value(cls, symbol: str, ctx: Context):
        """u = 0, p = 0."""
        if symbol == "u":
            return CoefficientFunction((0.0,) * ctx.mesh.dim)
        return CoefficientFunction(0.0)

    def dirichlet_bcs(self, scene) -> list:
        from ..solvers.block import DirichletBC

        return [DirichletBC("u", bc.region, bc.value, bc.component) for bc in scene.displacement]

    def fixed_dofs(self, scene, spaces: dict, mesh) -> dict:
        """The pinned displacement components (``Scene.pins``) at the nearest vertices."""
        if not scene.pins:
            return {}
        from ..parallel import gmin, vertex_points
        V = spaces["u"]
        pts = vertex_points(mesh)
        dofs = []
        for pin in scene.pins:
            dist = np.sum((pts[:, :len(pin.point)] - np.array(pin.point)) ** 2, axis=1)
            # MPI: the globally nearest vertex, on every rank that has it (a vertex on a
            # subdomain interface is pinned in each copy)
            nearest = gmin(mesh, float(dist.min(initial=np.inf)))
            if dist.size == 0 or dist.min() > nearest:
                continue
            vnr = int(np.argmin(dist))
            comp_dofs = V.GetDofNrs(NodeId(VERTEX, vnr))
            dofs += [comp_dofs[c] for c in pin.components]
        return {"u": dofs}

    def check(self, store, full: bool):
        """Inverted elements: det F = det(I + grad u) <= 0 (or NaN) at an integration point
        of the rule of order 2 x the displacement order (the damage history's points)."""
        if self._det_F is None:
            space = IntegrationRuleSpace(store.mesh, order=2 * self.order)
            J = Det(Id(self.dim) + Grad(store.gf["u"]))
            self._det_F = (GridFunction(space), J.Compile())
        work, J = self._det_F
        work.Interpolate(J)
        from ..parallel import gmin, gsum
        values = work.vec.FV().NumPy()
        bad = int(gsum(store.mesh, float(np.sum(~(values > 0.0)))))  # NaN counts as inverted
        if not bad:
            return None
        lowest = gmin(store.mesh, float(np.min(values[np.isfinite(values)], initial=np.inf)))
        size = int(gsum(store.mesh, values.size))
        return ("u", f"u: det(I + grad u) <= 0 at {bad} of {size} integration points "
                f"(min {lowest:.3g}): inverted elements", "u")

    def quantity(self, name: str, state: State, ctx: Context):
        """``P``: first Piola--Kirchhoff stress; ``psi_el``: the stored energy."""
        if name == "P":
            return self.first_piola(state, ctx)
        if name == "psi_el":
            return self.stored_energy(state, ctx)
        return super().quantity(name, state, ctx)

    def spaces(self, mesh):
        names = ("dirichletx", "dirichlety", "dirichletz")
        kw = {names[k]: self.dirichlet[k] for k in range(self.dim) if self.dirichlet[k]}
        spaces = {"u": VectorH1(mesh, order=self.order, **kw)}
        if self.formulation == "mixed":
            spaces["p"] = H1(mesh, order=self.order - 1)
        return spaces

    # -- constitutive pieces, all from one energy --------------------------------------
    def eigenstrain(self, state: State, ctx: Context):
        """eps^T(phi, T) of paper §3.3 at the current state."""
        return transformation_strain(state["phi"], state["T"], ctx.material.elastic,
                                     ctx.material.thermal.T_m)

    def _pressure(self, state: State):
        return state["p"] if self.formulation == "mixed" else None

    def undegraded_energy(self, state: State, ctx: Context, grad_u=None):
        """psi_0: the energy that drives damage (history variable, paper eq. history_var),
        evaluated as ``history_energy`` says."""
        grad_u = state.grad("u") if grad_u is None else grad_u
        el = ctx.material.elastic
        if (self.formulation == "mixed" and self.history_energy == "pressure"
                and el.model != "linear"):
            return pressure_history_energy(grad_u, self.eigenstrain(state, ctx), state["p"],
                                           state["d"], el, ctx.material.damage)
        return elastic_energy(grad_u, self.eigenstrain(state, ctx), ctx.material.elastic)

    def stored_energy(self, state: State, ctx: Context, grad_u=None):
        """psi_el = g_d(d) psi_0, in the formulation's own (mixed or not) form."""
        grad_u = state.grad("u") if grad_u is None else grad_u
        return degraded_energy(grad_u, self.eigenstrain(state, ctx), state["d"],
                               ctx.material.elastic, ctx.material.damage,
                               self._pressure(state))

    def phase_energy(self, state: State, ctx: Context):
        """The part of psi_el that depends on phi and T -- psi_el minus a function of
        (F, p, d) only -- for the freezing equation's mechanical driving force.

        The eigenstrain is isotropic, F^ph = lambda 1 with lambda = 1 + eps^T(phi, T), so
        Ibar_1 of F^e = F / lambda equals that of F and only ln J^e = ln J - 3 ln lambda
        carries phi and T (2D plane strain and 3D alike, see ``_embedded_invariants``):

        * mixed neo-Hooke:  g_d p ln J^e  ->  -3 g_d p ln lambda  (paper eq. phi_evol's
          pbar dJ^ph/dphi term, exactly); with ``compression="intact"`` p is the degraded
          pressure and the term is -3 p ln lambda;
        * displacement neo-Hooke:  g_d K/2 (ln J - 3 ln lambda)^2;
        * linear model: the full energy.

        Exact, and about 4x cheaper in the (T, phi) block than differentiating psi_el;
        tests/test_phase_energy.py checks that its phi- and T-derivatives equal those of
        :meth:`stored_energy` to round-off.
        """
        el = ctx.material.elastic
        if el.model == "linear":
            return self.stored_energy(state, ctx)
        dmg = ctx.material.damage
        ln_lam = log(1.0 + self.eigenstrain(state, ctx))
        if self.formulation == "mixed":
            # compression="intact": p is the degraded pressure itself (degraded_energy)
            g = degradation(state["d"], dmg) if dmg.compression == "degraded" else 1.0
            return -3.0 * g * state["p"] * ln_lam
        ln_Je = log(Det(Id(self.dim) + state.grad("u"))) - 3.0 * ln_lam
        # the volumetric factor (g_d, or 1 under compression) is piecewise constant in phi:
        # its derivative multiplies a zero energy at its jump
        return 0.5 * volumetric_degradation(state["d"], ln_Je, dmg) * el.K * ln_Je**2

    def first_piola(self, state: State, ctx: Context):
        """First Piola--Kirchhoff stress P = d psi_el / dF (by NGSolve's differentiation)."""
        grad_u = CoefficientFunction(state.grad("u"))
        return self.stored_energy(state, ctx, grad_u).Diff(grad_u)

    def thermoelastic_entropy(self, state: State, ctx: Context):
        """3 J^ph^(-1/3) K g_d(d) ln J^e alpha(phi) (entropy of paper §3.4; g_d the volumetric
        factor, see DamageParameters.compression)."""
        el = ctx.material.elastic
        eps_T = self.eigenstrain(state, ctx)
        Je = Det(Id(self.dim) + state.grad("u")) / (1.0 + eps_T) ** 3
        g = volumetric_degradation(state["d"], log(Je), ctx.material.damage)
        return (3.0 / (1.0 + eps_T) * el.K * g * log(Je)
                * expansion_coefficient(state["phi"], el))

    # -- Field interface ---------------------------------------------------------------
    def energy(self, state: State, old: State, ctx: Context):
        return self.stored_energy(state, ctx)


    def scale(self, symbol: str, ctx: Context) -> float:
        if symbol == "u":
            return ctx.extras.get("length_scale", 1.0)
        return ctx.material.elastic.mu
