"""A scene: geometry, material, active physics, boundary and initial data, times.

A scene is a plain description; :meth:`Scene.validate` checks every entry against the mesh
and the allowed ranges and raises ``ValueError`` naming the entry, its value and what is
allowed -- before any finite-element space or form exists. ``ngcryo.Simulation`` builds only
the fields the scene activates: a thermal-only scene assembles no mechanics or damage.
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Mapping
from collections.abc import Sequence as _SequenceABC
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from .parameters import Material
from .solvers.newton import NewtonOptions
from .solvers.options_check import require_bool
from .physics import field_classes
from .solvers.staggered import StaggeredOptions

__all__ = ["PHYSICS", "Convection", "DisplacementBC", "Pin", "TimeStepOptions", "Scene",
           "PAPER_GROUPS"]

#: the fields of the paper's model (``ngcryo.physics``), in the order they are built
PHYSICS = tuple(cls.name for cls in field_classes())

#: the paper's staggered grouping (§4.1): monolithic (u, p, T, phi), then damage
PAPER_GROUPS = (("mechanics", "thermal", "freezing"), ("damage",))
#: a scene needing more steps than this (end_time / dt) is refused: it would never finish
MAX_STEPS = 1e9
#: time discretizations of the substepped first block (TimeStepOptions.substep_scheme)
SUBSTEP_SCHEMES = ("backward-euler", "bdf2")
#: compile modes of the forms (Scene.compile)
COMPILE_MODES = ("auto", "fast", "real", "none")
#: above this many unknowns (all fields) ``compile="auto"`` builds the forms as C++
AUTO_REAL_NDOF = 100_000


def _fields() -> list[str]:
    """Names of the registered fields (``ngcryo.physics.register_field``)."""
    return [cls.name for cls in field_classes()]


def _symbols() -> list[str]:
    """The unknowns of the registered fields."""
    return [s for cls in field_classes() for s in cls.symbols]


def _real(v) -> bool:
    """A real number: int, float, numpy scalar, Fraction -- not a bool."""
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _finite(v) -> bool:
    """A finite real number (an int too large for a float is not)."""
    if not _real(v):
        return False
    try:
        return math.isfinite(float(v))
    except (OverflowError, ValueError):
        return False


def _integer(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _is_list(v) -> bool:
    """A list-like of entries: a sequence (not a string) or a 1-D numpy array."""
    if isinstance(v, np.ndarray):
        return v.ndim == 1
    return isinstance(v, _SequenceABC) and not isinstance(v, (str, bytes))


def _is_cf(v) -> bool:
    from ngsolve import CoefficientFunction

    return isinstance(v, CoefficientFunction)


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
class Convection:
    """Convective heat transfer to a bath, q . n = h (T - T_bath(t)), on a boundary.

    ``h`` [W/(m^2 K)] >= 0; ``T_bath`` [K] > 0: a number, a scalar CoefficientFunction, or
    ``f(t)`` (e.g. a :class:`~ngcryo.cases.PiecewiseLinear` table). A Robin term of the heat
    equation (``ngcryo.physics.thermal``; docs/modelling-choices.md).
    """

    h: float
    T_bath: Value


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
            A field of a substepped first block counts its change over the whole step
            (e.g. ``{"phi": 0.2}``: the front's advance per step).
        predictor: start the Newton iteration of a (T, phi) substep from the linear
            extrapolation of the step's last two substeps instead of the last one (fewer
            iterations; the first substep of a step starts from the step's start state).
        adapt_substeps: shrink a (T, phi) substep by 0.7 after a solve of more than 8
            Newton iterations and grow it only after one of at most 4 (default); False keeps
            substeps at ``scene.substep`` except after a failure (cut back, then regrown by
            ``growth`` per solve), so that runs with other solver settings take the same
            substeps (solver and time-step studies).
        substep_tolerance: symbol -> tolerance of the local time error of one (T, phi)
            substep, e.g. ``{"T": 0.005, "phi": 2e-4}`` (K and -): substeps may then grow
            beyond ``scene.substep``, up to ``substep_max``, while the scheme's estimated
            local error stays below it (:class:`~ngcryo.time_integration.Substepper`).
            Empty (default): at most ``scene.substep``, lengths from the Newton counts.
        substep_max: the largest substep with ``substep_tolerance`` [s]; default (None)
            the step ``scene.dt``.
        substep_scheme: time discretization of the substepped first block (with
            ``Scene.substep``; without substeps every block takes backward-Euler steps):
            ``"bdf2"`` (default), the variable-step two-step backward differentiation
            formula (second order; its first substep is backward Euler), or
            ``"backward-euler"``. See :class:`~ngcryo.time_integration.Substepper`.
        sample_history: with damage and multirate substeps, the history H = max psi_0 also
            takes psi_0 at the end of every (T, phi) substep inside a step, with the
            displacement interpolated linearly in time between the step's two mechanics
            solutions (``DamageField.update_history``); default False: at the step's end
            only. The stress spike of a node that freezes within a step is then not missed
            between two mechanics solves.
        samples_per_substep: with ``sample_history``, psi_0 is taken at this many equally
            spaced instants of every substep (ending at its end; the step's end itself is
            the step's own solution), T and phi linear in time between the substep's two
            levels; default 1 (the substep ends). No extra solve, one psi_0 evaluation
            per sample and staggered pass. Where two fronts meet (Case II 32^2) 2 or 4
            moved d there by +1.2 / +0.6 %, within the scatter that other step sequences
            give (docs/modelling-choices.md, "The (T, phi) substep cap of BDF2").
        predictor_order: extrapolation of a substep's initial guess (with ``predictor``):
            1, linear from the last two levels; 2 (default), quadratic from the last three
            where they are kept (BDF2 substeps with ``substep_tolerance``), else linear.
        first_step_fraction: the first step's length as a fraction of the scene's ``dt``, in
            (0, 1]; default 1. With ``target_change`` a step whose change overshoots is
            redone shorter down to dt / 64, and the initial jump of d made the cases' first
            step do so up to 6 times (dt -> dt / 64, each attempt a full solve): starting at
            1/64 takes that first step without the attempts (the cases). Without
            ``target_change`` a short first step regrows by ``growth`` after every
            ``grow_after`` easy steps: fixed-step variants of the cases reset it to 1.
        step_predictor: start the mechanics Newton iteration of a step (its first staggered
            pass) from the linear extrapolation of (u, p) over the last two accepted steps,
            ``w_n + (dt / dt_prev)(w_n - w_{n-1})``, instead of ``w_n`` (default True). The
            step's load increment is then mostly in the initial guess: Case IV at maxh
            L_R/40, 30 steps: mechanics iterations 164 -> 136, factorizations 31 -> 14;
            Case I at 200^2, 6 steps: iterations 34 -> 30; at Case I's 32^2, where the
            front moves node by node, more iterations for fewer factorizations at the same
            cost (docs/modelling-choices.md, "Nonlinear solvers"). The converged step is
            the same to the Newton tolerance. Not applied to a substepped first block (its
            substeps have ``predictor``) nor to d. Off in the SENT validation
            (displacement-driven, linear in its first pass: 86 % more mechanics
            iterations with it, ``ngcryo.validation.sent.sent_scene``).
    """

    cutback: float = 0.5
    growth: float = 1.5
    grow_after: int = 3
    dt_min: float | None = None
    target_change: dict[str, float] = field(default_factory=dict)
    predictor: bool = True
    adapt_substeps: bool = True
    substep_tolerance: dict[str, float] = field(default_factory=dict)
    substep_max: float | None = None
    substep_scheme: str = "bdf2"
    sample_history: bool = False
    samples_per_substep: int = 1
    predictor_order: int = 2
    first_step_fraction: float = 1.0
    step_predictor: bool = True

    def __post_init__(self):
        if not (_real(self.cutback) and 0 < self.cutback < 1):
            raise ValueError(f"TimeStepOptions.cutback = {self.cutback!r}: must be a number "
                             "in (0, 1)")
        if not (_finite(self.growth) and self.growth >= 1):
            raise ValueError(f"TimeStepOptions.growth = {self.growth!r}: must be a finite "
                             "number >= 1")
        if not (_integer(self.grow_after) and self.grow_after >= 1):
            raise ValueError(f"TimeStepOptions.grow_after = {self.grow_after!r}: must be an "
                             "int >= 1")
        if self.dt_min is not None and not (_finite(self.dt_min) and self.dt_min > 0):
            raise ValueError(f"TimeStepOptions.dt_min = {self.dt_min!r}: must be None or a "
                             "finite number > 0")
        if not (_finite(self.first_step_fraction) and 0 < self.first_step_fraction <= 1):
            raise ValueError(f"TimeStepOptions.first_step_fraction = "
                             f"{self.first_step_fraction!r}: must be a number in (0, 1]")
        if self.substep_max is not None and not (_finite(self.substep_max)
                                                 and self.substep_max > 0):
            raise ValueError(f"TimeStepOptions.substep_max = {self.substep_max!r}: must be "
                             "None or a finite number > 0")
        for name in ("predictor", "adapt_substeps", "sample_history", "step_predictor"):
            require_bool(self, name)
        if not (_integer(self.samples_per_substep) and 1 <= self.samples_per_substep <= 16):
            raise ValueError(f"TimeStepOptions.samples_per_substep = "
                             f"{self.samples_per_substep!r}: must be an int in [1, 16]")
        if not (_integer(self.predictor_order) and self.predictor_order in (1, 2)):
            raise ValueError(f"TimeStepOptions.predictor_order = {self.predictor_order!r}: "
                             "must be 1 (linear) or 2 (quadratic)")
        if self.samples_per_substep > 1 and not self.sample_history:
            raise ValueError(f"TimeStepOptions.samples_per_substep = "
                             f"{self.samples_per_substep!r} needs sample_history = True")
        if self.substep_scheme not in SUBSTEP_SCHEMES:
            raise ValueError(f"TimeStepOptions.substep_scheme = {self.substep_scheme!r}: "
                             f"allowed {list(SUBSTEP_SCHEMES)}")
        for name, example in (("target_change", "{'d': 0.005}"),
                              ("substep_tolerance", "{'T': 0.05, 'phi': 0.01}")):
            values = getattr(self, name)
            if not isinstance(values, Mapping):
                raise ValueError(f"TimeStepOptions.{name} = {values!r}: must be a dict "
                                 f"{{symbol: value}}, e.g. {example}")
            for sym, value in values.items():
                if not (isinstance(sym, str) and sym in _symbols()) or not (
                        _finite(value) and value > 0):
                    raise ValueError(f"TimeStepOptions.{name}[{sym!r}] = {value!r}: the "
                                     f"symbol must be one of {', '.join(_symbols())} and the "
                                     "value a finite number > 0")


@dataclass
class Scene:
    """Everything a run needs, in SI units.

    Attributes:
        mesh: ``ngsolve.Mesh`` with named boundaries.
        material: :class:`~ngcryo.parameters.Material`.
        physics: active fields: names of registered fields (``PHYSICS``, the paper's four,
            or any registered with ``ngcryo.physics.register_field``).
        end_time, dt: final time and (largest) time step [s]. For quasi-static mechanics the
            "time" is a load parameter.
        temperature: region regex -> prescribed temperature [K] (number, CF or ``f(t)``).
        convection: region regex -> :class:`Convection` (q . n = h (T - T_bath(t))).
        heat_flux: region regex -> prescribed outward heat flux q . n [W/m^2] (number, CF or
            ``f(t)``; positive: heat leaves the body). A boundary without temperature,
            convection or flux is insulated (q . n = 0).
        displacement: prescribed displacement components.
        pins: vertices fixed against rigid-body motion.
        initial: initial values of ``T``, ``phi``, ``d`` (number or CoefficientFunction);
            defaults: T = T_m, phi = 1, d = 0.
        output_times: times at which outputs are written (always hit exactly).
        groups: staggered grouping of fields; default the paper's (``PAPER_GROUPS``), each
            further field in a group of its own after them.
        T_reference: temperature used when the thermal field is inactive (default T_m).
        mechanics_formulation: ``"mixed"`` (u--p Taylor--Hood) or ``"displacement"``.
        history_energy: how the damage-driving psi_0 is evaluated in the mixed formulation:
            ``"pressure"`` (default: volumetric part p^2/(2K) from the discrete pressure,
            whose limit does not depend on the mesh) or ``"displacement"`` (K/2 (ln J^e)^2
            pointwise from u, which is mesh-dependent where the eigenstrain varies within a
            cell; docs/accuracy.md).
        displacement_order: polynomial order of u.
        thermoelastic: include the thermo-elastic heating terms of the paper's heat equation.
        bounds_tol: how far phi and d may leave [0, 1] before a step counts as failed.
        compile: ``"auto"`` (default: ``"real"`` when the scene has more than
            ``AUTO_REAL_NDOF`` unknowns, where a run takes hours and the C++ build tens of
            seconds, else ``"fast"``), ``"fast"`` (NGSolve ``Compile()``), ``"real"`` (C++
            via the system compiler; falls back to ``"fast"`` without one) or ``"none"``.
        substep: multirate time stepping. ``None`` (default): every block takes the step
            ``dt`` (the paper's scheme). A number ``h``: the first block -- which must not
            contain mechanics or damage, e.g. (thermal, freezing) -- is integrated over each
            step ``dt`` by its own substeps (``time_step.substep_scheme``) of at most ``h``
            (adapted to its Newton counts, cut back on failure), reading the later blocks'
            fields from the end of the previous step; the later blocks (quasi-static
            mechanics, damage) are then solved once per step ``dt`` and staggered among
            themselves. Documented and measured in docs/modelling-choices.md.
        newton: Newton options of every block, unless ``newton_by_field`` names one of the
            block's fields.
        newton_by_field: field -> NewtonOptions for the block that contains that field, e.g.
            a monotone line search for mechanics (``{"mechanics": NewtonOptions(
            max_growth=1.0)}``) while (T, phi) keeps the non-monotone one.
    """

    mesh: Any
    material: Material
    physics: Sequence[str]
    end_time: float
    dt: float
    temperature: dict[str, Value] = field(default_factory=dict)
    convection: dict[str, Convection] = field(default_factory=dict)
    heat_flux: dict[str, Value] = field(default_factory=dict)
    displacement: Sequence[DisplacementBC] = ()
    pins: Sequence[Pin] = ()
    initial: dict[str, Any] = field(default_factory=dict)
    output_times: Sequence[float] = ()
    groups: Sequence[Sequence[str]] | None = None
    T_reference: float | None = None
    mechanics_formulation: str = "mixed"
    history_energy: str = "pressure"
    displacement_order: int = 2
    thermoelastic: bool = False
    bounds_tol: float = 0.05
    compile: str = "auto"
    substep: float | None = None
    newton: NewtonOptions = field(default_factory=NewtonOptions)
    newton_by_field: dict[str, NewtonOptions] = field(default_factory=dict)
    staggered: StaggeredOptions = field(default_factory=StaggeredOptions)
    time_step: TimeStepOptions = field(default_factory=TimeStepOptions)
    name: str = "scene"

    # -- validation ----------------------------------------------------------------------
    def validate(self) -> None:
        """Raise ValueError for any entry that cannot run; touches no FE machinery.

        Every entry is checked for its type and range (wrong types, NaN, infinities and
        out-of-range values are refused with a message naming ``Scene.<entry>``), then
        against the mesh (boundary names, initial values at the vertices, orientation of
        the elements) and against each other (groups, substep).
        """
        if not isinstance(self.material, Material):
            raise ValueError(f"Scene.material = {self.material!r}: must be a ngcryo Material")
        physics = self._validate_physics()
        for name in ("end_time", "dt"):
            v = getattr(self, name)
            if not _finite(v) or v <= 0:
                raise ValueError(f"Scene.{name} = {v!r}: must be a finite number > 0")
        if self.dt > self.end_time:
            raise ValueError(f"Scene.dt = {self.dt!r}: must not exceed end_time = "
                             f"{self.end_time!r}")
        if self.end_time / self.dt > MAX_STEPS:
            raise ValueError(f"Scene.dt = {self.dt!r}: end_time = {self.end_time!r} would "
                             f"need {self.end_time / self.dt:.3g} steps, more than "
                             f"{MAX_STEPS:.0e}; choose a larger dt")
        if not _is_list(self.output_times):
            raise ValueError(f"Scene.output_times = {self.output_times!r}: must be a list of "
                             f"times in [0, end_time = {self.end_time!r}]")
        for t in self.output_times:
            if not (_finite(t) and 0 <= t <= self.end_time * (1 + 1e-12)):
                raise ValueError(f"Scene.output_times contains {t!r}: must lie in "
                                 f"[0, end_time = {self.end_time!r}]")
        self._validate_options()
        self._validate_groups()
        self._validate_newton_by_field(physics)
        self._validate_substep()
        self._validate_mesh()
        self._validate_boundaries(physics)
        self._validate_initial(physics)
        grouped = [f for g in self.resolved_groups() for f in g]
        if sorted(grouped) != sorted(physics):
            raise ValueError(f"Scene.groups = {self.groups!r}: must contain every active field "
                             f"{list(physics)} exactly once")

    def _validate_physics(self) -> tuple:
        names = _fields()
        if not _is_list(self.physics):
            raise ValueError(f"Scene.physics = {self.physics!r}: must be a non-empty list, a "
                             f"subset of {names}")
        physics = tuple(self.physics)
        unknown = [p for p in physics if not isinstance(p, str) or p not in names]
        if unknown or not physics:
            raise ValueError(f"Scene.physics = {list(physics)!r}: must be a non-empty subset "
                             f"of {names}")
        twice = sorted({p for p in physics if physics.count(p) > 1})
        if twice:
            raise ValueError(f"Scene.physics = {list(physics)!r}: lists {twice} more than once")
        for cls in field_classes():
            missing = [r for r in cls.requires if cls.name in physics and r not in physics]
            if missing:
                raise ValueError(f"Scene.physics: {cls.name!r} needs "
                                 + ", ".join(repr(r) for r in missing))
        return physics

    def _validate_options(self) -> None:
        """Scalar entries and the option objects."""
        if not isinstance(self.mechanics_formulation, str) or self.mechanics_formulation not in (
                "mixed", "displacement"):
            raise ValueError(f"Scene.mechanics_formulation = {self.mechanics_formulation!r}: "
                             "must be 'mixed' or 'displacement'")
        if not isinstance(self.history_energy, str) or self.history_energy not in (
                "pressure", "displacement"):
            raise ValueError(f"Scene.history_energy = {self.history_energy!r}: must be "
                             "'pressure' or 'displacement'")
        if not _integer(self.displacement_order) or self.displacement_order < 1 or (
                self.mechanics_formulation == "mixed" and self.displacement_order < 2):
            raise ValueError(f"Scene.displacement_order = {self.displacement_order!r}: must "
                             "be an int >= 1 (>= 2 for the mixed formulation)")
        if not isinstance(self.compile, str) or self.compile not in COMPILE_MODES:
            raise ValueError(f"Scene.compile = {self.compile!r}: must be one of "
                             f"{', '.join(repr(m) for m in COMPILE_MODES)}")
        if not (_real(self.bounds_tol) and 0 <= self.bounds_tol < 1):
            raise ValueError(f"Scene.bounds_tol = {self.bounds_tol!r}: must lie in [0, 1)")
        if self.T_reference is not None and not (_finite(self.T_reference)
                                                 and self.T_reference > 0):
            raise ValueError(f"Scene.T_reference = {self.T_reference!r}: must be None or a "
                             "temperature > 0 [K]")
        if not isinstance(self.thermoelastic, bool):
            raise ValueError(f"Scene.thermoelastic = {self.thermoelastic!r}: must be True or "
                             "False")
        if not isinstance(self.name, str):
            raise ValueError(f"Scene.name = {self.name!r}: must be a string")
        for name, cls in (("newton", NewtonOptions), ("staggered", StaggeredOptions),
                          ("time_step", TimeStepOptions)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"Scene.{name} = {getattr(self, name)!r}: must be a "
                                 f"{cls.__name__}")

    def _validate_newton_by_field(self, physics) -> None:
        if not isinstance(self.newton_by_field, Mapping):
            raise ValueError(f"Scene.newton_by_field = {self.newton_by_field!r}: must be a dict "
                             "{field: NewtonOptions}")
        for f, options in self.newton_by_field.items():
            if not isinstance(f, str) or f not in physics:
                raise ValueError(f"Scene.newton_by_field[{f!r}]: must name an active field; "
                                 f"active (Scene.physics): {list(physics)}")
            if not isinstance(options, NewtonOptions):
                raise ValueError(f"Scene.newton_by_field[{f!r}] = {options!r}: must be a "
                                 "NewtonOptions")
        for group in self.resolved_groups():
            named = [f for f in group if f in self.newton_by_field]
            if len({self.newton_by_field[f] for f in named}) > 1:
                raise ValueError(f"Scene.newton_by_field: fields {named} are solved in one "
                                 f"block (group {list(group)}) but given different options")

    def newton_options(self, group) -> NewtonOptions:
        """The Newton options of the block that solves ``group`` (see ``newton_by_field``)."""
        return next((self.newton_by_field[f] for f in group if f in self.newton_by_field),
                    self.newton)

    def _validate_groups(self) -> None:
        if self.groups is None:
            return
        names = _fields()
        if not _is_list(self.groups):
            raise ValueError(f"Scene.groups = {self.groups!r}: must be None or a list of "
                             f"lists of fields from {names}")
        for group in self.groups:
            if not _is_list(group):
                raise ValueError(f"Scene.groups contains {group!r}: each group must be a list "
                                 f"of fields from {names}")
            for f in group:
                if not isinstance(f, str) or f not in names:
                    raise ValueError(f"Scene.groups contains {f!r}: allowed {names}")

    def _validate_substep(self) -> None:
        h = self.substep
        tolerance = self.time_step.substep_tolerance
        if h is None:
            if tolerance:
                raise ValueError(f"Scene.time_step.substep_tolerance = {dict(tolerance)!r} "
                                 "needs multirate substeps, but Scene.substep = None")
            if self.time_step.sample_history:
                raise ValueError("Scene.time_step.sample_history = True needs multirate "
                                 "substeps, but Scene.substep = None")
            return
        if not (_finite(h) and 0 < h <= self.dt):
            raise ValueError(f"Scene.substep = {h!r}: must be None or a number in "
                             f"(0, dt = {self.dt!r}]")
        if self.end_time / h > MAX_STEPS:
            raise ValueError(f"Scene.substep = {h!r}: end_time = {self.end_time!r} would need "
                             f"{self.end_time / h:.3g} substeps, more than {MAX_STEPS:.0e}")
        groups = self.resolved_groups()
        static = [cls.name for cls in field_classes() if not cls.transient]
        if len(groups) < 2 or set(static) & set(groups[0]):
            raise ValueError(f"Scene.substep = {h!r} needs a first group without the "
                             f"quasi-static fields {static} followed by other groups; "
                             f"Scene.groups gives {[list(g) for g in groups]}")
        top = self.time_step.substep_max
        if top is not None and not h <= top <= self.dt:
            raise ValueError(f"Scene.time_step.substep_max = {top!r}: must lie in "
                             f"[Scene.substep = {h!r}, dt = {self.dt!r}]")
        first = {sym for cls in field_classes() if cls.name in groups[0] for sym in cls.symbols}
        outside = sorted(set(tolerance) - first)
        if outside:
            raise ValueError(f"Scene.time_step.substep_tolerance = {dict(tolerance)!r}: "
                             f"{outside} not solved by the substepped group {list(groups[0])} "
                             f"(its symbols: {sorted(first)})")

    def _validate_mesh(self) -> None:
        mesh = self.mesh
        if mesh is None or not all(hasattr(mesh, a) for a in ("ne", "dim", "GetBoundaries")):
            raise ValueError(f"Scene.mesh = {mesh!r}: must be an ngsolve.Mesh")
        from .parallel import gsum
        if gsum(mesh, mesh.ne) == 0:  # (MPI: rank 0 of a distributed mesh holds none)
            raise ValueError("Scene.mesh has no elements")
        if mesh.dim not in (2, 3):
            raise ValueError(f"Scene.mesh.dim = {mesh.dim}: must be 2 or 3")
        _check_orientation(mesh)

    def _region_vertices(self, regex):
        return sorted({v.nr for el in self.mesh.Boundaries(regex).Elements()
                       for v in el.vertices})

    def _check_value(self, label: str, value, regex: str, kind: str) -> None:
        """A boundary value: a number, a scalar CF or f(t) returning one; temperatures > 0."""
        shown = value
        if callable(value) and not _is_cf(value):
            try:
                value = value(0.0)
            except Exception as err:  # noqa: BLE001 - the user's function: report it
                raise ValueError(f"{label} = {shown!r}: must be a number, a scalar "
                                 f"CoefficientFunction or f(t) returning one; f(0.0) raised "
                                 f"{type(err).__name__}: {err}") from err
        if _real(value):
            values = np.array([float(value)]) if _finite(value) else np.array([np.nan])
        elif _is_cf(value) and getattr(value, "dim", 1) == 1:
            values = _sample(value, self.mesh, self._region_vertices(regex))
        else:
            values = None
        what = {"temperature": "a temperature > 0 [K]", "heat flux": "a finite heat flux "
                "[W/m^2]"}.get(kind, "a finite displacement [m]")
        if values is None:
            raise ValueError(f"{label} = {shown!r}: must be a number, a scalar "
                             f"CoefficientFunction or f(t) returning one ({what})")
        bad = values[~np.isfinite(values) | ((values <= 0) if kind == "temperature" else False)]
        if bad.size:
            at = "" if value is shown else " at t = 0"
            raise ValueError(f"{label} = {shown!r} takes the value {float(bad[0])!r}{at}: "
                             f"must be {what}")

    def _validate_boundaries(self, physics) -> None:
        names = set(self.mesh.GetBoundaries()) - {""}
        if not isinstance(self.temperature, Mapping):
            raise ValueError(f"Scene.temperature = {self.temperature!r}: must be a dict "
                             "{boundary regex: temperature}")
        for label, entries in (("displacement", self.displacement), ("pins", self.pins)):
            if not _is_list(entries):
                raise ValueError(f"Scene.{label} = {entries!r}: must be a list of "
                                 f"{'DisplacementBC' if label == 'displacement' else 'Pin'}")
        for i, bc in enumerate(self.displacement):
            if not isinstance(bc, DisplacementBC):
                raise ValueError(f"Scene.displacement[{i}] = {bc!r}: must be a DisplacementBC")
        for i, pin in enumerate(self.pins):
            if not isinstance(pin, Pin):
                raise ValueError(f"Scene.pins[{i}] = {pin!r}: must be a Pin")
        for label in ("convection", "heat_flux"):
            if not isinstance(getattr(self, label), Mapping):
                raise ValueError(f"Scene.{label} = {getattr(self, label)!r}: must be a dict "
                                 f"{{boundary regex: "
                                 f"{'Convection' if label == 'convection' else 'flux'}}}")
        checks = [(f"Scene.temperature[{r!r}]", r) for r in self.temperature]
        checks += [(f"Scene.{label}[{r!r}]", r) for label in ("convection", "heat_flux")
                   for r in getattr(self, label)]
        checks += [(f"Scene.displacement[{i}].region", bc.region)
                   for i, bc in enumerate(self.displacement)]
        for label, regex in checks:
            if not isinstance(regex, str):
                raise ValueError(f"{label} = {regex!r}: must be a boundary name or regex; the "
                                 f"mesh has {sorted(names)}")
            try:
                matched = any(re.fullmatch(regex, n) for n in names)
            except re.error as err:
                raise ValueError(f"{label} = {regex!r} is not a valid regex ({err}); the mesh "
                                 f"has {sorted(names)}") from err
            if not matched:
                raise ValueError(f"{label} = {regex!r} matches no boundary of the mesh; "
                                 f"it has {sorted(names)}")
        if self.temperature and "thermal" not in physics:
            raise ValueError(f"Scene.temperature is given but 'thermal' is not in "
                             f"Scene.physics = {list(physics)}")
        if self.displacement and "mechanics" not in physics:
            raise ValueError(f"Scene.displacement is given but 'mechanics' is not in "
                             f"Scene.physics = {list(physics)}")
        if self.pins and "mechanics" not in physics:
            raise ValueError(f"Scene.pins are given but 'mechanics' is not in "
                             f"Scene.physics = {list(physics)}")
        dim = self.mesh.dim
        for i, bc in enumerate(self.displacement):
            if not _integer(bc.component) or bc.component not in range(dim):
                raise ValueError(f"Scene.displacement[{i}].component = {bc.component!r}: "
                                 f"must be an int in 0..{dim - 1}")
        for i, pin in enumerate(self.pins):
            point_ok = _is_list(pin.point) and len(pin.point) == dim and all(
                _finite(c) for c in pin.point)
            comps_ok = _is_list(pin.components) and len(pin.components) > 0 and all(
                _integer(c) and c in range(dim) for c in pin.components)
            if not (point_ok and comps_ok):
                raise ValueError(f"Scene.pins[{i}] = {pin!r}: point needs {dim} finite "
                                 f"coordinates and components a non-empty list of ints in "
                                 f"0..{dim - 1}")
        for regex, value in self.temperature.items():
            self._check_value(f"Scene.temperature[{regex!r}]", value, regex, "temperature")
        self._validate_heat_exchange(physics, names)
        for i, bc in enumerate(self.displacement):
            self._check_value(f"Scene.displacement[{i}].value", bc.value, bc.region,
                              "displacement")

    def _validate_heat_exchange(self, physics, names) -> None:
        """``convection`` and ``heat_flux`` (dicts on existing boundaries, checked with the
        other regions): no boundary with a prescribed temperature or two of them; h >= 0,
        T_bath a temperature, fluxes finite."""
        taken = {n for r in self.temperature for n in names if re.fullmatch(r, n)}
        for label in ("convection", "heat_flux"):
            entries = getattr(self, label)
            if entries and "thermal" not in physics:
                raise ValueError(f"Scene.{label} is given but 'thermal' is not in "
                                 f"Scene.physics = {list(physics)}")
            for regex, value in entries.items():
                entry = f"Scene.{label}[{regex!r}]"
                hits = {n for n in names if re.fullmatch(regex, n)}
                if hits & taken:
                    raise ValueError(f"{entry}: boundary {sorted(hits & taken)} already has a "
                                     "thermal condition (Scene.temperature or "
                                     "Scene.convection); a boundary takes one")
                if label == "heat_flux":
                    self._check_value(entry, value, regex, "heat flux")
                    continue
                if not isinstance(value, Convection):
                    raise ValueError(f"{entry} = {value!r}: must be a Convection(h, T_bath)")
                if not (_finite(value.h) and value.h >= 0):
                    raise ValueError(f"{entry}.h = {value.h!r}: must be a finite number >= 0 "
                                     "(heat-transfer coefficient, W/(m^2 K))")
                self._check_value(f"{entry}.T_bath", value.T_bath, regex, "temperature")
            taken |= {n for r in entries for n in names if re.fullmatch(r, n)}

    def _validate_initial(self, physics) -> None:
        allowed = {s: cls.name for cls in field_classes() for s in cls.initial_range}
        ranges = {s: r for cls in field_classes() for s, r in cls.initial_range.items()}
        if not isinstance(self.initial, Mapping):
            raise ValueError(f"Scene.initial = {self.initial!r}: must be a dict with keys "
                             f"from {sorted(allowed)}")
        for key, value in self.initial.items():
            if not isinstance(key, str) or key not in allowed:
                raise ValueError(f"Scene.initial[{key!r}]: unknown; allowed {sorted(allowed)}")
            if allowed[key] not in physics:
                raise ValueError(f"Scene.initial[{key!r}] given but {allowed[key]!r} is "
                                 f"inactive (not in Scene.physics = {list(physics)})")
            lo, hi = ranges[key]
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
        if self.groups is not None:
            out = [[f for f in g if f in physics] for g in self.groups]
        else:
            out = [[f for f in g if f in physics] for g in PAPER_GROUPS]
            grouped = {f for g in PAPER_GROUPS for f in g}
            out += [[f] for f in physics if f not in grouped]
        return [g for g in out if g]


def _sample(value, mesh, vertices=None):
    """Values of a number or scalar CF at the mesh vertices (all, or the listed vertex
    numbers); None if it is neither."""
    if isinstance(value, (bool, np.bool_)):
        return None
    if _real(value):
        return np.array([float(value)]) if _finite(value) else np.array([np.nan])
    if not _is_cf(value):
        return None
    try:
        if getattr(value, "dim", 1) != 1:
            return None
        from .parallel import vertex_points
        pts = vertex_points(mesh)
        if vertices is not None:
            pts = pts[np.asarray(vertices, dtype=int)]
        if pts.shape[0] == 0:  # (MPI: a rank without vertices)
            return np.zeros(0)
        coords = [np.ascontiguousarray(pts[:, k]) for k in range(mesh.dim)]
        return np.asarray(value(mesh(*coords)), dtype=float).ravel()
    except Exception:  # not evaluable on this mesh
        return None


def _check_orientation(mesh) -> None:
    """Refuse degenerate elements and meshes whose elements do not all have the same
    orientation (det of the element Jacobian): an element oriented against all the others
    is inverted (folded over its neighbours) or has an inconsistent node order. A mesh
    whose elements are *all* negatively oriented is accepted (NGSolve integrates with
    |det J|; its results equal those of the reoriented mesh)."""
    from ngsolve import Det, Integrate, specialcf

    signed = Integrate(Det(specialcf.JacobianMatrix(mesh.dim)), mesh, element_wise=True)
    det = np.asarray(signed.NumPy() if hasattr(signed, "NumPy") else signed, dtype=float)
    from .parallel import gmax
    if not np.all(np.isfinite(det)):
        raise ValueError("Scene.mesh has elements with non-finite vertex coordinates")
    # MPI: the elements of this rank (none on rank 0), scaled by the global largest
    scale = gmax(mesh, float(np.max(np.abs(det), initial=0.0)))
    degenerate = np.flatnonzero(np.abs(det) <= 1e-12 * scale)
    if degenerate.size:
        raise ValueError(f"Scene.mesh has {degenerate.size} degenerate element(s) (zero "
                         f"area/volume), e.g. element {int(degenerate[0])}")
    negative = np.flatnonzero(det < 0)
    if 0 < negative.size < det.size:
        minority = negative if negative.size <= det.size / 2 else np.flatnonzero(det > 0)
        raise ValueError(f"Scene.mesh has {minority.size} inverted element(s) of {det.size} "
                         f"(orientation, the sign of det J, opposite to the others), e.g. "
                         f"element {int(minority[0])}: the mesh is folded or its element node "
                         "order is inconsistent; fix it in the mesh generator")
