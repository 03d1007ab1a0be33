"""The field interface shared by the four physics modules.

A *field* owns one or more unknowns (``symbols``: ``T``; ``phi``; ``u`` and ``p``; ``d``)
and describes its equation symbolically, in terms of a :class:`State` that maps every
symbol to a coefficient function: the trial function when the symbol is solved in the same
block, the current GridFunction when it belongs to another block, or a constant when its
field is inactive in the scene. Blocks (``ngcryo.solvers.block``) combine fields freely,
so any grouping of fields is a configuration, not new code.

A field with an incremental potential returns it from :meth:`Field.energy`; its residual
is then the potential's derivative with respect to the field's own symbols, computed by
NGSolve. A field without one (heat conduction) overrides :meth:`Field.residual_terms`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ngsolve import CoefficientFunction, FESpace, Parameter

__all__ = ["State", "TwoStepState", "Context", "Field"]


@dataclass
class State:
    """Symbol -> coefficient function (trial function, GridFunction, or constant)."""

    values: dict[str, Any]
    gradients: dict[str, Any]

    def __getitem__(self, symbol: str):
        return self.values[symbol]

    def grad(self, symbol: str):
        return self.gradients[symbol]

    def __contains__(self, symbol: str) -> bool:
        return symbol in self.values

    def combine(self, function):
        """``function(state)`` of the previous time level; a two-step scheme's old state
        (:class:`TwoStepState`) combines its levels instead. Time-difference terms that are
        nonlinear in the old state (the entropy of the latent term) go through this."""
        return function(self)


class TwoStepState(State):
    """Old state of a two-step scheme (BDF2): ``w_old = c_now w_n - c_before w_{n-1}``.

    Variable-step BDF2, w' ~ (a0 w - a1 w_n + a2 w_{n-1}) / h with omega = h / h_prev,
    a0 = (1 + 2 omega)/(1 + omega), a1 = 1 + omega, a2 = omega^2 / (1 + omega), is the
    backward-Euler difference (w - w_old) / (h / a0) with c_now = a1 / a0 and
    c_before = a2 / a0 (``Parameter``s set per substep; c_now = 1, c_before = 0 is backward
    Euler). Every old value, gradient and :meth:`combine` is this combination, so a field
    written for backward Euler with ``dt = h / a0`` becomes BDF2 unchanged.
    """

    def __init__(self, now: State, before: State, c_now, c_before):
        self.now, self.before = now, before
        self.c_now, self.c_before = c_now, c_before
        values = {s: self._mix(now.values[s], before.values[s]) for s in now.values}
        grads = {s: (None if now.gradients[s] is None or before.gradients[s] is None
                     else self._mix(now.gradients[s], before.gradients[s]))
                 for s in now.gradients}
        super().__init__(values, grads)

    def _mix(self, a, b):
        return self.c_now * a - self.c_before * b

    def combine(self, function):
        return self._mix(function(self.now), function(self.before))


@dataclass
class Context:
    """What every field's form may read besides the state: time, step and the scene."""

    mesh: Any
    material: Any
    dt: Parameter
    time: Parameter
    active: frozenset[str]
    extras: dict[str, Any] = field(default_factory=dict)


class Field:
    """Base class of a physics field: everything ngcryo knows about one field.

    Subclasses set ``name`` and ``symbols`` and implement :meth:`spaces`, and either
    :meth:`energy` / :meth:`energy_terms` (preferred) or :meth:`residual_terms`. The class
    attributes and class methods below describe the field to the scene (validation), the
    store (stand-ins of an inactive field) and the simulation (initial values, boundary
    data, checks, output quantities); a field registered with
    :func:`ngcryo.physics.register_field` is then usable in a :class:`~ngcryo.scene.Scene`
    by its ``name``.
    """

    name: str = ""
    #: the unknowns (all the field can have; an instance may solve fewer, e.g. no p in the
    #: displacement formulation)
    symbols: tuple[str, ...] = ()
    #: symbol -> (lower, upper) of a bounded unknown: predictors clip to it, and a step that
    #: leaves it by more than ``Scene.bounds_tol`` fails
    bounds: dict[str, tuple[float, float]] = {}
    #: symbol -> allowed range of its ``Scene.initial`` value
    initial_range: dict[str, tuple[float, float]] = {}
    #: symbols of other fields that the forms read (an inactive field's stand-in if absent)
    reads: tuple[str, ...] = ()
    #: other fields whose constitutive pieces this field uses (see :meth:`bind`)
    couples: tuple[str, ...] = ()
    #: fields that must be active with this one
    requires: tuple[str, ...] = ()
    #: whether the field has a time derivative (may be substepped); False: quasi-static
    transient: bool = True
    #: derived output quantities (besides the symbols), see :meth:`quantity`
    quantities: tuple[str, ...] = ()
    #: boundary values are reached by Newton's first iteration rather than set at t = 0
    lifts_dirichlet: bool = False
    #: the step predictor (``TimeStepOptions.step_predictor``) extrapolates this quasi-static
    #: field's unknowns over the last two steps for a step's first Newton guess
    extrapolated: bool = False
    #: the field takes states inside a step, at the substep ends of the substepped block
    #: (``TimeStepOptions.sample_history``, ``ctx.extras["history_samples"]``)
    samples_substeps: bool = False
    #: the active fields of ``couples``, by name (set by :meth:`bind`)
    partners: dict = {}

    @classmethod
    def from_scene(cls, scene) -> "Field":
        """The field with the options of ``scene``."""
        return cls()

    @classmethod
    def inactive_value(cls, symbol: str, ctx: "Context"):
        """Stand-in of ``symbol`` in the forms of other fields when this field is not in
        the scene (default 0)."""
        return CoefficientFunction(0.0)

    def bind(self, fields: dict) -> None:
        """Keep the active fields named in ``couples`` (``self.partners``)."""
        self.partners = {name: fields[name] for name in self.couples if name in fields}

    def initial_values(self, ctx: "Context") -> dict:
        """symbol -> default initial value (number or CF); ``Scene.initial`` overrides."""
        return {}

    def dirichlet_bcs(self, scene) -> list:
        """The :class:`~ngcryo.solvers.block.DirichletBC` of this field in ``scene``."""
        return []

    def fixed_dofs(self, scene, spaces: dict, mesh) -> dict:
        """symbol -> dofs held fixed besides the Dirichlet ones (e.g. pins)."""
        return {}

    def check(self, store, full: bool):
        """Field-specific test of an accepted iterate: None, or (label, message, symbol of
        the block to blame); ``full``: at the end of a whole step (not a substep)."""
        return None

    def quantity(self, name: str, state: "State", ctx: "Context"):
        """Coefficient function of the derived quantity ``name`` (in ``quantities``)."""
        raise ValueError(f"field {self.name!r} has no quantity {name!r}")

    def spaces(self, mesh) -> dict[str, FESpace]:
        """One finite-element space per symbol, with this field's Dirichlet regions."""
        raise NotImplementedError

    def energy(self, state: State, old: State, ctx: Context) -> CoefficientFunction | None:
        """Incremental potential density whose stationarity in ``symbols`` is the equation."""
        return None

    def energy_measure(self, ctx: Context):
        """Integration measure of the energy/residual (default: ``dx``)."""
        from ngsolve import dx

        return dx

    def energy_terms(self, state: State, old: State, ctx: Context):
        """Named energy terms ``{name: (density, measure)}``; None if no potential.

        Default: the single term ``energy()`` integrated with ``energy_measure()``. Fields
        that integrate some terms with another rule (mass lumping) override this.
        """
        e = self.energy(state, old, ctx)
        return None if e is None else {"energy": (e, self.energy_measure(ctx))}

    def residual_terms(self, state: State, tests: dict[str, Any], old: State, ctx: Context):
        """Named weak residual terms ``{name: (density, measure)}``, linear in the tests.

        Default: the derivative of each energy term with respect to this field's symbols.
        """
        terms = self.energy_terms(state, old, ctx)
        if terms is None:
            raise NotImplementedError(f"field {self.name!r} defines neither energy nor residual")
        return {name: (sum(e.Diff(state[s], tests[s]) for s in self.symbols), measure)
                for name, (e, measure) in terms.items()}

    def before_solve(self, store, ctx: Context) -> bool:
        """Hook run before the block containing this field is solved.

        Returns False when this field's solution cannot change (its block may be skipped).
        """
        return True

    def after_solve(self, store, ctx: Context) -> None:
        """Hook run after the block containing this field was solved."""

    def state_dict(self) -> dict:
        """The field's own state that decides later steps besides its unknowns (arrays
        under names unique among the fields, and JSON values); a checkpoint stores it."""
        return {}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` (``state`` may hold other fields' arrays too)."""

    def accept_step(self) -> None:
        """Hook run when a time step is accepted (internal state of the field)."""

    def restore_step(self) -> None:
        """Hook run when a time step is undone (internal state of the field)."""

    def scale(self, symbol: str, ctx: Context) -> float:
        """Typical magnitude of ``symbol``; Newton's increment test is relative to it."""
        return 1.0



def lumped_dx():
    """Vertex quadrature (trapezoidal rule): lumps mass-like terms of P1/Q1 fields.

    With it the local (non-gradient) terms of a P1/Q1 equation act node by node, which
    gives the discrete maximum principle that keeps phi in [0, 1] and T between its
    boundary and initial values on the structured meshes used here.
    """
    from ngsolve import QUAD, TET, TRIG, HEX, IntegrationRule, dx

    rules = {TRIG: IntegrationRule([(0, 0), (1, 0), (0, 1)], [1 / 6] * 3),
             QUAD: IntegrationRule([(0, 0), (1, 0), (1, 1), (0, 1)], [1 / 4] * 4),
             TET: IntegrationRule([(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)], [1 / 24] * 4),
             HEX: IntegrationRule([(i, j, k) for k in (0, 1) for j in (0, 1) for i in (0, 1)],
                                  [1 / 8] * 8)}
    return dx(intrules=rules)
