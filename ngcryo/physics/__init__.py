"""The physics fields and their registry.

A :class:`~ngcryo.physics.base.Field` subclass carries everything ngcryo needs to know about
its field (symbols, spaces, energy terms, bounds, initial and inactive values, boundary
data, checks, output quantities, what it reads from other fields). Registering it is the
one line that makes it a ``Scene.physics`` entry; the scene, store, blocks and simulation
read the rest from the class.
"""

from __future__ import annotations

from .base import Context, Field, State, TwoStepState
from .damage import DamageField
from .freezing import FreezingField
from .mechanics import MechanicsField
from .thermal import ThermalField

__all__ = ["Context", "Field", "State", "TwoStepState", "DamageField", "FreezingField",
           "MechanicsField", "ThermalField", "field_classes", "field_class",
           "register_field", "unregister_field"]

_BUILT_IN = (ThermalField, FreezingField, MechanicsField, DamageField)
_REGISTRY: list[type[Field]] = list(_BUILT_IN)


def register_field(cls: type[Field]) -> type[Field]:
    """Make ``cls`` a field of ``Scene.physics`` under ``cls.name`` (usable as a class
    decorator). Its symbols must be new."""
    if not (isinstance(cls, type) and issubclass(cls, Field) and cls.name and cls.symbols):
        raise ValueError(f"register_field({cls!r}): needs a Field subclass with a name and "
                         "symbols")
    taken = {s: c.name for c in _REGISTRY if c is not cls for s in c.symbols}
    clash = [s for s in cls.symbols if s in taken]
    if any(c.name == cls.name for c in _REGISTRY if c is not cls) or clash:
        raise ValueError(f"register_field({cls.__name__}): name {cls.name!r} or symbols "
                         f"{clash} already registered")
    if cls not in _REGISTRY:
        _REGISTRY.append(cls)
    return cls


def unregister_field(cls: type[Field]) -> None:
    """Undo :func:`register_field` (the paper's four fields stay)."""
    if cls in _BUILT_IN:
        raise ValueError(f"unregister_field({cls.__name__}): a built-in field")
    if cls in _REGISTRY:
        _REGISTRY.remove(cls)


def field_classes() -> tuple[type[Field], ...]:
    """The registered field classes, in the order their fields are built and solved."""
    return tuple(_REGISTRY)


def field_class(name: str) -> type[Field]:
    """The registered field class called ``name`` (KeyError if none)."""
    for cls in _REGISTRY:
        if cls.name == name:
            return cls
    raise KeyError(name)
