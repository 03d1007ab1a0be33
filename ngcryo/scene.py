"""A scene: geometry, material, active physics, boundary and initial data, times.

A scene is a plain description; :meth:`Scene.validate` checks every entry against the mesh
and the allowed ranges and raises ``ValueError`` naming the entry, its value and what is
allowed -- before any finite-element space or form exists. ``ngcryo.Simulation`` builds only
the fields the scene activates: a thermal-only scene assembles no mechanics or damage.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from .parameters import Material
from .solvers.newton import NewtonOptions
from .solvers.staggered import StaggeredOptions

__all__ = ["PHYSICS", "OUTPUTS", "DisplacementBC", "Pin", "TimeStepOptions", "Scene",
           "PAPER_GROUPS"]

PHYSICS = ("thermal", "freezing", "mechanics", "damage")

#: output quantity -> field it needs
OUTPUTS = {"T": "thermal", "phi": "freezing", "u": "mechanics", "p": "mechanics",
           "P": "mechanics", "psi_el": "mechanics", "d": "damage", "H": "damage"}

#: the paper's staggered grouping (§4.1): monolithic (u, p, T, phi), then damage
PAPER_GROUPS = (("mechanics", "thermal", "freezing"), ("damage",))

Value = float | Any | Callable[[float], Any]


@dataclass(frozen=True)
class DisplacementBC:
    """u_component = value on region (component 0 = X1, 1 = X2, 2 = X3)."""

    region: str
    component: int
    value: Value = 0.0


@dataclass(frozen=True)
class Pin:
    """Fix the listed displacement components at the mesh vertex nearest to ``point``.

    Two pins (one point fully, a second point in the direction normal to the line joining
    them) remove rigid-body motion of a traction-free body without constraining its
    deformation (a statically determinate support).
    """

    point: tuple[float, ...]
    components: tuple[int, ...] = (0, 1)


@dataclass(frozen=True)
class TimeStepOptions:
    """Step control: cut back on failure, regrow after easy steps.

    Attributes:
        cutback: factor applied to dt after a failed step.
        growth: factor applied after ``grow_after`` consecutive successful steps, up to the
            scene's dt.
        dt_min: smallest step [s] before the run stops with a diagnostic; default dt / 1024.
        target_change: symbol -> wanted largest nodal change per step, e.g. ``{"d": 0.01}``:
            the next step is scaled by ``0.9 * target / change`` (between ``cutback`` and
            ``growth``), so steps are short while damage grows and long once it has
            settled; a step whose change exceeds twice its target is redone shorter.
            Only for fields outside a substepped first block.
    """

    cutback: float = 0.5
    growth: float = 1.5
    grow_after: int = 3
    dt_min: float | None = None
    target_change: dict[str, float] = field(default_factory=dict)

    def __post_init__(self):
        if not (0 < self.cutback < 1):
            raise ValueError(f"TimeStepOptions.cutback = {self.cutback!r}: must lie in (0, 1)")
        if self.growth < 1:
            raise ValueError(f"TimeStepOptions.growth = {self.growth!r}: must be >= 1")
        if self.dt_min is not None and not self.dt_min > 0:
            raise ValueError(f"TimeStepOptions.dt_min = {self.dt_min!r}: must be > 0")
        for sym, target in dict(self.target_change).items():
            if sym not in ("T", "phi", "u", "p", "d") or isinstance(target, bool) or not (
                    isinstance(target, (int, float)) and target > 0):
                raise ValueError(f"TimeStepOptions.target_change[{sym!r}] = {target!r}: the "
                                 "symbol must be one of T, phi, u, p, d and the target > 0")


@dataclass
class Scene:
    """Everything a run needs, in SI units.

    Attributes:
        mesh: ``ngsolve.Mesh`` with named boundaries.
        material: :class:`~ngcryo.parameters.Material`.
        physics: active fields, a subset of ``PHYSICS``.
        end_time, dt: final time and (largest) time step [s]. For quasi-static mechanics the
            "time" is a load parameter.
        temperature: region regex -> prescribed temperature [K] (number, CF or ``f(t)``).
        displacement: prescribed displacement components.
        pins: vertices fixed against rigid-body motion.
        initial: initial values of ``T``, ``phi``, ``d`` (number or CoefficientFunction);
            defaults: T = T_m, phi = 1, d = 0.
        output_times: times at which outputs are written (always hit exactly).
        outputs: names of the output quantities (see ``OUTPUTS``).
        groups: staggered grouping of fields; default the paper's (``PAPER_GROUPS``).
        T_reference: temperature used when the thermal field is inactive (default T_m).
        mechanics_formulation: ``"mixed"`` (u--p Taylor--Hood) or ``"displacement"``.
        displacement_order: polynomial order of u.
        thermoelastic: include the thermo-elastic heating terms of eq. temp_evol.
        bounds_tol: how far phi and d may leave [0, 1] before a step counts as failed.
        lazy: field -> {symbol: threshold}: re-solve that field's block only when one of
            the listed symbols (read from other blocks) changed by more than its threshold
            (max nodal change) since the block's last solve, e.g.
            ``{"mechanics": {"T": 0.5, "phi": 0.02}}``. Output instants always solve
            everything; default: solve every block in every step (the paper's scheme).
        compile: ``"fast"`` (NGSolve ``Compile()``), ``"real"`` (C++ via g++, for long runs)
            or ``"none"``.
        substep: multirate time stepping. ``None`` (default): every block takes the step
            ``dt`` (the paper's scheme). A number ``h``: the first block -- which must not
            contain mechanics or damage, e.g. (thermal, freezing) -- is integrated over each
            step ``dt`` by its own backward-Euler substeps of at most ``h`` (adapted to its
            Newton counts, cut back on failure), reading the later blocks' fields from the
            end of the previous step; the later blocks (quasi-static mechanics, damage) are
            then solved once per step ``dt`` and staggered among themselves. Documented
            and measured in docs/modelling-choices.md.
    """

    mesh: Any
    material: Material
    physics: Sequence[str]
    end_time: float
    dt: float
    temperature: dict[str, Value] = field(default_factory=dict)
    displacement: Sequence[DisplacementBC] = ()
    pins: Sequence[Pin] = ()
    initial: dict[str, Any] = field(default_factory=dict)
    output_times: Sequence[float] = ()
    outputs: Sequence[str] = ()
    groups: Sequence[Sequence[str]] | None = None
    T_reference: float | None = None
    mechanics_formulation: str = "mixed"
    displacement_order: int = 2
    thermoelastic: bool = False
    bounds_tol: float = 0.05
    lazy: dict[str, dict[str, float]] = field(default_factory=dict)
    compile: str = "fast"
    substep: float | None = None
    newton: NewtonOptions = field(default_factory=NewtonOptions)
    staggered: StaggeredOptions = field(default_factory=StaggeredOptions)
    time_step: TimeStepOptions = field(default_factory=TimeStepOptions)
    name: str = "scene"

    # -- validation ----------------------------------------------------------------------
    def validate(self) -> None:
        """Raise ValueError for any entry that cannot run; touches no FE machinery."""
        if not isinstance(self.material, Material):
            raise ValueError(f"Scene.material = {self.material!r}: must be a ngcryo Material")
        physics = tuple(self.physics)
        unknown = [p for p in physics if p not in PHYSICS]
        if unknown or not physics:
            raise ValueError(f"Scene.physics = {list(physics)!r}: must be a non-empty subset "
                             f"of {list(PHYSICS)}")
        if "damage" in physics and "mechanics" not in physics:
            raise ValueError("Scene.physics: 'damage' needs 'mechanics' (its driving energy)")
        for name in ("end_time", "dt"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v <= 0:
                raise ValueError(f"Scene.{name} = {v!r}: must be a finite number > 0")
        if self.dt > self.end_time:
            raise ValueError(f"Scene.dt = {self.dt!r}: must not exceed end_time = "
                             f"{self.end_time!r}")
        for t in self.output_times:
            if not (0 <= t <= self.end_time * (1 + 1e-12)):
                raise ValueError(f"Scene.output_times contains {t!r}: must lie in "
                                 f"[0, end_time = {self.end_time!r}]")
        for out in self.outputs:
            if out not in OUTPUTS:
                raise ValueError(f"Scene.outputs contains {out!r}: allowed {sorted(OUTPUTS)}")
            if OUTPUTS[out] not in physics:
                raise ValueError(f"Scene.outputs contains {out!r}, which needs the inactive "
                                 f"field {OUTPUTS[out]!r}; active: {list(physics)}")
        if self.mechanics_formulation not in ("mixed", "displacement"):
            raise ValueError(f"Scene.mechanics_formulation = {self.mechanics_formulation!r}: "
                             "must be 'mixed' or 'displacement'")
        if not isinstance(self.displacement_order, int) or self.displacement_order < 1 or (
                self.mechanics_formulation == "mixed" and self.displacement_order < 2):
            raise ValueError(f"Scene.displacement_order = {self.displacement_order!r}: must "
                             "be an int >= 1 (>= 2 for the mixed formulation)")
        if self.compile not in ("none", "fast", "real"):
            raise ValueError(f"Scene.compile = {self.compile!r}: must be 'none', 'fast' or 'real'")
        if not (0 <= self.bounds_tol < 1):
            raise ValueError(f"Scene.bounds_tol = {self.bounds_tol!r}: must lie in [0, 1)")
        for f, symbols in self.lazy.items():
            if f not in physics or not isinstance(symbols, dict):
                raise ValueError(f"Scene.lazy[{f!r}]: must name an active field with a dict "
                                 f"{{symbol: threshold}}; active: {list(physics)}")
            for sym, tol in symbols.items():
                if sym not in ("T", "phi", "u", "p", "d") or not (
                        isinstance(tol, (int, float)) and tol >= 0):
                    raise ValueError(f"Scene.lazy[{f!r}][{sym!r}] = {tol!r}: symbol must be one "
                                     "of T, phi, u, p, d and the threshold a number >= 0")
        self._validate_substep()
        self._validate_mesh()
        self._validate_boundaries(physics)
        self._validate_initial(physics)
        for group in (self.groups if self.groups is not None else PAPER_GROUPS):
            for f in group:
                if f not in PHYSICS:
                    raise ValueError(f"Scene.groups contains {f!r}: allowed {list(PHYSICS)}")
        grouped = [f for g in self.resolved_groups() for f in g]
        if sorted(grouped) != sorted(physics):
            raise ValueError(f"Scene.groups = {self.groups!r}: must contain every active field "
                             f"{list(physics)} exactly once")

    def _validate_substep(self) -> None:
        h = self.substep
        if h is None:
            return
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not (
                math.isfinite(h) and 0 < h <= self.dt):
            raise ValueError(f"Scene.substep = {h!r}: must be None or a number in "
                             f"(0, dt = {self.dt!r}]")
        groups = self.resolved_groups()
        if len(groups) < 2 or {"mechanics", "damage"} & set(groups[0]):
            raise ValueError(f"Scene.substep = {h!r} needs a first group without mechanics "
                             f"and damage followed by other groups; groups = "
                             f"{[list(g) for g in groups]}")

    def _validate_mesh(self) -> None:
        mesh = self.mesh
        if mesh is None or not hasattr(mesh, "ne"):
            raise ValueError(f"Scene.mesh = {mesh!r}: must be an ngsolve.Mesh")
        if mesh.ne == 0:
            raise ValueError("Scene.mesh has no elements")
        if mesh.dim not in (2, 3):
            raise ValueError(f"Scene.mesh.dim = {mesh.dim}: must be 2 or 3")

    def _validate_boundaries(self, physics) -> None:
        names = set(self.mesh.GetBoundaries()) - {""}
        checks = [(f"Scene.temperature[{r!r}]", r) for r in self.temperature]
        checks += [(f"Scene.displacement[{i}].region", bc.region)
                   for i, bc in enumerate(self.displacement)]
        for label, regex in checks:
            if not isinstance(regex, str) or not any(re.fullmatch(regex, n) for n in names):
                raise ValueError(f"{label} = {regex!r} matches no boundary of the mesh; "
                                 f"it has {sorted(names)}")
        if self.temperature and "thermal" not in physics:
            raise ValueError("Scene.temperature is given but 'thermal' is not active")
        if (self.displacement or self.pins) and "mechanics" not in physics:
            raise ValueError("Scene.displacement/pins are given but 'mechanics' is not active")
        for i, bc in enumerate(self.displacement):
            if bc.component not in range(self.mesh.dim):
                raise ValueError(f"Scene.displacement[{i}].component = {bc.component!r}: "
                                 f"must be in 0..{self.mesh.dim - 1}")
        for i, pin in enumerate(self.pins):
            if len(pin.point) != self.mesh.dim or any(c not in range(self.mesh.dim)
                                                      for c in pin.components):
                raise ValueError(f"Scene.pins[{i}] = {pin!r}: point needs {self.mesh.dim} "
                                 f"coordinates and components in 0..{self.mesh.dim - 1}")

    def _validate_initial(self, physics) -> None:
        allowed = {"T": "thermal", "phi": "freezing", "d": "damage"}
        for key, value in self.initial.items():
            if key not in allowed:
                raise ValueError(f"Scene.initial[{key!r}]: unknown; allowed {sorted(allowed)}")
            if allowed[key] not in physics:
                raise ValueError(f"Scene.initial[{key!r}] given but {allowed[key]!r} is inactive")
            if key == "T":
                lo, hi = 0.0, math.inf
            else:
                lo, hi = 0.0, 1.0
            values = _sample(value, self.mesh)
            if values is None:
                raise ValueError(f"Scene.initial[{key!r}] = {value!r}: must be a number or a "
                                 "scalar CoefficientFunction")
            bad = values[(values < lo) | (values > hi) | ~np.isfinite(values)]
            if bad.size:
                raise ValueError(f"Scene.initial[{key!r}] takes the value {float(bad[0])!r} on the "
                                 f"mesh: must lie in [{lo}, {hi}]")

    def resolved_groups(self) -> list[list[str]]:
        """The staggered grouping restricted to the active fields, empty groups dropped."""
        physics = tuple(self.physics)
        groups = self.groups if self.groups is not None else PAPER_GROUPS
        out = [[f for f in g if f in physics] for g in groups]
        return [g for g in out if g]


def _sample(value, mesh):
    """Values of a number or scalar CF at the mesh vertices (None if not scalar)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return np.array([float(value)])
    try:
        if getattr(value, "dim", 1) != 1:
            return None
        pts = np.array([v.point for v in mesh.vertices])
        coords = [pts[:, k] for k in range(mesh.dim)]
        return np.asarray(value(mesh(*coords)), dtype=float).ravel()
    except Exception:
        return None
