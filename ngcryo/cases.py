"""The paper's four representative cases (§5) as scenes.

Each ``caseN(...)`` returns a :class:`Case`: the :class:`~ngcryo.scene.Scene`, the paper's
line for the profiles, its instants and (Case III) its probe point. Parameters follow the
Table "Parameters for Representative Cases" unless the case overrides them; any material
parameter can be changed with ``overrides`` (e.g. ``case1(G_c=1.0)``). Time-dependent
boundary temperatures are plain callables or :class:`PiecewiseLinear` tables.

Choices the paper leaves open (also in docs/modelling-choices.md):

* Traction-free bodies (Cases I, III) are held against rigid motion by two pins that do not
  constrain the deformation: the centre (or, for the annulus, the middle of the left wall)
  fully, and a second point on the same horizontal line in X_2 only.
* Case II: the top displacement u_2 = 0.02 L_R is applied from the first step on (the paper
  does not ramp it); X_1 is pinned at the middle of the bottom edge.
* Case III: the initial frozen layer of eq. (ic_c) lies along every boundary, outer and
  inner, with d(X) the distance to the nearest boundary.
* Case IV: the strip of eq. (ic_c) uses the distance to the kidney outline, computed at the
  mesh vertices from a fine polygon of the outline (``ngcryo.seed.boundary_distance``).
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from ngsolve import IfPos, x, y

from .geometry import (kidney_curve, kidney_mesh, refine_uniformly, square_annulus_mesh,
                       square_mesh)
from .parameters import representative_cases
from .scene import PHYSICS, DisplacementBC, Pin, Scene, TimeStepOptions, _finite
from .seed import boundary_distance, seed_phi
from .simulation import CHANGE_CONTROL_FLOOR
from .solvers.newton import NewtonOptions
from .solvers.staggered import StaggeredOptions

__all__ = ["CASES", "CASE_MATERIAL", "DEFAULTS", "L_R", "REGISTRY", "T_COLD", "WHOLE_SQUARE",
           "Case", "CaseDefaults", "CaseSpec", "PiecewiseLinear", "case1", "case2", "case3",
           "case4", "initial_phi", "register_case", "with_time_resolution"]

L_R = 10e-3  #: reference length of the representative cases [m]
T_COLD = 193.0  #: boundary temperature of Cases I, II, IV [K] (-80 C)


@dataclass(frozen=True)
class PiecewiseLinear:
    """f(t) interpolating the table (times [s], values), constant outside it."""

    times: Sequence[float]
    values: Sequence[float]

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float)
        if t.ndim != 1 or t.size != len(self.values) or t.size < 1 or np.any(np.diff(t) < 0):
            raise ValueError(f"PiecewiseLinear.times = {list(self.times)!r}: must be a "
                             "non-decreasing list as long as values")

    def __call__(self, t: float) -> float:
        return float(np.interp(t, self.times, self.values))

    @property
    def kinks(self) -> tuple[float, ...]:
        return tuple(float(t) for t in self.times)


@dataclass
class Case:
    """A representative case: scene plus where and when the paper shows its fields."""

    name: str
    scene: Scene
    line: tuple[tuple[float, float], tuple[float, float]]
    instants: tuple[float, ...]
    t_R: float
    probe: tuple[float, float] | None = None
    description: str = ""
    extra: dict = field(default_factory=dict)


def _min(a, b):
    return IfPos(a - b, b, a)


def initial_phi(distance, L: float = L_R):
    """phi_i = 1/2 [1 + tanh(gamma (d(X) - delta))], gamma = 80/L_R, delta = 0.02 L_R.

    The paper's initial phase field of the representative cases (§5); for any mesh and
    named boundaries see :func:`ngcryo.seed.seed_layer`.
    """
    return seed_phi(distance, 0.02 * L, 80.0 / L)


@dataclass(frozen=True)
class CaseDefaults:
    """The time-integration and solver recipe of the representative cases, in one object.

    Every case builds its scene from these (:data:`DEFAULTS`); ``dataclasses.replace``
    gives a variant, ``to_dict()`` the JSON record (a study's run hash includes it, so a
    change of defaults is a new run). Why each value is what it is, with the measurement
    behind it, is in docs/modelling-choices.md under the item named here.

    Attributes:
        substep: largest (T, phi) substep [s] ("The (T, φ) substep cap of BDF2").
        substep_tolerance: local-error tolerance of a (T, phi) substep longer than
            ``substep``, T in K and phi dimensionless ("Longer (T, φ) substeps once the
            front has passed").
        damage_increment: wanted largest nodal change of d per mechanics/damage step, the
            quasi-static blocks' step control ("Multirate time stepping").
        front_increment: wanted largest nodal change of phi over one mechanics/damage
            step, so that those steps follow the front's passage (None: no such limit;
            "The front's passage limits the mechanics step").
        substep_scheme: time discretization of the (T, phi) substeps ("BDF2 substeps and
            history sampling").
        sample_history: psi_0 sampled at every substep end for the damage history (same
            item).
        first_step_fraction: the first mechanics/damage step as a fraction of dt, the step
            control's floor ``ngcryo.simulation.CHANGE_CONTROL_FLOOR`` ("The first step
            matters").
        predictor_order: order of the extrapolation that gives a (T, phi) substep its
            initial guess.
        newton: Newton options of the (T, phi) and damage blocks ("Newton tolerance of the
            cases").
        mechanics_newton: the mechanics block's: a monotone line search with more
            iterations, a first full step allowed to raise the residual, fresh steps judged
            by Deuflhard's natural monotonicity test ("Nonlinear solvers"; "Case IV: damage
            under confined compression").
        staggered: the staggered loop: the paper's rel_tol on the change of (u, p, d) or on
            the estimated distance to the fixed point; a step of a crack running unstably
            is accepted after ``max_its`` passes ("Staggered loop of the cases").
        groups: the staggered grouping: (T, phi) together, then mechanics, then damage.
    """

    substep: float = 0.04
    substep_tolerance: dict = field(default_factory=lambda: {"T": 0.005, "phi": 2e-4})
    damage_increment: float = 0.005
    front_increment: float | None = 0.2
    substep_scheme: str = "bdf2"
    sample_history: bool = True
    first_step_fraction: float = CHANGE_CONTROL_FLOOR
    predictor_order: int = 2
    newton: NewtonOptions = NewtonOptions(rtol=1e-4, xtol=1e-4)
    mechanics_newton: NewtonOptions = NewtonOptions(rtol=1e-4, xtol=1e-4, max_growth=1.0,
                                                    max_its=50, first_step_growth=10.0,
                                                    monotonicity="correction")
    staggered: StaggeredOptions = StaggeredOptions(max_its=50, rel_tol=1e-4,
                                                   accept_on_max=True,
                                                   contraction_estimate=True)
    groups: tuple = (("thermal", "freezing"), ("mechanics",), ("damage",))

    def time_step(self) -> TimeStepOptions:
        """The step control of the cases (``Scene.time_step``)."""
        targets = {"d": self.damage_increment}
        if self.front_increment is not None:
            targets["phi"] = self.front_increment
        return TimeStepOptions(target_change=targets,
                               substep_tolerance=dict(self.substep_tolerance),
                               substep_scheme=self.substep_scheme,
                               sample_history=self.sample_history,
                               predictor_order=self.predictor_order,
                               first_step_fraction=self.first_step_fraction)

    def to_dict(self) -> dict:
        """Plain JSON-serializable values (options objects as dicts of their fields)."""
        def plain(v):
            if dataclasses.is_dataclass(v):
                return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
            if isinstance(v, dict):
                return {str(k): plain(w) for k, w in v.items()}
            if isinstance(v, (tuple, list)):
                return [plain(w) for w in v]
            return v
        return plain(self)


#: the defaults every representative case uses
DEFAULTS = CaseDefaults()
# the same values under their former module names
THERMAL_SUBSTEP = DEFAULTS.substep
SUBSTEP_TOLERANCE = DEFAULTS.substep_tolerance
DAMAGE_INCREMENT = DEFAULTS.damage_increment
FRONT_INCREMENT = DEFAULTS.front_increment
SUBSTEP_SCHEME = DEFAULTS.substep_scheme
SAMPLE_HISTORY = DEFAULTS.sample_history
FIRST_STEP_FRACTION = DEFAULTS.first_step_fraction
PREDICTOR_ORDER = DEFAULTS.predictor_order
CASE_NEWTON = DEFAULTS.newton
CASE_MECHANICS_NEWTON = DEFAULTS.mechanics_newton
CASE_STAGGERED = DEFAULTS.staggered
CASE_GROUPS = DEFAULTS.groups


#: the material parameters a case sets differently from the Table of the representative cases
#: (``ngcryo.parameters.representative_cases``); a builder's ``overrides`` come on top
CASE_MATERIAL: dict[str, dict] = {
    "case1": {}, "case2": {}, "case3": {"beta": 8e-3},
    "case4": {"G_c": 1.0, "mu": 1e3, "beta": 8e-3, "compression": "intact"},
}


def _base_scene(mesh, material, end_time, dt, default_dt, defaults: CaseDefaults = DEFAULTS,
                **kw) -> Scene:
    """Scene of a representative case with the multirate step control of ``defaults``:
    (T, phi) substeps of at most ``defaults.substep``, longer only where their estimated
    time error is below ``defaults.substep_tolerance``; mechanics and damage steps of at
    most ``dt`` (default ``default_dt``, never beyond the end time) sized so that d changes
    by about ``defaults.damage_increment`` per step."""
    instants = kw.pop("output_times")
    if dt is None:  # the case's default largest step, at most the whole (short) run
        dt = min(default_dt, end_time)
    return Scene(mesh=mesh, material=material, physics=PHYSICS, end_time=end_time, dt=dt,
                 output_times=tuple(t for t in instants if t <= end_time),
                 groups=defaults.groups, substep=min(defaults.substep, dt),
                 newton=defaults.newton,
                 newton_by_field={"mechanics": defaults.mechanics_newton},
                 staggered=defaults.staggered, time_step=defaults.time_step(), **kw)


def with_time_resolution(case: Case, substep: float | None = None,
                         damage_increment: float | None = None,
                         front_increment: float | None = None) -> Case:
    """``case`` with another time resolution of the cases' step control (in place; returned).

    ``substep``: largest (T, phi) substep [s] (default ``DEFAULTS.substep``), in (0, dt];
    ``damage_increment``: wanted largest nodal change of d per mechanics/damage step
    (default ``DEFAULTS.damage_increment``), in (0, 1]; ``front_increment``: wanted largest
    nodal change of phi over one mechanics/damage step (default
    ``DEFAULTS.front_increment``), in (0, 1]. None keeps the case's value. The front
    increment decides the time error of the damage (docs/accuracy.md, "Time convergence"):
    between mechanics steps the history sees the displacement only linearly in time, so a
    step longer than the front's passage over a node misses part of psi_0's peak.
    """
    scene = case.scene
    if substep is not None:
        if not (_finite(substep) and 0 < substep <= scene.dt):
            raise ValueError(f"{case.name}: substep = {substep!r}: must be a number of seconds "
                             f"in (0, dt = {scene.dt!r}]")
        scene = dataclasses.replace(scene, substep=float(substep))
    for symbol, label, value in (("d", "damage_increment", damage_increment),
                                 ("phi", "front_increment", front_increment)):
        if value is None:
            continue
        if not (_finite(value) and 0 < value <= 1):
            raise ValueError(f"{case.name}: {label} = {value!r}: must be a number in (0, 1] "
                             f"(largest change of {symbol} per mechanics/damage step)")
        targets = {**scene.time_step.target_change, symbol: float(value)}
        scene = dataclasses.replace(scene, time_step=dataclasses.replace(
            scene.time_step, target_change=targets))
    case.scene = scene
    return case


def _square_case(name, n, dt, end_time, overrides, displacement=(), pins=(),
                 boundary_temperature=None, refine=0, grading=0.0, quarter=False,
                 quarter_displacement=()) -> Case:
    """A square case; ``quarter``: its lower-left quarter, held by ``quarter_displacement``
    (the symmetry conditions on the cuts x = L_R/2 ("right") and y = L_R/2 ("top")) in
    place of ``displacement`` and ``pins``."""
    material = representative_cases(**overrides)
    t_R = material.thermal.reference_time(L_R)
    mesh = refine_uniformly(square_mesh(L_R, n=n, grading=grading, quarter=quarter), refine)
    dist = _min(_min(x, L_R - x), _min(y, L_R - y))
    end = end_time if end_time is not None else 34.2
    instants = (0.0, 0.1 * t_R, 0.2 * t_R)
    cold = "left|bottom" if quarter else "left|right|top|bottom"
    line_end = L_R / 2 if quarter else L_R
    if quarter:  # symmetry on the cuts: no flux (natural for T, phi, d); the cuts' normal
        # displacement conditions hold the body, so no pins
        displacement, pins = quarter_displacement, ()
    scene = _base_scene(mesh, material, end, dt,
                        temperature={cold: T_COLD if boundary_temperature
                                     is None else boundary_temperature},
                        initial={"T": material.thermal.T_m, "phi": initial_phi(dist)},
                        displacement=displacement, pins=pins, output_times=instants, name=name,
                        default_dt=0.25)
    return Case(name, scene, ((0.0, L_R / 2), (line_end, L_R / 2)), instants, t_R)


#: the options of case1 / case2 for the whole square on uniform cells (the benchmarks that
#: measure cost against cells per side use it)
WHOLE_SQUARE = {"grading": 0.0, "quarter": False}


def case1(n: int = 128, dt: float | None = None, end_time: float | None = None,
          boundary_temperature=None, refine: int = 0, grading: float = 1.5,
          quarter: bool = True, **overrides) -> Case:
    """Case I (§5.1): unconstrained freezing of the L_R square; paper mesh n = 200.

    The defaults, the symmetric quarter of the 128 x 128 mesh graded towards the edges
    (beta = 1.5), give max d 2 % below the converged reference at the cost of a 64 x 64
    uniform square (docs/accuracy.md, "The error of each default"); the whole uniform
    32 x 32 square (``n=32, grading=0, quarter=False``) is 22 % low.

    ``refine``: split every cell that many times (h / 2^refine; every case builder takes it,
    see :func:`ngcryo.geometry.refine_uniformly`; the step controls are scaled with it by
    :func:`ngcryo.case_runner.make_case`). ``grading``: cells graded towards the edges,
    where the frozen layer and the damage are (``ngcryo.geometry.square_mesh``).

    ``boundary_temperature`` [K] replaces the paper's constant T = 193 K on the whole
    boundary: a number or a callable of time, e.g. a linear cooling ramp 273 K -> 193 K at
    10 K/s, ``PiecewiseLinear((0.0, 8.0), (273.0, 193.0))``; None keeps 193 K.

    ``quarter``: the case is symmetric about both mid-lines, so run only the lower-left
    quarter of the n x n mesh (n even), with u_1 = 0 on x = L_R/2, u_2 = 0 on y = L_R/2 and
    no heat flux there: the same cells and the same answer there at a quarter of the cost
    (``tests/test_quarter_symmetry.py``); the profile line is the half from x = 0 to L_R/2.
    """
    pins = (Pin((L_R / 2, L_R / 2), (0, 1)), Pin((L_R, L_R / 2), (1,)))
    symmetry = (DisplacementBC("right", 0, 0.0), DisplacementBC("top", 1, 0.0))
    c = _square_case("case1", n, dt, end_time, overrides, pins=pins,
                     boundary_temperature=boundary_temperature, refine=refine,
                     grading=grading, quarter=bool(quarter), quarter_displacement=symmetry)
    c.description = "unconstrained freezing of a square sample"
    return c


def case2(n: int = 128, dt: float | None = None, end_time: float | None = None,
          boundary_temperature=None, refine: int = 0, grading: float = 1.5,
          quarter: bool = True, **overrides) -> Case:
    """Case II (§5.2): as Case I with u_2 = 0 bottom and u_2 = 0.02 L_R top;
    ``boundary_temperature``, ``grading`` and ``refine`` as in :func:`case1`. The defaults,
    the symmetric quarter of the 128 x 128 graded mesh, give max d within 0.1 % and Gamma
    about 4 % below the converged reference (docs/accuracy.md).

    ``quarter``: the lower-left quarter. The case is symmetric about x = L_R/2, and about
    y = L_R/2 up to a rigid translation: mirroring the deformation about the mid-line and
    shifting it by 0.02 L_R maps u_2 to 0.02 L_R - u_2 and the boundary conditions onto
    themselves, so u_2 = 0.01 L_R on the cut y = L_R/2 and u_1 = 0 on x = L_R/2
    (``tests/test_quarter_symmetry.py``).
    """
    disp = (DisplacementBC("bottom", 1, 0.0), DisplacementBC("top", 1, 0.02 * L_R))
    symmetry = (DisplacementBC("bottom", 1, 0.0), DisplacementBC("right", 0, 0.0),
                DisplacementBC("top", 1, 0.01 * L_R))
    c = _square_case("case2", n, dt, end_time, overrides, displacement=disp,
                     pins=(Pin((L_R / 2, 0.0), (0,)),),
                     boundary_temperature=boundary_temperature, refine=refine,
                     grading=grading, quarter=bool(quarter), quarter_displacement=symmetry)
    c.description = "constrained freezing of a square sample"
    return c


def freeze_thaw_protocol(T_m: float, period: float):
    """Outer and inner boundary temperatures of Case III's freeze-thaw cycle (paper §5.3)."""
    P = period
    outer = PiecewiseLinear((0, P / 4, P / 2, P), (T_m, 0.7 * T_m, T_m, T_m))
    inner = PiecewiseLinear((0, P / 2, 3 * P / 4, P), (T_m, T_m, 1.2 * T_m, 1.2 * T_m))
    return outer, inner


def case3(maxh: float = L_R / 160, dt: float | None = None, end_time: float | None = None,
          period: float = 8.55, refine: int = 0, quarter: bool = True, **overrides) -> Case:
    """Case III (§5.3): square annulus under the freeze--thaw protocol, beta = 8e-3 J/m.

    The defaults, the quarter at maxh = L_R/160 with the cases' front increment, give max d
    about 4 % below the limit in space and Gamma within 0.1 % of it (docs/accuracy.md, "The
    error of each default"); the quarter at maxh = L_R/80 is 9 % low in max d.

    ``quarter``: the case is symmetric about both axes, so run only the part in the first
    quadrant, with u_1 = 0 on the cut x = 0 and u_2 = 0 on y = 0 in place of the pins; the
    probe is the mirrored point (0.375 L_R, 0) and the profile line the wall's part of the
    x axis. The mesh of the quarter is its own (Netgen), not the full mesh's quarter.
    """
    overrides = {**CASE_MATERIAL["case3"], **overrides}
    material = representative_cases(**overrides)
    t_R = material.thermal.reference_time(L_R)
    inner_side = L_R / 2
    mesh = refine_uniformly(square_annulus_mesh(L_R, inner_side=inner_side, maxh=maxh,
                                                quarter=bool(quarter)), refine)
    box = IfPos(IfPos(x, x, -x) - IfPos(y, y, -y), IfPos(x, x, -x), IfPos(y, y, -y))
    dist = _min(L_R / 2 - box, box - inner_side / 2)
    outer, inner = freeze_thaw_protocol(material.thermal.T_m, period)
    end = end_time if end_time is not None else period
    instants = tuple(k * period / 4 for k in range(5))  # tau_A .. tau_E
    if quarter:
        pins, line, probe = (), ((inner_side / 2, 0.0), (L_R / 2, 0.0)), (0.375 * L_R, 0.0)
        displacement = (DisplacementBC("cut_x", 0, 0.0), DisplacementBC("cut_y", 1, 0.0))
    else:
        pins = (Pin((-0.375 * L_R, 0.0), (0, 1)), Pin((0.375 * L_R, 0.0), (1,)))
        line, probe, displacement = ((-L_R / 2, 0.0), (L_R / 2, 0.0)), (-0.375 * L_R, 0.0), ()
    scene = _base_scene(mesh, material, end, dt,
                        temperature={"outer": outer, "inner": inner}, default_dt=0.25,
                        initial={"T": material.thermal.T_m, "phi": initial_phi(dist)},
                        pins=pins, displacement=displacement, output_times=instants,
                        name="case3")
    return Case("case3", scene, line, instants, t_R,
                probe=probe, description="freeze-thaw of a square annulus",
                extra={"protocol": {"outer": outer, "inner": inner}})


def _kidney_outline(side: float):
    """A fine polygon (4001 points) of the analytic kidney outline (``kidney_curve``)."""
    t = np.linspace(0.0, 2 * np.pi, 4001)
    return np.array(kidney_curve(side, t)).reshape(2, -1).T


def case4(maxh: float = L_R / 40, dt: float | None = None, end_time: float | None = None,
          refine: int = 0, **overrides) -> Case:
    """Case IV (§5.4): kidney-like shape, T = 193 K and u = 0 on the whole boundary;
    G_c = 1 N/m, mu = 1 kPa (K = 1 MPa), beta = 8e-3 J/m, end tau = 0.00712 (~1.22 s).

    Damage keeps the volumetric stiffness of compressed points (``compression="intact"``,
    see DamageParameters; damage is still driven by the full psi_0). With the paper's
    ``compression="degraded"`` the confined, all-compressed sample forms compaction bands
    in which the damaged material is crushed towards zero volume (J^e -> 0, unstable at
    fixed load): the run stops at t = 0.35 s (maxh L_R/40) or 0.39 s (L_R/80) with
    inverted elements or a stalled mechanics Newton (docs/modelling-choices.md, "Case
    IV"). ``case4(compression="degraded")`` runs the paper's model.
    """
    overrides = {**CASE_MATERIAL["case4"], **overrides}
    material = representative_cases(**overrides)
    t_R = material.thermal.reference_time(L_R)
    mesh = refine_uniformly(kidney_mesh(L_R, maxh=maxh), refine, curve_order=2)
    dist = boundary_distance(mesh, outline=_kidney_outline(L_R))
    end = end_time if end_time is not None else 0.00712 * t_R
    instants = (0.0, 0.00356 * t_R, 0.00712 * t_R)
    disp = (DisplacementBC("outer", 0, 0.0), DisplacementBC("outer", 1, 0.0))
    scene = _base_scene(mesh, material, end, dt,
                        temperature={"outer": T_COLD}, default_dt=0.05,
                        initial={"T": material.thermal.T_m, "phi": initial_phi(dist)},
                        displacement=disp, output_times=instants, name="case4")
    seed = {"boundaries": ".*", "thickness": 0.02 * L_R, "steepness": 80.0 / L_R,
            "outline": _kidney_outline(L_R)}  # initial_phi(dist), for parallel.distribute_case
    return Case("case4", scene, ((-L_R / 2 * 0.999, 0.0), (L_R / 2 * 0.999, 0.0)), instants,
                t_R, description="fixed kidney-like shape", extra={"seed": seed})


# -- the registry ------------------------------------------------------------------------------
@dataclass(frozen=True)
class CaseSpec:
    """A registered case: its builder and what the CLI and the study need to know of it.

    Attributes:
        name: ``case1`` ...; the CLI's and the study's case name.
        build: the builder, ``build(**options) -> Case``.
        size_parameter: the builder's mesh-size keyword: ``"n"`` (cells per side, an int)
            or ``"maxh"`` (element size [m]); ``--mesh-size`` and a study's ``mesh_size``
            set it.
        description: one line for ``ngcryo list``.
    """

    name: str
    build: Callable[..., Case]
    size_parameter: str
    description: str = ""

    def accepts(self, option: str) -> bool:
        """Whether the builder takes the keyword ``option`` (e.g. ``grading``)."""
        return option in inspect.signature(self.build).parameters

    def defaults(self) -> dict:
        """The builder's defaults of the run options: ``mesh_size``, ``dt``, ``end_time``
        and ``period`` where it has one (None: decided by the case)."""
        sig = inspect.signature(self.build).parameters
        out = {"mesh_size": sig[self.size_parameter].default, "dt": sig["dt"].default,
               "end_time": sig["end_time"].default}
        if "period" in sig:
            out["period"] = sig["period"].default
        return out

    def material(self, **overrides):
        """The case's resolved :class:`~ngcryo.parameters.Material` with ``overrides``
        (what the builder uses, without building the mesh)."""
        return representative_cases(**{**CASE_MATERIAL.get(self.name, {}), **overrides})

    @property
    def integer_size(self) -> bool:
        return self.size_parameter == "n"


#: name -> CaseSpec of every case the CLI (``ngcryo run``, ``list``) and a study accept
REGISTRY: dict[str, CaseSpec] = {}


def register_case(spec: CaseSpec) -> CaseSpec:
    """Add a case to :data:`REGISTRY` (and :data:`CASES`); ValueError for a taken name."""
    if spec.name in REGISTRY:
        raise ValueError(f"case {spec.name!r} is registered already")
    if spec.size_parameter not in ("n", "maxh"):
        raise ValueError(f"case {spec.name!r}: size_parameter = {spec.size_parameter!r}: "
                         "allowed 'n', 'maxh'")
    REGISTRY[spec.name] = spec
    CASES[spec.name] = spec.build
    return spec


#: name -> builder (the registry's builders)
CASES: dict[str, Callable[..., Case]] = {}
for _spec in (CaseSpec("case1", case1, "n", "unconstrained freezing of a square sample"),
              CaseSpec("case2", case2, "n", "constrained freezing of a square sample"),
              CaseSpec("case3", case3, "maxh", "freeze-thaw of a square annulus"),
              CaseSpec("case4", case4, "maxh", "fixed kidney-like shape")):
    register_case(_spec)
