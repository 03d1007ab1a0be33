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
  mesh vertices from a fine polygon of the outline.
"""

from __future__ import annotations

import dataclasses

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from ngsolve import H1, VERTEX, GridFunction, IfPos, NodeId, exp, x, y

from .geometry import (kidney_curve, kidney_mesh, refine_uniformly, square_annulus_mesh,
                       square_mesh)
from .parameters import representative_cases
from .scene import PHYSICS, DisplacementBC, Pin, Scene, TimeStepOptions, _finite
from .simulation import CHANGE_CONTROL_FLOOR
from .solvers.newton import NewtonOptions
from .solvers.staggered import StaggeredOptions

__all__ = ["Case", "PiecewiseLinear", "initial_phi", "case1", "case2", "case3", "case4",
           "with_time_resolution", "CASES", "T_COLD", "L_R"]

L_R = 10e-3  #: reference length of the representative cases [m]
T_COLD = 193.0  #: boundary temperature of Cases I, II, IV [K] (-80 C)
#: staggered grouping of the cases: (T, phi) together, then mechanics, then damage
CASE_GROUPS = (("thermal", "freezing"), ("mechanics",), ("damage",))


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


def _tanh(z):
    """Overflow-safe tanh from exp (NGSolve has no tanh coefficient function)."""
    return IfPos(z, (1 - exp(-2 * z)) / (1 + exp(-2 * z)), (exp(2 * z) - 1) / (exp(2 * z) + 1))


def _min(a, b):
    return IfPos(a - b, b, a)


def initial_phi(distance, L: float = L_R):
    """phi_i = 1/2 [1 + tanh(gamma (d(X) - delta))], gamma = 80/L_R, delta = 0.02 L_R.

    The paper's initial phase field of the representative cases (§5).
    """
    return 0.5 * (1.0 + _tanh((80.0 / L) * (distance - 0.02 * L)))


#: largest substep of the (T, phi) block [s], set by the front's time error: BDF2 at 0.04 s
#: is closer to its converged front than backward Euler is at
#: 0.02 s, in T, phi, d and P22 alike, with 40 % fewer substeps (Case I 24^2 to tau = 0.1:
#: d 0.25 % against 0.79 %, T 0.012 K against 0.020 K; benchmarks/RESULTS.md
#: "case1-substep-front"). Backward Euler's Newton fails above ~0.02 s (non-convex
#: incremental potential, kinetic time ~ 1e-2 s); a BDF2 substep h is a backward-Euler
#: solve of effective length 2 h / 3.
THERMAL_SUBSTEP = 0.04
#: local-error tolerance of a (T, phi) substep beyond THERMAL_SUBSTEP (K, -), calibrated
#: with backward Euler and 0.02 s substeps (the estimate is now BDF2's own, of the same
#: local error): while a front runs, the estimate at 0.02 s is above it (Case I 100^2, 2-20 s: T 0.01-0.13 K, phi
#: 8e-4-4e-3), so the substeps are those of THERMAL_SUBSTEP; once the sample is frozen
#: through (T 3e-5 K, phi 6e-10 at 0.02 s) they grow to ~0.12 s (Case I 24^2, whole run:
#: substeps 1,882 -> 1,288, max d equal to 1e-4 relative, T at the end 0.002 -> 0.084 K from the
#: 0.0025 s reference; benchmarks/RESULTS.md "case1-substep-full")
SUBSTEP_TOLERANCE = {"T": 0.005, "phi": 2e-4}
#: wanted largest nodal damage increment per step (step control of the quasi-static blocks)
DAMAGE_INCREMENT = 0.005
#: time discretization of the (T, phi) substeps, and psi_0 sampled at their ends for the
#: damage history: at 100^2 (Case I to t = 3 s) max d is then 0.1831 in 117 steps, within
#: 1.0 % of the time-converged 0.185, against 0.1669 (-9.8 %) in 106 steps with backward
#: Euler sampled at the step ends only (docs/modelling-choices.md, "Time-step error of max
#: d at fine meshes")
SUBSTEP_SCHEME = "bdf2"
SAMPLE_HISTORY = True
#: the first mechanics/damage step as a fraction of dt: the step control's floor for a step
#: that overshoots its damage increment (Simulation.steps), where the first step of every
#: case ended after 6 redone attempts (default sizes, Case III and Case II at the paper's
#: resolution: 77 and 168 s of the first step)
FIRST_STEP_FRACTION = CHANGE_CONTROL_FLOOR
#: initial guess of a (T, phi) substep: quadratic extrapolation of the three levels BDF2's
#: error control keeps (Case I 24^2 to 6 s: (T, phi) Newton iterations 773 -> 711, the same
#: substeps)
PREDICTOR_ORDER = 2
#: Newton tolerance of the cases: on the same steps, d and T differ from rtol = 1e-9 runs by
#: 5e-7 (relative) and 8e-6 K (Case I, 24^2, 1 s; benchmarks/RESULTS.md "case1-solver"),
#: four orders below the time-step error, for 40 % fewer (T, phi) and 26 % fewer
#: mechanics iterations than rtol = 1e-6 (with the substep predictor)
CASE_NEWTON = NewtonOptions(rtol=1e-4, xtol=1e-4)
#: mechanics: a monotone line search (no full step that raises the residual) and more
#: iterations -- a confined, damaged zone under compression (Case IV) makes the
#: non-monotone step of the (T, phi) block cycle, and converges monotonically in ~30
#: iterations (docs/modelling-choices.md, "Case IV") -- except the first full step of a
#: time step, which may raise the residual 10x: the eigenstrain increment first shows in
#: the pressure equation, and the step that balances it leaves a larger (but Newton-
#: convergent) force residual; refusing it halved that step and cost 2.2x the mechanics
#: iterations (Case I 200^2, 6 steps from t = 19.1 s: 56 -> 26, same max d to 1e-12).
#: Fresh steps are judged by Deuflhard's natural monotonicity test instead (affine
#: covariant, ``monotonicity="correction"``): the residual test cut Case IV's fresh steps
#: to 1/8 for ~10 iterations per step although the full step converges (Case IV L_R/40,
#: 60 steps: mechanics iterations 1,102 -> 344, factorizations 501 -> 122, max d equal to
#: 4e-9; Case I 24^2, 80 steps: every iterate the same; docs/modelling-choices.md,
#: "Nonlinear solvers")
CASE_MECHANICS_NEWTON = dataclasses.replace(CASE_NEWTON, max_growth=1.0, max_its=50,
                                            first_step_growth=10.0,
                                            monotonicity="correction")
#: staggered loop of the cases: the paper's rel_tol 1e-4 on the change of (u, p, d), or on
#: the estimated distance to the fixed point (``contraction_estimate``): the passes contract
#: ~100x each (changes ~1e-1, 1e-3, 2e-6 at 200^2), so the third pass only confirmed the
#: second (Case I 24^2 to 6 s: passes 472 -> 360, mechanics iterations 1,320 -> 1,128, wall
#: -7 %, max d -0.4 % from a one-step-shorter step sequence; docs/modelling-choices.md,
#: "Staggered loop of the cases"); a step where a crack runs unstably (Case IV) is accepted after 50
#: passes and counted in summary.json as ``unconverged_steps`` (as in the SENT validation)
CASE_STAGGERED = StaggeredOptions(max_its=50, rel_tol=1e-4, accept_on_max=True,
                                  contraction_estimate=True)


def _base_scene(mesh, material, end_time, dt, default_dt, **kw) -> Scene:
    """Scene of a representative case with the multirate step control of the cases:
    BDF2 (T, phi) substeps of ``THERMAL_SUBSTEP``, longer (up to the step) only where their
    estimated time error is below ``SUBSTEP_TOLERANCE``, mechanics and damage steps of at most
    ``dt`` (default ``default_dt``: 0.25 s, Case IV 0.05 s, never beyond the end time)
    sized so that d changes by about ``DAMAGE_INCREMENT`` per step, the damage history
    sampled at every substep end (``SUBSTEP_SCHEME``, ``SAMPLE_HISTORY``)."""
    instants = kw.pop("output_times")
    if dt is None:  # the case's default largest step, at most the whole (short) run
        dt = min(default_dt, end_time)
    return Scene(mesh=mesh, material=material, physics=PHYSICS, end_time=end_time, dt=dt,
                 output_times=tuple(t for t in instants if t <= end_time),
                 groups=CASE_GROUPS, substep=min(THERMAL_SUBSTEP, dt), newton=CASE_NEWTON,
                 newton_by_field={"mechanics": CASE_MECHANICS_NEWTON},
                 staggered=CASE_STAGGERED,
                 time_step=TimeStepOptions(target_change={"d": DAMAGE_INCREMENT},
                                           substep_tolerance=SUBSTEP_TOLERANCE,
                                           substep_scheme=SUBSTEP_SCHEME,
                                           sample_history=SAMPLE_HISTORY,
                                           predictor_order=PREDICTOR_ORDER,
                                           first_step_fraction=FIRST_STEP_FRACTION), **kw)


def with_time_resolution(case: Case, substep: float | None = None,
                         damage_increment: float | None = None) -> Case:
    """``case`` with another time resolution of the cases' step control (in place; returned).

    ``substep``: largest (T, phi) substep [s] (default ``THERMAL_SUBSTEP`` = 0.04 s), in
    (0, dt]; ``damage_increment``: wanted largest nodal change of d per mechanics/damage step
    (default ``DAMAGE_INCREMENT`` = 0.005), in (0, 1]. None keeps the case's value. At fine
    meshes the defaults leave max d several per cent below its time-converged value (Case I
    100^2: -9.8 %; substep 0.005 s: -4.5 %; docs/modelling-choices.md, "Time-step error of
    max d at fine meshes"); these are the two knobs that reduce that error.
    """
    scene = case.scene
    if substep is not None:
        if not (_finite(substep) and 0 < substep <= scene.dt):
            raise ValueError(f"{case.name}: substep = {substep!r}: must be a number of seconds "
                             f"in (0, dt = {scene.dt!r}]")
        scene = dataclasses.replace(scene, substep=float(substep))
    if damage_increment is not None:
        if not (_finite(damage_increment) and 0 < damage_increment <= 1):
            raise ValueError(f"{case.name}: damage_increment = {damage_increment!r}: must be "
                             "a number in (0, 1] (largest change of d per step)")
        targets = {**scene.time_step.target_change, "d": float(damage_increment)}
        scene = dataclasses.replace(scene, time_step=dataclasses.replace(
            scene.time_step, target_change=targets))
    case.scene = scene
    return case


def _square_case(name, n, dt, end_time, overrides, displacement=(), pins=(),
                 boundary_temperature=None, refine=0, grading=0.0) -> Case:
    material = representative_cases(**overrides)
    t_R = material.thermal.reference_time(L_R)
    mesh = refine_uniformly(square_mesh(L_R, n=n, grading=grading), refine)
    dist = _min(_min(x, L_R - x), _min(y, L_R - y))
    end = end_time if end_time is not None else 34.2
    instants = (0.0, 0.1 * t_R, 0.2 * t_R)
    scene = _base_scene(mesh, material, end, dt,
                        temperature={"left|right|top|bottom": T_COLD if boundary_temperature
                                     is None else boundary_temperature},
                        initial={"T": material.thermal.T_m, "phi": initial_phi(dist)},
                        displacement=displacement, pins=pins, output_times=instants, name=name,
                        default_dt=0.25)
    return Case(name, scene, ((0.0, L_R / 2), (L_R, L_R / 2)), instants, t_R)


def case1(n: int = 32, dt: float | None = None, end_time: float | None = None,
          boundary_temperature=None, refine: int = 0, grading: float = 0.0,
          **overrides) -> Case:
    """Case I (§5.1): unconstrained freezing of the L_R square; paper mesh n = 200.

    ``refine``: split every cell that many times (h / 2^refine; every case builder takes it,
    see :func:`ngcryo.geometry.refine_uniformly`; the step controls are scaled with it by
    :func:`ngcryo.case_runner.make_case`). ``grading``: cells graded towards the edges,
    where the frozen layer and the damage are (``ngcryo.geometry.square_mesh``).

    ``boundary_temperature`` [K] replaces the paper's constant T = 193 K on the whole
    boundary: a number or a callable of time, e.g. a linear cooling ramp 273 K -> 193 K at
    10 K/s, ``PiecewiseLinear((0.0, 8.0), (273.0, 193.0))``; None keeps 193 K.
    """
    pins = (Pin((L_R / 2, L_R / 2), (0, 1)), Pin((L_R, L_R / 2), (1,)))
    c = _square_case("case1", n, dt, end_time, overrides, pins=pins,
                     boundary_temperature=boundary_temperature, refine=refine,
                     grading=grading)
    c.description = "unconstrained freezing of a square sample"
    return c


def case2(n: int = 32, dt: float | None = None, end_time: float | None = None,
          boundary_temperature=None, refine: int = 0, grading: float = 0.0,
          **overrides) -> Case:
    """Case II (§5.2): as Case I with u_2 = 0 bottom and u_2 = 0.02 L_R top;
    ``boundary_temperature`` as in :func:`case1`."""
    disp = (DisplacementBC("bottom", 1, 0.0), DisplacementBC("top", 1, 0.02 * L_R))
    c = _square_case("case2", n, dt, end_time, overrides, displacement=disp,
                     pins=(Pin((L_R / 2, 0.0), (0,)),),
                     boundary_temperature=boundary_temperature, refine=refine,
                     grading=grading)
    c.description = "constrained freezing of a square sample"
    return c


def freeze_thaw_protocol(T_m: float, period: float):
    """Outer and inner boundary temperatures of Case III's freeze-thaw cycle (paper §5.3)."""
    P = period
    outer = PiecewiseLinear((0, P / 4, P / 2, P), (T_m, 0.7 * T_m, T_m, T_m))
    inner = PiecewiseLinear((0, P / 2, 3 * P / 4, P), (T_m, T_m, 1.2 * T_m, 1.2 * T_m))
    return outer, inner


def case3(maxh: float = L_R / 40, dt: float | None = None, end_time: float | None = None,
          period: float = 8.55, refine: int = 0, **overrides) -> Case:
    """Case III (§5.3): square annulus under the freeze--thaw protocol, beta = 8e-3 J/m."""
    overrides = {"beta": 8e-3, **overrides}
    material = representative_cases(**overrides)
    t_R = material.thermal.reference_time(L_R)
    inner_side = L_R / 2
    mesh = refine_uniformly(square_annulus_mesh(L_R, inner_side=inner_side, maxh=maxh),
                            refine)
    box = IfPos(IfPos(x, x, -x) - IfPos(y, y, -y), IfPos(x, x, -x), IfPos(y, y, -y))
    dist = _min(L_R / 2 - box, box - inner_side / 2)
    outer, inner = freeze_thaw_protocol(material.thermal.T_m, period)
    end = end_time if end_time is not None else period
    instants = tuple(k * period / 4 for k in range(5))  # tau_A .. tau_E
    pins = (Pin((-0.375 * L_R, 0.0), (0, 1)), Pin((0.375 * L_R, 0.0), (1,)))
    scene = _base_scene(mesh, material, end, dt,
                        temperature={"outer": outer, "inner": inner}, default_dt=0.25,
                        initial={"T": material.thermal.T_m, "phi": initial_phi(dist)},
                        pins=pins, output_times=instants, name="case3")
    return Case("case3", scene, ((-L_R / 2, 0.0), (L_R / 2, 0.0)), instants, t_R,
                probe=(-0.375 * L_R, 0.0), description="freeze-thaw of a square annulus",
                extra={"protocol": {"outer": outer, "inner": inner}})


def _boundary_distance(mesh, side: float):
    """H1 (P1) field of the distance from each vertex to the kidney outline."""
    t = np.linspace(0.0, 2 * np.pi, 4001)
    curve = np.array(kidney_curve(side, t)).reshape(2, -1).T
    a, b = curve[:-1], curve[1:]
    pts = np.array([v.point for v in mesh.vertices])
    ab = b - a
    dist = np.full(len(pts), np.inf)
    for start in range(0, len(pts), 2048):  # chunks keep memory bounded
        p = pts[start:start + 2048, None, :]
        s = np.clip(np.sum((p - a) * ab, axis=2) / np.sum(ab * ab, axis=1), 0.0, 1.0)
        d = np.linalg.norm(p - (a + s[..., None] * ab), axis=2)
        dist[start:start + 2048] = d.min(axis=1)
    V = H1(mesh, order=1)
    gf = GridFunction(V)
    for vnr, value in enumerate(dist):  # P1 vertex dofs are nodal values
        gf.vec[V.GetDofNrs(NodeId(VERTEX, vnr))[0]] = value
    return gf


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
    overrides = {"G_c": 1.0, "mu": 1e3, "beta": 8e-3, "compression": "intact", **overrides}
    material = representative_cases(**overrides)
    t_R = material.thermal.reference_time(L_R)
    mesh = refine_uniformly(kidney_mesh(L_R, maxh=maxh), refine, curve_order=2)
    dist = _boundary_distance(mesh, L_R)
    end = end_time if end_time is not None else 0.00712 * t_R
    instants = (0.0, 0.00356 * t_R, 0.00712 * t_R)
    disp = (DisplacementBC("outer", 0, 0.0), DisplacementBC("outer", 1, 0.0))
    scene = _base_scene(mesh, material, end, dt,
                        temperature={"outer": T_COLD}, default_dt=0.05,
                        initial={"T": material.thermal.T_m, "phi": initial_phi(dist)},
                        displacement=disp, output_times=instants, name="case4")
    return Case("case4", scene, ((-L_R / 2 * 0.999, 0.0), (L_R / 2 * 0.999, 0.0)), instants,
                t_R, description="fixed kidney-like shape")


CASES: dict[str, Callable[..., Case]] = {"case1": case1, "case2": case2, "case3": case3,
                                          "case4": case4}
