"""Checks of solver option fields: a ValueError naming ``Owner.field = value`` and what is
allowed, never a TypeError from a comparison."""

from __future__ import annotations

import math
import reprlib

import numpy as np

from ..parameters import finite_real

__all__ = ["require_bool", "require_choice", "require_int", "require_number"]


def _label(owner, name: str, value) -> str:
    return f"{type(owner).__name__}.{name} = {reprlib.repr(value)}"


def require_int(owner, name: str, minimum: int) -> None:
    """``owner.name`` is an integer (not a bool) >= ``minimum``."""
    value = getattr(owner, name)
    if not (isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
            and value >= minimum):
        raise ValueError(f"{_label(owner, name, value)}: must be an integer >= {minimum}")


def require_number(owner, name: str, lo: float, hi: float = math.inf,
                   closed_lo: bool = False) -> None:
    """``owner.name`` is a finite real number (not a bool) in (lo, hi), or [lo, hi)."""
    value = getattr(owner, name)
    v = None if isinstance(value, np.bool_) else finite_real(value)
    if v is None or not ((v >= lo if closed_lo else v > lo) and v < hi):
        bound = (f"{'>=' if closed_lo else '>'} {lo:g}" if hi == math.inf else
                 f"in {'[' if closed_lo else '('}{lo:g}, {hi:g})")
        raise ValueError(f"{_label(owner, name, value)}: must be a finite number {bound}")


def require_bool(owner, name: str) -> None:
    """``owner.name`` is True or False."""
    value = getattr(owner, name)
    if not isinstance(value, bool):
        raise ValueError(f"{_label(owner, name, value)}: must be True or False")


def require_choice(owner, name: str, choices) -> None:
    """``owner.name`` is one of the strings ``choices``."""
    value = getattr(owner, name)
    if not (isinstance(value, str) and value in choices):
        raise ValueError(f"{_label(owner, name, value)}: must be one of "
                         f"{', '.join(map(repr, choices))}")
