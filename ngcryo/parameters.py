"""Material parameters: typed, validated, SI units; the paper's tables as named presets.

Every physical constant is checked when the object is built, so bad input fails with a
message naming the parameter, its value and what is allowed, before any assembly.

Presets (Saeedi, Devireddy & Kothari, J. Mech. Phys. Solids (2026), arXiv:2511.15500):

* :func:`solidification_validation` -- Table "Parameters for Solidification Validation
  Problem" (paper §4.3).
* :func:`sent_validation` -- Table "Parameters for SENT validation" (§4.4), converted
  from kN/mm to SI.
* :func:`representative_cases` -- Table "Parameters for Representative Cases" (§5).

Unit note: the paper prints C_v as 1.71e6 J/(kg K) but uses it as a *volumetric* heat
capacity (its t_R = C_v L_R^2 / K_R = 85.5 s for L_R = 5 mm, K_R = 0.5 W/(m K) only holds for
C_v in J/(m^3 K)); ngcryo stores ``C_v`` in J/(m^3 K).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import reprlib
from dataclasses import dataclass, field, fields, replace
from typing import Any

__all__ = [
    "ThermalParameters",
    "FreezingParameters",
    "ElasticParameters",
    "DamageParameters",
    "Material",
    "solidification_validation",
    "sent_validation",
    "representative_cases",
    "parameter_table",
]


def finite_real(value: Any) -> float | None:
    """``float(value)`` for a finite real number that is not a bool, else None (also for an
    int beyond the float range)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    try:
        value = float(value)
    except (OverflowError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _check_number(owner: str, name: str, value: Any, *, positive: bool = False,
                  nonnegative: bool = False, interval: tuple[float, float] | None = None) -> float:
    """Validate one scalar; raise ValueError naming parameter, value and allowed range."""
    label = f"{owner}.{name}"
    # numbers.Real: int, float, numpy scalars, Fraction; a bool is not a physical constant
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{label} = {reprlib.repr(value)} ({type(value).__name__}): must be "
                         "a real number")
    real = finite_real(value)
    if real is None:  # NaN, infinite, or an int beyond the float range
        try:
            shown = repr(float(value))
        except OverflowError:
            shown = reprlib.repr(value)
        raise ValueError(f"{label} = {shown}: must be finite")
    value = real
    if positive and value <= 0:
        raise ValueError(f"{label} = {value!r}: must be > 0")
    if nonnegative and value < 0:
        raise ValueError(f"{label} = {value!r}: must be >= 0")
    if interval is not None and not (interval[0] <= value <= interval[1]):
        raise ValueError(f"{label} = {value!r}: must lie in [{interval[0]}, {interval[1]}]")
    return value


class _Validated:
    """Mixin: per-field constraints declared in ``rules`` (parameter -> {"positive",
    "nonnegative", "interval": (lo, hi)}) are checked in __post_init__."""

    rules: dict[str, dict] = {}
    _choices: dict[str, tuple[str, ...]] = {}

    def __post_init__(self) -> None:
        for name, allowed in self._choices.items():
            value = getattr(self, name)
            if value not in allowed:
                raise ValueError(f"{type(self).__name__}.{name} = {value!r}: must be one of "
                                 + ", ".join(repr(a) for a in allowed))
        for f in fields(self):
            if f.name not in self.rules:  # non-numeric fields (model) check themselves
                continue
            rule = self.rules[f.name]
            object.__setattr__(self, f.name, _check_number(type(self).__name__, f.name,
                                                           getattr(self, f.name), **rule))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class ThermalParameters(_Validated):
    """Heat conduction with latent heat (the paper's heat equation).

    Attributes:
        C_v: volumetric heat capacity [J/(m^3 K)].
        K_R: referential thermal conductivity [W/(m K)].
        T_m: melting temperature [K].
        L: latent heat of fusion per unit volume [J/m^3].
    """

    C_v: float = 1.71e6
    K_R: float = 1.0
    T_m: float = 273.0
    L: float = 1.4e8
    rules = {"C_v": {"positive": True}, "K_R": {"positive": True},
              "T_m": {"positive": True}, "L": {"nonnegative": True}}

    def reference_time(self, L_R: float) -> float:
        """t_R = C_v L_R^2 / K_R [s] (paper §4.3, §5)."""
        L_R = _check_number("reference_time", "L_R", L_R, positive=True)
        t_R = self.C_v * (L_R * L_R) / self.K_R  # (L_R**2 would raise OverflowError)
        if not math.isfinite(t_R):
            raise ValueError(f"reference_time: L_R = {L_R!r} gives t_R = C_v L_R^2 / K_R = "
                             f"{t_R!r}: must be finite")
        return t_R


@dataclass(frozen=True)
class FreezingParameters(_Validated):
    """Allen--Cahn freezing phase field (paper §3.3, the phase-field evolution equation).

    Attributes:
        M: mobility [m^3/(J s)].
        f0: double-well barrier height [J/m^3].
        beta: gradient-energy coefficient [J/m].
    """

    M: float = 1e-6
    f0: float = 1.44e3
    beta: float = 4e-3
    rules = {"M": {"positive": True}, "f0": {"nonnegative": True}, "beta": {"positive": True}}


@dataclass(frozen=True)
class ElasticParameters(_Validated):
    """Elasticity with a thermal/phase-change eigenstrain (paper §3.1, §3.3).

    Attributes:
        model: ``"neo-hookean"`` (slightly compressible, finite strain, §3.1) or
            ``"linear"`` (small-strain isotropic, used by the SENT validation §4.4).
        mu: shear modulus [Pa].
        K: bulk modulus [Pa].
        eps0: transformation strain of the water -> ice change [-].
        alpha_water: thermal expansion coefficient of water [1/K].
        alpha_ice: thermal expansion coefficient of ice [1/K].
    """

    mu: float = 10e3
    K: float = 10e6
    eps0: float = 0.03
    alpha_water: float = 50e-6
    alpha_ice: float = 50e-6
    model: str = "neo-hookean"
    rules = {"mu": {"positive": True}, "K": {"positive": True},
              "eps0": {"interval": (-0.5, 0.5)},
              "alpha_water": {"interval": (-1e-2, 1e-2)},
              "alpha_ice": {"interval": (-1e-2, 1e-2)}}
    _choices = {"model": ("neo-hookean", "linear")}

    @classmethod
    def from_young(cls, E: float, nu: float, **kw) -> "ElasticParameters":
        """Build from Young's modulus E [Pa] and Poisson ratio nu (0 < nu < 0.5)."""
        E = _check_number("ElasticParameters", "E", E, positive=True)
        nu = _check_number("ElasticParameters", "nu", nu, interval=(-0.999, 0.4999))
        return cls(mu=E / (2 * (1 + nu)), K=E / (3 * (1 - 2 * nu)), **kw)

    @property
    def lame_lambda(self) -> float:
        """First Lamé constant lambda = K - 2 mu / 3 [Pa]."""
        return self.K - 2.0 * self.mu / 3.0


@dataclass(frozen=True)
class DamageParameters(_Validated):
    """AT2 phase-field damage (paper §3.2, the history variable).

    Attributes:
        G_c: critical energy release rate [N/m = J/m^2].
        l: regularization length [m].
        k_res: residual stiffness: g_d(d) = (1 - k_res)(1-d)^2 + k_res, keeps the tangent of a fully
            damaged zone non-singular (documented in docs/modelling-choices.md).
        compression: what damage degrades under volumetric compression (J^e < 1).
            ``"degraded"`` (the paper, §3.1: g_d multiplies the whole energy) or
            ``"intact"``: the volumetric energy of a compressed point keeps its full
            stiffness (a damaged zone cannot be crushed to zero volume) while the isochoric
            and the tensile volumetric parts are degraded; damage is still driven by the
            full undegraded psi_0 (the paper's choice that tissue damages under compression
            too). Finite-strain models only; see docs/modelling-choices.md, "Case IV".
    """

    G_c: float = 1.5
    l: float = 0.5e-3
    k_res: float = 1e-6
    compression: str = "degraded"
    rules = {"G_c": {"positive": True}, "l": {"positive": True},
              "k_res": {"interval": (0.0, 0.1)}}
    _choices = {"compression": ("degraded", "intact")}


@dataclass(frozen=True)
class Material:
    """The full parameter set of one scene; any part may be unused by inactive physics."""

    thermal: ThermalParameters = field(default_factory=ThermalParameters)
    freezing: FreezingParameters = field(default_factory=FreezingParameters)
    elastic: ElasticParameters = field(default_factory=ElasticParameters)
    damage: DamageParameters = field(default_factory=DamageParameters)

    def __post_init__(self) -> None:
        for name, cls in (("thermal", ThermalParameters), ("freezing", FreezingParameters),
                          ("elastic", ElasticParameters), ("damage", DamageParameters)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"Material.{name} = {getattr(self, name)!r}: "
                                 f"must be a {cls.__name__}")
        if self.damage.compression != "degraded" and self.elastic.model == "linear":
            raise ValueError(f"DamageParameters.compression = {self.damage.compression!r}: "
                             "needs ElasticParameters.model = 'neo-hookean' (the linear model "
                             "degrades the whole energy)")

    def with_values(self, **values: float) -> "Material":
        """Return a copy with parameters replaced by ``name=value`` (e.g. ``G_c=1.0``).

        Names are looked up in the four groups; an unknown name raises ValueError listing
        the valid ones.
        """
        groups = {name: getattr(self, name) for name in ("thermal", "freezing", "elastic",
                                                        "damage")}
        updates: dict[str, dict[str, Any]] = {name: {} for name in groups}
        for key, value in values.items():
            owners = [g for g, obj in groups.items()
                      if key in {f.name for f in fields(obj)}]
            if not owners:
                valid = sorted({f.name for obj in groups.values() for f in fields(obj)})
                close = difflib.get_close_matches(key, valid, n=1, cutoff=0.5) or [
                    v for v in valid if v.lower() == key.lower()]
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ValueError(f"unknown material parameter {key!r}{hint}; valid: {valid}")
            updates[owners[0]][key] = value
        return Material(**{g: replace(obj, **updates[g]) for g, obj in groups.items()})

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def solidification_validation(M: float = 1e-6) -> Material:
    """Table 'Parameters for Solidification Validation Problem' (paper §4.3).

    L_R = 5 mm, K_R = 0.5 W/(m K), f0 = 180 J/m^3, beta = 1e-3 J/m, M in {1e-6, 1e-5, 1e-4}.
    """
    return Material(thermal=ThermalParameters(C_v=1.71e6, K_R=0.5, T_m=273.0, L=1.4e8),
                    freezing=FreezingParameters(M=M, f0=180.0, beta=1e-3))


def sent_validation(l: float = 0.015e-3) -> Material:
    """Table 'Parameters for SENT validation' (paper §4.4) in SI units.

    E = 210 kN/mm^2 = 210e9 Pa, nu = 0.3, G_c = 2.7e-3 kN/mm = 2700 N/m; l = 0.015 mm or
    0.0075 mm (paper Fig. SENT_results). Linear elasticity, no eigenstrain.
    """
    elastic = ElasticParameters.from_young(210e9, 0.3, eps0=0.0, alpha_water=0.0,
                                           alpha_ice=0.0, model="linear")
    return Material(elastic=elastic, damage=DamageParameters(G_c=2700.0, l=l))


def representative_cases(**overrides: float) -> Material:
    """Table 'Parameters for Representative Cases' (paper §5), with optional overrides.

    L_R = 10 mm, mu = 10 kPa, K = 1000 mu, eps0 = 0.03, G_c = 1.5 N/m, l = 0.5 mm,
    M = 1e-6, f0 = 1.44e3 J/m^3, beta = 4e-3 J/m, alpha = 50e-6 /K for water and ice.
    Overriding ``mu`` alone keeps the table's ratio K = 1000 mu (Case IV: mu = 1 kPa).
    """
    base = Material(thermal=ThermalParameters(C_v=1.71e6, K_R=1.0, T_m=273.0, L=1.4e8),
                    freezing=FreezingParameters(M=1e-6, f0=1.44e3, beta=4e-3),
                    elastic=ElasticParameters(mu=10e3, K=10e6, eps0=0.03,
                                              alpha_water=50e-6, alpha_ice=50e-6),
                    damage=DamageParameters(G_c=1.5, l=0.5e-3))
    if "mu" in overrides and "K" not in overrides:
        overrides = {**overrides, "K": 1e3 * overrides["mu"]}  # the table's K = 10^3 mu
    return base.with_values(**overrides) if overrides else base


def _attribute_docs(cls) -> dict[str, str]:
    """name -> description of the ``Attributes:`` section of ``cls``'s docstring."""
    docs, name = {}, None
    lines = (cls.__doc__ or "").split("Attributes:", 1)[-1].splitlines()
    for line in lines[1:]:
        stripped = line.strip()
        head, sep, rest = stripped.partition(":")
        if sep and head.isidentifier() and line.startswith(" " * 8) and not line.startswith(
                " " * 9):
            name = head
            docs[name] = rest.strip()
        elif name and stripped:
            docs[name] += " " + stripped
    return docs


def _allowed(rule: dict | None, choices: tuple | None) -> str:
    if choices:
        return " | ".join(choices)
    if rule is None:
        return "any"
    if rule.get("positive"):
        return "> 0"
    if rule.get("nonnegative"):
        return ">= 0"
    if "interval" in rule:
        lo, hi = rule["interval"]
        return f"[{lo:g}, {hi:g}]"
    return "any"


def parameter_table(material: Material | None = None) -> list[dict[str, Any]]:
    """Every material parameter: group, name, unit, value in ``material`` (default: the
    representative cases' table), allowed values and description (``ngcryo list --params``)."""
    import re

    material = material or representative_cases()
    rows = []
    for group in ("thermal", "freezing", "elastic", "damage"):
        obj = getattr(material, group)
        docs = _attribute_docs(type(obj))
        for f in fields(obj):
            text = docs.get(f.name, "")
            unit = re.search(r"\[([^\]]+)\]", text)
            value = getattr(obj, f.name)
            rows.append({"group": group, "name": f.name,
                         "unit": unit.group(1) if unit else "-", "value": value,
                         "allowed": _allowed(obj.rules.get(f.name),
                                             obj._choices.get(f.name)),
                         "description": re.split(r"(?<=\.)\s", re.sub(
                             r"\s*\[[^\]]+\]", "", text).replace("``", "").strip())[0]})
    return rows
