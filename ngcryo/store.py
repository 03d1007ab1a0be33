"""The unknowns of a simulation: one GridFunction per symbol, current and previous step.

This is the only place where fields meet: a block reads every symbol it does not solve from
here, and writes its own back after solving (``ngcryo.solvers.block``). A symbol of a field
that is not in the scene reads as that field's stand-in (``Field.inactive_value``).
"""

from __future__ import annotations

from ngsolve import GridFunction, Grad, Parameter

from .physics import field_classes
from .physics.base import Context, State, TwoStepState

__all__ = ["FieldStore"]


class FieldStore:
    """Per-symbol spaces and GridFunctions (``gf`` current, ``gf_old`` last accepted step)."""

    def __init__(self, mesh, fields: dict, ctx: Context):
        self.mesh = mesh
        self.fields = fields
        self.ctx = ctx
        self.owner = {s: f for f in fields.values() for s in f.symbols}
        self.spaces = {}
        for f in fields.values():
            self.spaces.update(f.spaces(mesh))
        self.gf = {s: GridFunction(V, name=s) for s, V in self.spaces.items()}
        self.gf_old = {s: GridFunction(V, name=s + "_old") for s, V in self.spaces.items()}
        self.gf_before_old = {}  # the level before gf_old, of two-step symbols (BDF2)
        self.two_step = None  # (c_now, c_before) Parameters of TwoStepState, when enabled
        #: every registered symbol and the class of its field (stand-ins of inactive ones)
        self._classes = {s: cls for cls in field_classes() for s in cls.symbols}

    def enable_two_step(self, symbols) -> None:
        """Give ``symbols`` a second old level (``gf_before_old``): their old state becomes a
        :class:`~ngcryo.physics.base.TwoStepState` with coefficients ``two_step``
        (initially backward Euler: 1, 0). Call before any block builds its forms."""
        for s in symbols:
            self.gf_before_old[s] = GridFunction(self.spaces[s], name=s + "_before_old")
        self.two_step = (Parameter(1.0), Parameter(0.0))

    @property
    def symbols(self):
        return tuple(self.spaces)

    def _value(self, symbol: str, level):
        if symbol in self.gf:
            return level[symbol]
        return self._classes[symbol].inactive_value(symbol, self.ctx)

    def state(self, trials: dict | None = None, old: bool = False, field=None) -> State:
        """State with ``trials`` (symbol -> trial function) replacing those GridFunctions;
        ``old``: of the previous time level (two levels combined for two-step symbols);
        ``field``: only the symbols that field has and declares it reads (``Field.reads``),
        else every registered symbol."""
        symbols = (tuple(self._classes) if field is None else
                   [s for s in self._classes if s in type(field).symbols or s in field.reads])
        if old and self.two_step is not None:
            before = {**self.gf_old, **self.gf_before_old}
            return TwoStepState(self._level(self.gf_old, symbols),
                                self._level(before, symbols), *self.two_step)
        return self._level(self.gf_old if old else self.gf, symbols, trials or {})

    def _level(self, level: dict, symbols, trials: dict | None = None) -> State:
        trials = trials or {}
        values, grads = {}, {}
        for s in symbols:
            v = trials.get(s, self._value(s, level))
            values[s] = v
            grads[s] = Grad(v) if (s in trials or s in self.gf) else None
        return State(values, grads)

    def accept(self) -> None:
        """The current values become the previous step's."""
        for s in self.gf:
            self.gf_old[s].vec.data = self.gf[s].vec

    def restore(self) -> None:
        """Return to the previous step's values (a step is retried)."""
        for s in self.gf:
            self.gf[s].vec.data = self.gf_old[s].vec

    def snapshot(self, symbols=None) -> dict:
        return {s: self.gf[s].vec.FV().NumPy().copy() for s in (symbols or self.gf)}
