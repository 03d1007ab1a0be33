"""Exceptions that carry the numbers needed to understand a failure."""

from __future__ import annotations

__all__ = ["ConvergenceError", "BoundsError", "SimulationError"]


class ConvergenceError(RuntimeError):
    """A nonlinear or staggered solve failed; the time stepper may cut the step and retry.

    Attributes:
        field: name of the block or scheme that failed.
        history: residual (or increment) norms per iteration.
    """

    def __init__(self, message: str, field: str = "", history: list | None = None):
        super().__init__(message)
        self.field = field
        self.history = list(history or [])


class BoundsError(ConvergenceError):
    """A step's state is unusable: phi or d left [0, 1] by more than the tolerance, an
    unknown or the damage history H is non-finite, or an element is inverted (det F <= 0 at
    an integration point). ``field`` names the symbol (``u`` for det F, ``H``)."""


class SimulationError(RuntimeError):
    """The run cannot continue (e.g. the step was cut below its minimum); says why."""
