"""Bad input is rejected with a ValueError naming the parameter and its value, before assembly.

Every case is a zero-argument ``build`` callable that constructs the whole chain
(parameters -> Material -> Scene -> Simulation). While it runs, the constructors of
``FieldStore`` (which creates every finite-element space) and ``Block`` (which creates every
form) are replaced by functions raising ``AssertionError``: a ValueError that reaches the test
was therefore raised before any space or form existed. ``test_guard_detects_assembly`` proves
the guard is live (a valid scene trips it).
"""

from __future__ import annotations

import re

import pytest
from ngsolve import CoefficientFunction, x

import ngcryo as nc
from ngcryo.geometry import square_mesh
from ngcryo.parameters import (DamageParameters, ElasticParameters, FreezingParameters,
                               Material, ThermalParameters)

MESH = square_mesh(1.0, n=2)  # boundaries bottom, right, top, left
MESH_NAMES = ["bottom", "left", "right", "top"]


def _scene(**kw):
    args = dict(mesh=MESH, material=nc.representative_cases(),
                physics=["thermal", "freezing"], end_time=1.0, dt=0.5)
    args.update(kw)
    return nc.Scene(**args)


def _simulate(**kw):
    return nc.Simulation(_scene(**kw))


def test_guard_detects_assembly(no_assembly):
    """The no-assembly guard is effective: a valid scene reaches assembly and trips it.

    Without this, every test below could pass even if the checks ran after assembly.
    """
    with pytest.raises(AssertionError, match="assembly started"):
        _simulate()


# (id, build, list of regexes the message must contain)
CASES = [
    # non-positive material constants, 0 and negative
    ("C_v=0", lambda: Material(thermal=ThermalParameters(C_v=0.0)),
     [r"ThermalParameters\.C_v = 0\.0", r"> 0"]),
    ("C_v<0", lambda: Material(thermal=ThermalParameters(C_v=-1.71e6)),
     [r"ThermalParameters\.C_v = -1710000\.0", r"> 0"]),
    ("K_R=0", lambda: ThermalParameters(K_R=0), [r"ThermalParameters\.K_R = 0\.0"]),
    ("K_R<0", lambda: ThermalParameters(K_R=-0.5), [r"ThermalParameters\.K_R = -0\.5"]),
    ("M=0", lambda: FreezingParameters(M=0.0), [r"FreezingParameters\.M = 0\.0"]),
    ("M<0", lambda: FreezingParameters(M=-1e-6), [r"FreezingParameters\.M = -1e-06"]),
    ("G_c=0", lambda: DamageParameters(G_c=0.0), [r"DamageParameters\.G_c = 0\.0"]),
    ("G_c<0", lambda: DamageParameters(G_c=-1.5), [r"DamageParameters\.G_c = -1\.5"]),
    ("l=0", lambda: DamageParameters(l=0.0), [r"DamageParameters\.l = 0\.0"]),
    ("l<0", lambda: DamageParameters(l=-5e-4), [r"DamageParameters\.l = -0\.0005"]),
    ("mu=0", lambda: ElasticParameters(mu=0.0), [r"ElasticParameters\.mu = 0\.0"]),
    ("mu<0", lambda: ElasticParameters(mu=-1e4), [r"ElasticParameters\.mu = -10000\.0"]),
    ("K=0", lambda: ElasticParameters(K=0), [r"ElasticParameters\.K = 0\.0"]),
    ("K<0", lambda: ElasticParameters(K=-1e7), [r"ElasticParameters\.K = -10000000\.0"]),
    ("mu via with_values", lambda: nc.representative_cases(mu=-1.0),
     [r"ElasticParameters\.mu = -1\.0"]),
    ("L_R=0", lambda: ThermalParameters().reference_time(0.0), [r"L_R = 0\.0", r"> 0"]),
    ("L_R<0", lambda: ThermalParameters().reference_time(-0.01), [r"L_R = -0\.01"]),
    # time stepping
    ("dt=0", lambda: _simulate(dt=0.0), [r"Scene\.dt = 0\.0", r"> 0"]),
    ("dt<0", lambda: _simulate(dt=-0.1), [r"Scene\.dt = -0\.1"]),
    ("end_time=0", lambda: _simulate(end_time=0.0), [r"Scene\.end_time = 0\.0"]),
    ("end_time<0", lambda: _simulate(end_time=-1.0), [r"Scene\.end_time = -1\.0"]),
    ("dt>end_time", lambda: _simulate(dt=2.0), [r"Scene\.dt = 2\.0", r"end_time = 1\.0"]),
    # wrong types
    ("C_v str", lambda: ThermalParameters(C_v="1.71e6"),
     [r"ThermalParameters\.C_v = '1\.71e6'", r"\(str\)"]),
    ("G_c bool", lambda: DamageParameters(G_c=True),
     [r"DamageParameters\.G_c = True", r"\(bool\)"]),
    ("mu None", lambda: ElasticParameters(mu=None), [r"ElasticParameters\.mu = None"]),
    ("dt str", lambda: _simulate(dt="0.5"), [r"Scene\.dt = '0\.5'"]),
    ("end_time bool", lambda: _simulate(end_time=True), [r"Scene\.end_time = True"]),
    ("with_values str", lambda: Material().with_values(G_c="1.5"),
     [r"DamageParameters\.G_c = '1\.5'"]),
    ("thermal group type", lambda: Material(thermal=FreezingParameters()),
     [r"Material\.thermal = FreezingParameters", r"ThermalParameters"]),
    # initial values out of [0, 1]
    ("phi0=1.5", lambda: _simulate(initial={"phi": 1.5}),
     [r"Scene\.initial\['phi'\]", r"1\.5", r"\[0\.0, 1\.0\]"]),
    ("phi0=-0.2", lambda: _simulate(initial={"phi": -0.2}),
     [r"Scene\.initial\['phi'\]", r"-0\.2"]),
    ("phi0 CF const", lambda: _simulate(initial={"phi": CoefficientFunction(1.25)}),
     [r"Scene\.initial\['phi'\]", r"1\.25"]),
    ("d0=1.1", lambda: _simulate(physics=["mechanics", "damage"], initial={"d": 1.1}),
     [r"Scene\.initial\['d'\]", r"1\.1"]),
    ("d0 CF const", lambda: _simulate(physics=["mechanics", "damage"],
                                      initial={"d": CoefficientFunction(-0.5)}),
     [r"Scene\.initial\['d'\]", r"-0\.5"]),
    ("T0<0", lambda: _simulate(initial={"T": -3.0}), [r"Scene\.initial\['T'\]", r"-3\.0"]),
    # boundary names
    ("temperature region", lambda: _simulate(temperature={"outer": 250.0}),
     [r"Scene\.temperature\['outer'\]", r"matches no boundary"]
     + [repr(n) for n in MESH_NAMES]),
    ("displacement region", lambda: _simulate(
        physics=["mechanics"], displacement=[nc.DisplacementBC("Top", 1, 0.1)]),
     [r"Scene\.displacement\[0\]\.region = 'Top'"] + [repr(n) for n in MESH_NAMES]),
    # output times
    ("output time > end", lambda: _simulate(output_times=[0.5, 2.0]),
     [r"Scene\.output_times contains 2\.0", r"end_time = 1\.0"]),
    ("output time < 0", lambda: _simulate(output_times=[-0.5]),
     [r"Scene\.output_times contains -0\.5"]),
    # physics and groups
    ("damage w/o mechanics", lambda: _simulate(physics=["thermal", "damage"]),
     [r"Scene\.physics", r"'damage' needs 'mechanics'"]),
    ("unknown physics", lambda: _simulate(physics=["thermal", "elasticity"]),
     [r"Scene\.physics = \['thermal', 'elasticity'\]"]),
    ("empty physics", lambda: _simulate(physics=[]), [r"Scene\.physics = \[\]"]),
    ("group misses a field", lambda: _simulate(groups=[("thermal",)]),
     [r"Scene\.groups = \[\('thermal',\)\]", r"'freezing'"]),
    ("group unknown field", lambda: _simulate(groups=[("thermal", "freezing", "heat")]),
     [r"Scene\.groups contains 'heat'"]),
    # material keys and model names
    ("unknown material key", lambda: nc.representative_cases().with_values(Gc=1.0),
     [r"unknown material parameter 'Gc'", r"'G_c'"]),
    ("unknown preset override", lambda: nc.representative_cases(shear=1.0),
     [r"unknown material parameter 'shear'", r"'mu'"]),
    ("elastic model", lambda: ElasticParameters(model="mooney-rivlin"),
     [r"ElasticParameters\.model = 'mooney-rivlin'", r"'neo-hookean'", r"'linear'"]),
    ("mechanics formulation", lambda: _simulate(physics=["mechanics"],
                                                mechanics_formulation="hybrid"),
     [r"Scene\.mechanics_formulation = 'hybrid'"]),
    ("damage compression", lambda: nc.representative_cases(compression="crushed"),
     [r"DamageParameters\.compression = 'crushed'", r"'degraded'", r"'intact'"]),
    # per-field Newton options
    ("newton_by_field inactive", lambda: _simulate(
        newton_by_field={"mechanics": nc.NewtonOptions()}),
     [r"Scene\.newton_by_field\['mechanics'\]", r"active field"]),
    ("newton_by_field type", lambda: _simulate(newton_by_field={"thermal": {"max_its": 3}}),
     [r"Scene\.newton_by_field\['thermal'\] = \{'max_its': 3\}", r"NewtonOptions"]),
    ("newton_by_field conflict", lambda: _simulate(newton_by_field={
        "thermal": nc.NewtonOptions(max_its=3), "freezing": nc.NewtonOptions(max_its=4)}),
     [r"Scene\.newton_by_field", r"one block"]),
]


@pytest.mark.parametrize("build, patterns", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_raises_value_error_before_assembly(no_assembly, build, patterns):
    """ngcryo shall reject bad input with a ValueError naming the parameter and its value.

    The error shall be raised before any finite-element space or form is built (the
    ``no_assembly`` fixture turns any assembly into an AssertionError) and its message shall
    contain each expected fragment (parameter name, offending value, allowed range or the
    valid alternatives).
    """
    with pytest.raises(ValueError) as info:
        build()
    message = str(info.value)
    for pattern in patterns:
        assert re.search(pattern, message), f"{pattern!r} not in message {message!r}"


def test_initial_cf_reports_a_value_it_takes_on_the_mesh(no_assembly):
    """ngcryo shall report an out-of-range value that a spatial initial CF actually takes.

    phi_0 = 1 + x on the unit square takes values in [1, 2] at the vertices; the reported
    value must be one of those vertex values and lie outside [0, 1].
    """
    with pytest.raises(ValueError) as info:
        _simulate(initial={"phi": 1.0 + x})
    message = str(info.value)
    assert "Scene.initial['phi']" in message
    value = float(re.search(r"takes the value (\S+) on the mesh", message).group(1))
    vertex_values = {1.0 + MESH[v].point[0] for v in MESH.vertices}
    assert value > 1.0
    assert min(abs(value - w) for w in vertex_values) < 1e-12
