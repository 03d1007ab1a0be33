"""Property-based tests (hypothesis) of the input checks.

Every generated parameter value and scene entry is either accepted -- and then what was
stored is something the run can use -- or refused with a ``ValueError`` whose message names
the parameter; never another exception (a TypeError from a comparison, an AttributeError,
an error from inside NGSolve). Values range over floats (0, -0, negatives, subnormals, huge,
NaN, +-inf), integers (also beyond the float range), bools, None, strings, lists, complex
numbers and arbitrary objects, mixed with values of the right type near the allowed ranges.

Only validation runs here (``Scene.validate()``, the constructors), on meshes built once;
one property (``test_tiny_thermal_scene_runs_or_is_refused``, 8 examples) runs two steps of
a 2 x 2 thermal-only scene. 60 examples per property (about 2 s for the file);
``NGCRYO_HYPOTHESIS_EXAMPLES=1500`` runs a thorough search locally (about 15 s).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st
from ngsolve import CoefficientFunction, x

import ngcryo as nc
from ngcryo.errors import SimulationError
from ngcryo.geometry import square_mesh
from ngcryo.parameters import (
    DamageParameters,
    ElasticParameters,
    FreezingParameters,
    Material,
    ThermalParameters,
)
from ngcryo.scene import PHYSICS, DisplacementBC, Pin, Scene, TimeStepOptions
from ngcryo.solvers.newton import NewtonOptions
from ngcryo.solvers.staggered import StaggeredOptions

MESH = square_mesh(1e-2, n=2)  #: boundaries bottom, right, top, left; built once
MATERIAL = nc.representative_cases()
#: examples per property (NGCRYO_HYPOTHESIS_EXAMPLES=2000 for a thorough local run)
EXAMPLES = int(os.environ.get("NGCRYO_HYPOTHESIS_EXAMPLES", "60"))
PROPS = settings(max_examples=EXAMPLES, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# -- value strategies --------------------------------------------------------------------
SPECIAL = st.sampled_from([0, 0.0, -0.0, -1, -1.0, 1, 1.0, 0.5, 2, -1e-300, 5e-324, 1e-12,
                           1e300, -1e300, 1.7e308, 10**400, -10**400, float("nan"),
                           float("inf"), float("-inf"), True, False, None, "", "1.0", "abc",
                           [], [1.0], (0.0,), {}, 1j, object(), np.float32(0.5),
                           np.int64(3), np.nan])
ANY = st.one_of(SPECIAL, st.floats(allow_nan=True, allow_infinity=True),
                st.integers(min_value=-10**6, max_value=10**6), st.text(max_size=6),
                st.none(), st.booleans())
FINITE = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
SMALL_POS = st.floats(min_value=1e-9, max_value=10.0, allow_nan=False)


def _names(message: str, *names: str) -> bool:
    return any(n in message for n in names)


def _is_real(v) -> bool:
    return isinstance(v, float) and math.isfinite(v)


# -- material parameters -----------------------------------------------------------------
GROUPS = [ThermalParameters, FreezingParameters, ElasticParameters, DamageParameters]
NUMERIC = [(cls, f.name) for cls in GROUPS for f in dataclasses.fields(cls)
           if f.name != "model"]


@PROPS
@given(spec=st.sampled_from(NUMERIC), value=st.one_of(ANY, FINITE))
@example(spec=(DamageParameters, "G_c"), value=10**400)
@example(spec=(ElasticParameters, "mu"), value=np.float32(5.0))
def test_parameter_value_is_accepted_or_named(spec, value):
    """A parameter group built with one generated value either stores a finite float that
    obeys the group's rules, or raises a ValueError naming ``Group.field`` and the value."""
    cls, name = spec
    try:
        obj = cls(**{name: value})
    except ValueError as err:
        assert f"{cls.__name__}.{name}" in str(err), str(err)
        return
    stored = getattr(obj, name)
    assert _is_real(stored), (name, value, stored)
    assert type(stored) is float
    rule = cls.rules.get(name, {})
    if rule.get("positive"):
        assert stored > 0
    if rule.get("nonnegative"):
        assert stored >= 0
    if "interval" in rule:
        lo, hi = rule["interval"]
        assert lo <= stored <= hi


@PROPS
@given(value=st.one_of(ANY, st.sampled_from(["neo-hookean", "linear", "Neo-Hookean",
                                             "mooney"])))
def test_elastic_model_is_accepted_or_named(value):
    try:
        obj = ElasticParameters(model=value)
    except ValueError as err:
        assert "ElasticParameters.model" in str(err)
        return
    assert obj.model in ("neo-hookean", "linear")


ALL_NAMES = sorted({f.name for cls in GROUPS for f in dataclasses.fields(cls)})


@PROPS
@given(key=st.one_of(st.sampled_from(ALL_NAMES), st.text(max_size=5)),
       value=st.one_of(ANY, FINITE, SMALL_POS))
def test_with_values_is_accepted_or_named(key, value):
    """``Material.with_values`` / ``representative_cases`` (the CLI's ``--set``): accepted,
    or a ValueError naming the key (unknown) or ``Group.key`` (bad value)."""
    try:
        mat = MATERIAL.with_values(**{key: value})
    except ValueError as err:
        assert repr(key) in str(err) or key in str(err), str(err)
        return
    assert isinstance(mat, Material)
    group = next(g for g in ("thermal", "freezing", "elastic", "damage")
                 if key in {f.name for f in dataclasses.fields(getattr(mat, g))})
    stored = getattr(getattr(mat, group), key)
    assert stored == value or (key == "model" and stored in ("neo-hookean", "linear"))


@PROPS
@given(group=st.sampled_from(["thermal", "freezing", "elastic", "damage"]),
       value=st.one_of(ANY, st.sampled_from([ThermalParameters(), FreezingParameters(),
                                             ElasticParameters(), DamageParameters()])))
def test_material_group_type_is_checked(group, value):
    try:
        Material(**{group: value})
    except ValueError as err:
        assert f"Material.{group}" in str(err)


@PROPS
@given(E=st.one_of(ANY, SMALL_POS), nu=st.one_of(ANY, st.floats(-1.5, 0.6)),
       L_R=st.one_of(ANY, SMALL_POS))
def test_derived_inputs_are_accepted_or_named(E, nu, L_R):
    """``ElasticParameters.from_young(E, nu)`` and ``reference_time(L_R)``."""
    try:
        el = ElasticParameters.from_young(E, nu)
        assert el.mu > 0 and el.K > 0
    except ValueError as err:
        assert _names(str(err), "ElasticParameters.E", "ElasticParameters.nu",
                      "ElasticParameters.mu", "ElasticParameters.K"), str(err)
    try:
        t = ThermalParameters().reference_time(L_R)
        assert t >= 0
    except ValueError as err:
        assert "L_R" in str(err)


# -- option objects ----------------------------------------------------------------------
def _check_options(obj, rules):
    for name, ok in rules.items():
        assert ok(getattr(obj, name)), (type(obj).__name__, name, getattr(obj, name))


def _int_at_least(k):
    return lambda v: (isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))
                      and v >= k)


def _real(v):
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _open01(v):
    return _real(v) and 0 < v < 1


def _finite_at_least(lo, strict=False):
    return lambda v: _real(v) and math.isfinite(v) and (v > lo if strict else v >= lo)


TIME_STEP_RULES = {
    "cutback": _open01, "growth": _finite_at_least(1.0), "grow_after": _int_at_least(1),
    "dt_min": lambda v: v is None or _finite_at_least(0.0, strict=True)(v),
    "target_change": lambda v: isinstance(v, dict) and all(
        k in ("T", "phi", "u", "p", "d") and _finite_at_least(0.0, strict=True)(t)
        for k, t in v.items()),
    "substep_max": lambda v: v is None or _finite_at_least(0.0, strict=True)(v),
    "substep_tolerance": lambda v: isinstance(v, dict) and all(
        k in ("T", "phi", "u", "p", "d") and _finite_at_least(0.0, strict=True)(t)
        for k, t in v.items()),
    "predictor": lambda v: isinstance(v, bool),
    "adapt_substeps": lambda v: isinstance(v, bool),
    "predictor_order": lambda v: _int_at_least(1)(v) and v in (1, 2),
    "first_step_fraction": lambda v: _finite_at_least(0.0, strict=True)(v) and v <= 1,
    # alone (sample_history False): only 1; more samples need sample_history = True
    "samples_per_substep": lambda v: _int_at_least(1)(v) and v == 1,
}
NEWTON_RULES = {
    "max_its": _int_at_least(1), "rtol": _open01, "xtol": _open01,
    "max_backtracks": _int_at_least(1), "max_growth": _finite_at_least(0.0, strict=True),
    "reuse_factorization": lambda v: isinstance(v, bool), "max_chord_rate": _open01,
    "first_step_growth": lambda v: v is None or _finite_at_least(0.0, strict=True)(v),
    "monotonicity": lambda v: isinstance(v, str) and v in ("residual", "correction"),
}
STAGGERED_RULES = {
    "max_its": _int_at_least(1), "rel_tol": _open01, "abs_tol": _finite_at_least(0.0),
    "accept_on_max": lambda v: isinstance(v, bool),
    "contraction_estimate": lambda v: isinstance(v, bool),
}
OPTION_VALUES = st.one_of(ANY, st.integers(-2, 60), st.floats(-1.0, 2.0),
                          st.dictionaries(st.sampled_from(["T", "phi", "d", "x", ""]),
                                          st.one_of(ANY, SMALL_POS), max_size=2))


def _options_property(cls, rules, name, value):
    try:
        obj = cls(**{name: value})
    except ValueError as err:
        assert f"{cls.__name__}.{name}" in str(err), str(err)
        return
    _check_options(obj, rules)


@PROPS
@given(name=st.sampled_from(sorted(TIME_STEP_RULES)), value=OPTION_VALUES)
@example(name="cutback", value="0.5")
@example(name="growth", value=float("nan"))
@example(name="grow_after", value=0)
@example(name="target_change", value=None)
@example(name="predictor", value=1)
@example(name="first_step_fraction", value=1.0000001)
@example(name="first_step_fraction", value=1)
def test_time_step_options_are_accepted_or_named(name, value):
    """TimeStepOptions: every field accepted with a usable value or refused by name."""
    _options_property(TimeStepOptions, TIME_STEP_RULES, name, value)


@PROPS
@given(name=st.sampled_from(sorted(NEWTON_RULES)), value=OPTION_VALUES)
@example(name="rtol", value="1e-6")
@example(name="max_growth", value="abc")
@example(name="max_growth", value=10**400)
@example(name="max_chord_rate", value=float("nan"))
@example(name="max_its", value=True)
@example(name="reuse_factorization", value=np.bool_(True))
@example(name="first_step_growth", value=0.0)
@example(name="first_step_growth", value="10")
@example(name="monotonicity", value="correction")
@example(name="monotonicity", value=np.array(["residual"]))
def test_newton_options_are_accepted_or_named(name, value):
    """NewtonOptions: every field accepted with a usable value or refused by name."""
    _options_property(NewtonOptions, NEWTON_RULES, name, value)


@PROPS
@given(name=st.sampled_from(sorted(STAGGERED_RULES)), value=OPTION_VALUES)
@example(name="rel_tol", value="1e-4")
@example(name="abs_tol", value=float("nan"))
@example(name="abs_tol", value="0")
@example(name="accept_on_max", value="no")
def test_staggered_options_are_accepted_or_named(name, value):
    """StaggeredOptions: every field accepted with a usable value or refused by name."""
    _options_property(StaggeredOptions, STAGGERED_RULES, name, value)


@pytest.mark.parametrize("cls, kwargs, message", [
    (NewtonOptions, {"rtol": "1e-6"},
     "NewtonOptions.rtol = '1e-6': must be a finite number in (0, 1)"),
    (NewtonOptions, {"max_growth": 10**400}, "NewtonOptions.max_growth = 1000"),
    (NewtonOptions, {"max_chord_rate": 1.0},
     "NewtonOptions.max_chord_rate = 1.0: must be a finite number in (0, 1)"),
    (NewtonOptions, {"max_its": True}, "NewtonOptions.max_its = True: must be an integer >= 1"),
    (NewtonOptions, {"monotonicity": "energy"},
     "NewtonOptions.monotonicity = 'energy': must be one of 'residual', 'correction'"),
    (NewtonOptions, {"reuse_factorization": 1},
     "NewtonOptions.reuse_factorization = 1: must be True or False"),
    (StaggeredOptions, {"abs_tol": float("nan")},
     "StaggeredOptions.abs_tol = nan: must be a finite number >= 0"),
    (StaggeredOptions, {"accept_on_max": "no"},
     "StaggeredOptions.accept_on_max = 'no': must be True or False"),
])
def test_solver_option_messages(cls, kwargs, message):
    """The refusal names ``Owner.field = value`` and what is allowed."""
    with pytest.raises(ValueError) as err:
        cls(**kwargs)
    assert str(err.value).startswith(message), str(err.value)


def test_solver_options_accept_the_boundary_values():
    """Values at the edges of the allowed ranges are kept as given."""
    opts = NewtonOptions(max_its=np.int64(1), rtol=1e-300, max_growth=1e-9,
                         reuse_factorization=False, max_chord_rate=0.999)
    assert (opts.max_its, opts.rtol, opts.max_chord_rate) == (1, 1e-300, 0.999)
    assert StaggeredOptions(abs_tol=0, max_its=1, accept_on_max=True).abs_tol == 0


# -- scenes ------------------------------------------------------------------------------
def _base(physics):
    kw = dict(mesh=MESH, material=MATERIAL, physics=list(physics), end_time=1.0, dt=0.25)
    if "thermal" in physics:
        kw["temperature"] = {"left": 250.0}
    if "mechanics" in physics:
        kw["displacement"] = [DisplacementBC("bottom", 1, 0.0)]
        kw["pins"] = [Pin((0.0, 0.0), (0,))]
    return kw


PHYSICS_SETS = [("thermal",), ("thermal", "freezing"), ("mechanics",),
                ("mechanics", "damage"), PHYSICS]
REGIONS = st.one_of(st.sampled_from(["left", "left|right", ".*", "top|bottom", "(", "[a",
                                     "outer", "", "Left", "*", "left|", "x" * 3]),
                    st.text(max_size=4))
NAMES = st.sampled_from(list(PHYSICS) + ["heat", "", "Thermal", None, 1])
SYMBOLS = st.sampled_from(["T", "phi", "u", "p", "d", "H", "x", ""])
TIMES = st.one_of(ANY, st.floats(-0.5, 1.5), st.sampled_from([0.0, 0.25, 1.0, 1.0 + 1e-13]))

SCENE_FIELDS = {
    "dt": st.one_of(ANY, st.floats(-1, 2)),
    "end_time": st.one_of(ANY, st.floats(-1, 2)),
    "output_times": st.one_of(ANY, st.lists(TIMES, max_size=4)),
    "temperature": st.one_of(ANY, st.dictionaries(
        st.one_of(REGIONS, st.integers(0, 2)),
        st.one_of(ANY, st.floats(1.0, 400.0), st.just(CoefficientFunction(250.0)),
                  st.just(CoefficientFunction((1.0, 2.0))), st.just(lambda t: 250.0 - t),
                  st.just(lambda t: "cold"), st.just(lambda t: 1 / 0), st.just(lambda: 1.0)),
        max_size=3)),
    "displacement": st.one_of(ANY, st.lists(st.one_of(
        st.builds(DisplacementBC, REGIONS, st.one_of(ANY, st.integers(-1, 3)),
                  st.one_of(ANY, FINITE, st.just(lambda t: 0.01 * t), st.just(lambda t: "x"),
                            st.just(CoefficientFunction((0.0, 1.0))))),
        ANY), max_size=3)),
    "pins": st.one_of(ANY, st.lists(st.one_of(
        st.builds(Pin, st.one_of(ANY, st.tuples(FINITE, FINITE), st.tuples(FINITE),
                                 st.tuples(ANY, ANY)),
                  st.one_of(ANY, st.tuples(st.integers(-1, 3)),
                            st.tuples(st.integers(0, 1), st.integers(0, 1)))),
        ANY), max_size=2)),
    "initial": st.one_of(ANY, st.dictionaries(
        SYMBOLS, st.one_of(ANY, st.floats(-0.5, 300.0), st.just(CoefficientFunction(0.5)),
                           st.just(0.5 + x), st.just(CoefficientFunction((0.0, 1.0)))),
        max_size=3)),
    "physics": st.one_of(ANY, st.lists(NAMES, max_size=5), st.just("thermal")),
    "groups": st.one_of(ANY, st.lists(st.one_of(st.lists(NAMES, max_size=3), ANY,
                                                st.just("thermal")), max_size=3)),
    "T_reference": st.one_of(ANY, st.floats(-10.0, 400.0)),
    "mechanics_formulation": st.one_of(ANY, st.sampled_from(["mixed", "displacement", "hybrid"])),
    "displacement_order": st.one_of(ANY, st.integers(-1, 4)),
    "thermoelastic": ANY,
    "bounds_tol": st.one_of(ANY, st.floats(-0.5, 1.5)),
    "compile": st.one_of(ANY, st.sampled_from(["none", "fast", "real", "slow"])),
    "substep": st.one_of(ANY, st.floats(-0.5, 1.5)),
    "newton": st.one_of(ANY, st.just(NewtonOptions()), st.just(StaggeredOptions())),
    "staggered": st.one_of(ANY, st.just(StaggeredOptions()), st.just(TimeStepOptions())),
    "time_step": st.one_of(ANY, st.just(TimeStepOptions()),
                           st.just(TimeStepOptions(target_change={"d": 0.01})),
                           st.just(TimeStepOptions(substep_tolerance={"T": 0.1})),
                           st.just(TimeStepOptions(substep_tolerance={"d": 0.1}))),
    "name": st.one_of(ANY, st.text(max_size=5)),
    "material": st.one_of(ANY, st.just(ThermalParameters())),
    "mesh": st.one_of(ANY, st.just(MESH)),
}


def _scene_property(physics, changes):
    kw = {**_base(physics), **changes}
    try:
        scene = Scene(**kw)
        scene.validate()
    except ValueError as err:
        event("refused")
        message = str(err)
        # "Scene.<entry>", or the entry stated with its value ("... end_time = 0.125")
        assert any(f"Scene.{name}" in message
                   or re.search(rf"(?<![\w.]){re.escape(name)} = ", message)
                   for name in changes), f"{message!r} names none of {sorted(changes)}"
        return
    event("accepted")
    # accepted: the entries are of the kind the run uses
    assert all(_real(t) and math.isfinite(t) for t in scene.output_times)
    assert isinstance(scene.newton, NewtonOptions)
    assert isinstance(scene.staggered, StaggeredOptions)
    assert isinstance(scene.time_step, TimeStepOptions)
    assert isinstance(scene.name, str) and isinstance(scene.thermoelastic, bool)


@PROPS
@given(physics=st.sampled_from(PHYSICS_SETS), name=st.sampled_from(sorted(SCENE_FIELDS)),
       data=st.data())
def test_scene_entry_is_accepted_or_named(physics, name, data):
    """One generated scene entry: ``Scene(...).validate()`` passes, or raises a ValueError
    whose message names ``Scene.<entry>``."""
    _scene_property(physics, {name: data.draw(SCENE_FIELDS[name], label=name)})


@settings(PROPS, max_examples=EXAMPLES * 4 // 3)
@given(physics=st.sampled_from(PHYSICS_SETS),
       names=st.lists(st.sampled_from(sorted(SCENE_FIELDS)), min_size=2, max_size=4,
                      unique=True),
       data=st.data())
def test_scene_entries_together_are_accepted_or_named(physics, names, data):
    """Several generated entries at once: refused with a message naming one of them."""
    _scene_property(physics, {n: data.draw(SCENE_FIELDS[n], label=n) for n in names})


# -- a tiny run --------------------------------------------------------------------------
RUN_MESH = square_mesh(1e-2, n=2)


@settings(max_examples=max(8, EXAMPLES // 8), deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(C_v=st.one_of(st.floats(1e3, 1e8), st.sampled_from([0.0, -1.0, float("nan")])),
       K_R=st.floats(1e-3, 1e3), T_b=st.one_of(st.floats(50.0, 400.0), st.just(-5.0)),
       dt=st.one_of(st.floats(1e-4, 10.0), st.just(0.0)))
def test_tiny_thermal_scene_runs_or_is_refused(C_v, K_R, T_b, dt):
    """A 2 x 2 thermal-only scene with generated constants, boundary temperature and step
    either runs its two steps -- T finite and between the boundary and the initial
    temperature (discrete maximum principle of the lumped heat equation) -- or is refused
    with a ValueError naming the entry, before any assembly."""
    try:
        material = Material(thermal=ThermalParameters(C_v=C_v, K_R=K_R))
        scene = Scene(mesh=RUN_MESH, material=material, physics=["thermal"],
                      end_time=2 * dt, dt=dt, temperature={"left|right": T_b})
        sim = nc.Simulation(scene)
    except ValueError as err:
        assert _names(str(err), "ThermalParameters.C_v", "Scene.dt", "Scene.end_time",
                      "Scene.temperature"), str(err)
        event("refused")
        return
    try:
        sim.run()
    except SimulationError as err:  # allowed: a clear stop
        assert "Remedy" in str(err)
        event("stopped")
        return
    event("ran")
    T = sim.store.gf["T"].vec.FV().NumPy()
    T0 = material.thermal.T_m
    assert np.all(np.isfinite(T)) and sim.step_count >= 2
    assert min(T_b, T0) - 1e-6 * T0 <= T.min() and T.max() <= max(T_b, T0) + 1e-6 * T0
