"""Scene files (ngcryo.scene_file): the shipped case1 file is Case I, bad input is refused
with one line naming the entry, tables from CSV and inline agree, 3D files run."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import ngcryo as nc
import ngcryo.scene_file as sf
from ngcryo import cases
from ngcryo.cases import PiecewiseLinear, case1
from ngcryo.geometry import refine_uniformly, square_mesh
from ngcryo.scene_file import load_scene, shipped_scenes

ROOT = Path(__file__).resolve().parents[1]
CASE1 = shipped_scenes()["case1"]


def _values(cf, mesh):
    """A CF at every vertex and at the midpoints of every element's vertices."""
    pts = np.array([v.point for v in mesh.vertices])
    mids = np.array([np.mean([pts[v.nr] for v in el.vertices], axis=0)
                     for el in mesh.Elements()])
    allp = np.vstack([pts, mids])
    return np.asarray(cf(mesh(*allp.T)) if not isinstance(cf, float) else [cf]).ravel()


def _assert_same_case(a, b):
    """Every field of the Scene, the mesh's vertices and elements, and the initial fields
    at every vertex and cell centre of Case ``a`` are those of ``b``; so are its line,
    instants (``b``'s up to the end time: a shortened run drops the later ones), reference
    time, probe and description."""
    for f in dataclasses.fields(a.scene):
        if f.name not in ("mesh", "initial"):
            assert getattr(a.scene, f.name) == getattr(b.scene, f.name), f.name
    ma, mb = a.scene.mesh, b.scene.mesh
    assert (ma.ne, ma.nv) == (mb.ne, mb.nv)
    assert np.array_equal([v.point for v in ma.vertices], [v.point for v in mb.vertices])
    assert [[v.nr for v in e.vertices] for e in ma.Elements()] == [
        [v.nr for v in e.vertices] for e in mb.Elements()]
    assert set(a.scene.initial) == set(b.scene.initial) == {"T", "phi"}
    assert a.scene.initial["T"] == b.scene.initial["T"]
    assert np.array_equal(_values(a.scene.initial["phi"], ma),
                          _values(b.scene.initial["phi"], mb))
    reached = tuple(t for t in b.instants if t <= b.scene.end_time)
    assert (a.name, a.line, a.instants, a.t_R, a.probe, a.description) == (
        b.name, b.line, reached, b.t_R, b.probe, b.description)


@pytest.mark.parametrize("name", ["case1", "case2", "case3", "case4"])
def test_case_file_is_the_case(name):
    """The shipped file is the case's builder at its defaults."""
    _assert_same_case(load_scene(shipped_scenes()[name]), getattr(cases, name)())


def _builder_case(monkeypatch, name, options):
    """``make_case`` by the case's builder (no shipped file to read)."""
    from ngcryo.case_runner import make_case

    with monkeypatch.context() as m:
        m.setattr(sf, "shipped_scenes", dict)
        case = make_case(name, **options)
    assert "scene_file" not in case.extra
    return case


#: make_case options of every kind, per case, at small meshes (mesh_size: n of the whole
#: square, or maxh [m])
MAKE_CASE_OPTIONS = [
    ("case1", dict(mesh_size=16, end_time=1.0)),
    ("case1", dict(mesh_size=8, end_time=1.0, refine=1)),
    ("case1", dict(mesh_size=16, end_time=1.0, grading=0.0, quarter=False)),
    ("case1", dict(mesh_size=16, end_time=1.0, quarter=True, dt=0.1, substep=0.02,
                   damage_increment=0.01, history_energy="displacement")),
    ("case1", dict(mesh_size=8, overrides={"G_c": 2.0, "T_m": 270.0})),
    ("case2", dict(mesh_size=16, end_time=1.0, grading=0.5, quarter=False)),
    ("case2", dict(mesh_size=8, end_time=1.0, refine=1, history_energy="pressure")),
    ("case3", dict(mesh_size=1e-3, end_time=1.0)),
    ("case3", dict(mesh_size=1e-3, end_time=1.0, quarter=False, overrides={"G_c": 2.0})),
    ("case3", dict(mesh_size=2e-3, refine=1, quarter=True, substep=0.01)),
    ("case4", dict(mesh_size=2e-3, end_time=0.5, refine=1, quarter=False)),
    ("case4", dict(mesh_size=2e-3, overrides={"K_R": 1.25}, damage_increment=0.02)),
]


@pytest.mark.parametrize("name, options", MAKE_CASE_OPTIONS,
                         ids=[f"{n}-{'-'.join(o)}" for n, o in MAKE_CASE_OPTIONS])
def test_make_case_reads_the_file_and_gives_the_builders_case(monkeypatch, name, options):
    """``make_case`` builds a registered case from its shipped scene file; with every kind
    of option (mesh size, refine, grading, quarter, end time, dt, substep, damage
    increment, material overrides, history energy) the Case is its builder's."""
    from ngcryo.case_runner import make_case

    new = make_case(name, **options)
    assert new.extra["scene_file"] == str(shipped_scenes()[name].resolve())
    _assert_same_case(new, _builder_case(monkeypatch, name, options))


def test_options_the_file_cannot_express_go_to_the_builder():
    """case3's period (its protocol's tables) is the builder's: the same Case as before."""
    from ngcryo.case_runner import make_case

    case = make_case("case3", 2e-3, overrides={"period": 4.0})
    assert "scene_file" not in case.extra
    _assert_same_case(case, cases.case3(maxh=2e-3, period=4.0))


def test_case1_file_runs_as_case1(tmp_path):
    """At 8 x 8 cells (the quarter's 4 x 4) to 0.5 s the file and case1() take the same
    steps to the same max d, bit for bit."""
    text = CASE1.read_text().replace("n = 128 ", "n = 8 ")
    assert "n = 8 " in text
    small = tmp_path / "case1_small.toml"
    small.write_text(text)
    runs = []
    for case in (load_scene(small, end_time=0.5), case1(n=8, end_time=0.5)):
        sim = nc.Simulation(case.scene)
        d = [float(np.max(sim.store.gf["d"].vec.FV().NumPy())) for _ in sim.steps()]
        runs.append((sim.step_count, d))
    assert runs[0] == runs[1]
    assert runs[0][0] >= 2


def _run(case):
    """Step count and max d after every step."""
    sim = nc.Simulation(case.scene)
    d = [float(np.max(sim.store.gf["d"].vec.FV().NumPy())) for _ in sim.steps()]
    return sim.step_count, d


@pytest.mark.parametrize("name, options", [
    ("case2", dict(mesh_size=8, end_time=0.5, quarter=False, grading=0.0)),
    ("case3", dict(mesh_size=2e-3, end_time=0.5)),
    ("case4", dict(mesh_size=2e-3, end_time=0.2)),
], ids=["case2-whole", "case3", "case4"])
def test_make_case_runs_as_the_builder(monkeypatch, name, options):
    """At the smallest meshes the file's case (make_case) and the builder's take the same
    steps to the same max d, bit for bit."""
    from ngcryo.case_runner import make_case

    new, old = _run(make_case(name, **options)), _run(_builder_case(monkeypatch, name, options))
    assert new == old and new[0] >= 2


GOOD = """
[geometry]
shape = "square"
side = 0.01
n = 2
[boundary.top]
temperature = 193.0
[timing]
end_time = 1.0
"""


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


#: scene files with one bad entry, and what the one-line message must contain
BAD = [
    (GOOD.replace("temperature = 193.0", "temprature = 193.0"),
     ["boundary.top.temprature = 193.0", "did you mean 'temperature'"]),
    (GOOD.replace("[timing]", "[timming]"), ["timming", "did you mean 'timing'"]),
    (GOOD.replace("[boundary.top]", "[boundary.tpo]"),
     ["boundary.tpo = 'tpo'", "unknown boundary", "did you mean 'top'"]),
    (GOOD.replace("temperature = 193.0", "temperature = -5.0"),
     ["boundary.top.temperature = -5.0", "temperature > 0"]),
    (GOOD.replace("temperature = 193.0", "temperature = [[0.0, 273.0], [0.0, 193.0]]"),
     ["boundary.top.temperature", "times must increase"]),
    (GOOD.replace("temperature = 193.0", "convection = {h = -10.0, T_bath = 193.0}"),
     ["boundary.top.convection.h = -10.0", ">= 0"]),
    (GOOD.replace("temperature = 193.0", "temperature = {csv = \"nowhere.csv\"}"),
     ["boundary.top.temperature.csv = 'nowhere.csv'", "file not found"]),
    (GOOD.replace('shape = "square"\nside = 0.01\nn = 2', 'file = "nowhere.msh"'),
     ["geometry.file = 'nowhere.msh'", "file not found"]),
    (GOOD + "[material]\nG_cc = 1.0\n", ["material.G_cc = 1.0", "did you mean 'G_c'"]),
    (GOOD + "[material]\nG_c = -1.0\n", ["material.G_c = -1.0"]),
    (GOOD.replace('shape = "square"', 'shape = "sqare"'),
     ["geometry.shape = 'sqare'", "did you mean 'square'"]),
    ('physics = ["thermal", "freezng"]\n' + GOOD,
     ["physics = ['thermal', 'freezng']", "did you mean 'freezing'"]),
    (GOOD.replace("end_time = 1.0", "end_time = 1.0\noutput_times = [0.5, 2.0]"),
     ["timing.output_times", "end_time = 1"]),
    (GOOD + '[initial]\nphi = "1 - exp(-x / q)"\n', ["initial.phi", "unknown name 'q'"]),
    (GOOD + "[initial]\nd = 2.0\n", ["initial.d = 2.0", "must lie in [0, 1]"]),
    (GOOD.replace("temperature = 193.0", 'temperature = "193 + q"'),
     ["boundary.top.temperature = '193 + q'", "unknown name 'q'"]),
    (GOOD + "[outputs]\nprobe = [0.0, 0.0, 0.0]\n", ["outputs.probe = [0.0, 0.0, 0.0]",
                                                   "2D geometry"]),
    *[(GOOD + f"[solver]\n{key} = {value}\n",
       [f"solver.{key} = {shown}", "must be a finite number in (0, 1]"])
      for key in ("damage_increment", "front_increment")
      for value, shown in (("0", "0"), ("1.5", "1.5"), ('"0.2"', "'0.2'"))],
]


@pytest.mark.parametrize("text, needles", BAD, ids=[n[0] for _, n in BAD])
def test_bad_input_names_the_entry(tmp_path, monkeypatch, text, needles):
    """One line: the file, the entry, its value and what is allowed; no mesh is built
    for entries that do not need one."""
    built = []
    monkeypatch.setitem(sf._BUILDERS, "square",
                        lambda **kw: built.append(kw) or square_mesh(**kw))
    with pytest.raises(ValueError) as err:
        load_scene(_write(tmp_path, text))
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("s.toml: ")
    for needle in needles:
        assert needle in msg, msg
    assert not built


QUARTER = GOOD.replace("n = 2", "n = 2\nquarter = true")
#: load_scene options the file cannot take (a scene text, or a shipped scene's name), and
#: what the one-line message must contain
BAD_OPTIONS = [
    ("case3", dict(grading=0.5), ["case3.toml: grading = 0.5", "square_annulus has no "
                                  "geometry.grading", "shape = 'square'"]),
    ("case4", dict(quarter=True), ["case4.toml: quarter = True", "kidney has no symmetric "
                                   "quarter", "'square_annulus'"]),
    (GOOD, dict(quarter=True), ["quarter = True", "describes the whole shape"]),
    (QUARTER, dict(quarter=False), ["quarter = False", "needs a [whole] table"]),
    (GOOD, dict(quarter="no"), ["quarter = 'no'", "True or False"]),
    (GOOD, dict(refine=-1), ["refine = -1", "int >= 0"]),
    (GOOD, dict(refine=True), ["refine = True", "int >= 0"]),
    (GOOD, dict(grading=-1.0), ["geometry.grading = -1.0", ">= 0"]),
    (GOOD, dict(history_energy="energy"), ["solver.history_energy = 'energy'",
                                           "allowed: pressure, displacement"]),
    (GOOD + "[whole.outputs]\nline = [[0, 0], [0.01, 0]]\n", {},
     ["whole", "only in a file of a symmetric quarter"]),
    (QUARTER + "[whole.material]\nG_c = 1.0\n", dict(quarter=False),
     ["whole.material", "allowed: boundary, initial, pins, outputs"]),
    (GOOD.replace("end_time = 1.0", "end_tau = 0.1"), {},
     ["timing.end_tau = 0.1", "needs timing.reference_length"]),
    (GOOD.replace("end_time = 1.0", "end_time = 1.0\nend_tau = 0.1"), {},
     ["timing", "end_time [s] or end_tau"]),
    (GOOD, dict(front_increment=1.5), ["solver.front_increment = 1.5", "in (0, 1]"]),
    (GOOD, dict(damage_increment=1.5), ["solver.damage_increment = 1.5", "in (0, 1]"]),
    (GOOD, dict(front_increment=0.0), ["solver.front_increment = 0.0", "in (0, 1]"]),
    (GOOD + '[solver]\nrecipe = "default"\n', dict(front_increment=0.1),
     ["front_increment = 0.1", "solver.recipe = 'cases' only", "recipe = 'default'"]),
]


@pytest.mark.parametrize("scene, options, needles", BAD_OPTIONS,
                         ids=[n[0] for _, _, n in BAD_OPTIONS])
def test_bad_options_name_the_option(tmp_path, monkeypatch, scene, options, needles):
    """A run option the file has no entry for, or a bad value: one line naming it, its
    value and what is allowed, before any mesh is built."""
    built = []
    for shape, build in list(sf._BUILDERS.items()):
        monkeypatch.setitem(sf._BUILDERS, shape,
                            lambda build=build, **kw: built.append(kw) or build(**kw))
    path = shipped_scenes()[scene] if scene in shipped_scenes() else _write(tmp_path, scene)
    with pytest.raises(ValueError) as err:
        load_scene(path, **options)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{path.name}: "), msg
    for needle in needles:
        assert needle in msg, msg
    assert not built


def test_geometry_options_of_a_scene_file(tmp_path):
    """refine splits every cell, grading replaces the file's, end_tau is in units of t_R
    (and follows the material), history_energy reaches the Scene."""
    base = load_scene(_write(tmp_path, GOOD, "a.toml")).scene
    fine = load_scene(_write(tmp_path, GOOD, "a.toml"), refine=2, grading=1.0,
                      history_energy="displacement").scene
    assert fine.mesh.ne == 16 * base.mesh.ne and fine.history_energy == "displacement"
    graded = refine_uniformly(square_mesh(0.01, n=2, grading=1.0), 2)
    assert np.array_equal([v.point for v in fine.mesh.vertices],
                          [v.point for v in graded.vertices])
    text = GOOD.replace("end_time = 1.0", "end_tau = 0.01\nreference_length = 0.01")
    case = load_scene(_write(tmp_path, text, "b.toml"), overrides={"K_R": 2.0})
    assert case.scene.end_time == 0.01 * case.t_R and case.t_R == pytest.approx(85.5)


def test_front_increment_sets_the_step_controls_phi_target(tmp_path):
    """solver.front_increment is the step control's target change of phi (everything else
    of the step control kept); load_scene(front_increment=...) replaces the file's; a file
    without it, and the shipped case1, keep the recipe's 0.2."""
    base = load_scene(_write(tmp_path, GOOD, "a.toml")).scene.time_step
    assert base.target_change == {"d": cases.DEFAULTS.damage_increment, "phi": 0.2}
    path = _write(tmp_path, GOOD + "[solver]\nfront_increment = 0.1\n", "b.toml")
    fine = load_scene(path).scene.time_step
    assert fine == dataclasses.replace(base, target_change={**base.target_change, "phi": 0.1})
    assert load_scene(path, front_increment=0.05).scene.time_step.target_change["phi"] == 0.05
    shipped = load_scene(CASE1, mesh_size=4, end_time=0.1).scene.time_step
    assert shipped.target_change["phi"] == cases.DEFAULTS.front_increment == 0.2


def test_unknown_boundary_of_a_gmsh_mesh(tmp_path):
    """A Gmsh mesh's names are known once it is read: the entry and the mesh's names."""
    msh = ROOT / "geometries" / "box_two_regions_v22.msh"
    text = (f'[geometry]\nfile = "{msh}"\n[boundary.cool]\ntemperature = 193.0\n'
            "[timing]\nend_time = 1.0\n")
    with pytest.raises(ValueError, match=r"boundary.cool = 'cool': matches no boundary; "
                                         r"the mesh has \['cold', 'wall', 'warm'\]"):
        load_scene(_write(tmp_path, text))


def test_csv_and_inline_tables_agree(tmp_path):
    """A protocol from a CSV file (header and comment lines skipped) is the inline table,
    and a ramp is its two-row table."""
    (tmp_path / "bath.csv").write_text("# bath protocol\ntime_s,T_K\n0,273\n4,233\n10,193\n")
    inline = GOOD.replace("temperature = 193.0",
                          "temperature = [[0, 273.0], [4, 233.0], [10, 193.0]]")
    from_csv = GOOD.replace("temperature = 193.0", 'temperature = {csv = "bath.csv"}')
    ramp = GOOD.replace("temperature = 193.0",
                        "temperature = {from = 273.0, to = 193.0, rate = 8.0}")
    a = load_scene(_write(tmp_path, inline, "a.toml")).scene.temperature["top"]
    b = load_scene(_write(tmp_path, from_csv, "b.toml")).scene.temperature["top"]
    c = load_scene(_write(tmp_path, ramp, "c.toml")).scene.temperature["top"]
    assert isinstance(a, PiecewiseLinear) and a == b
    assert c == PiecewiseLinear((0.0, 10.0), (273.0, 193.0))
    for t in np.linspace(0.0, 12.0, 25):
        assert a(t) == b(t)


def test_a_boundary_value_may_vary_in_space(tmp_path):
    """An expression of x, y, z as a boundary value: a CoefficientFunction of the place."""
    text = GOOD.replace("temperature = 193.0", 'temperature = "193 + 1000 * x"')
    scene = load_scene(_write(tmp_path, text)).scene
    T = scene.temperature["top"]
    assert T(scene.mesh(0.004, 0.01)) == pytest.approx(197.0, rel=1e-12)


def test_kinks_of_the_protocols_are_landed_on(tmp_path):
    """The times of a table's rows and a ramp's ends join the step control's landing times
    (Scene.output_times), not the output instants; the run steps onto each of them."""
    text = ('physics = ["thermal"]\n' + GOOD.replace(
        "temperature = 193.0", "temperature = [[0.0, 273.0], [0.3, 250.0], [0.7, 193.0]]")
        .replace("[boundary.top]", "[boundary.bottom]\nheat_flux = {from = 0.0, to = 10.0, "
                 "rate = 20.0}\n[boundary.top]"))
    case = load_scene(_write(tmp_path, text))
    assert case.scene.output_times == (0.0, 0.3, 0.5, 0.7, 1.0)
    assert case.instants == (0.0, 1.0)
    sim = nc.Simulation(case.scene)
    times = [sim.t for _ in sim.steps()]
    for kink in (0.3, 0.5, 0.7):
        assert any(abs(t - kink) < 1e-12 for t in times), (kink, times)


def test_step_file_with_local_size(tmp_path):
    """A STEP solid meshed by Netgen: named faces are boundaries, local_maxh refines one."""
    from netgen import occ

    box = occ.Box(occ.Pnt(0, 0, 0), occ.Pnt(2e-3, 2e-3, 2e-3))
    box.faces.Min(occ.Z).name = "cold"
    box.WriteStep(str(tmp_path / "part.step"))
    base = ('[geometry]\nfile = "part.step"\nmaxh = 1e-3\n{local}[boundary.cold]\n'
            'temperature = 193.0\n[timing]\nend_time = 1.0\n')
    coarse = load_scene(_write(tmp_path, base.format(local=""), "a.toml")).scene.mesh
    fine = load_scene(_write(tmp_path, base.format(local="local_maxh = {cold = 3e-4}\n"),
                             "b.toml")).scene.mesh
    assert coarse.dim == 3 and "cold" in coarse.GetBoundaries()
    assert fine.ne > 2 * coarse.ne
    plate = occ.WorkPlane().Rectangle(4e-3, 2e-3).Face()  # a face: a 2D mesh, named edges
    plate.edges.Min(occ.X).name = "cold"
    plate.WriteStep(str(tmp_path / "part.step"))
    flat = load_scene(_write(tmp_path, base.format(local="local_maxh = {cold = 2e-4}\n"),
                             "c.toml")).scene.mesh
    assert flat.dim == 2 and set(flat.GetBoundaries()) == {"cold", "default"}


def test_cryovial_file_runs_in_3d():
    """The shipped 3D cryovial (282 tetrahedra, convective bath, seed layer on the cooled
    faces) runs its first steps; phi and d stay in [0, 1]."""
    case = load_scene(shipped_scenes()["cryovial"], end_time=0.5)
    scene = case.scene
    assert scene.mesh.dim == 3 and scene.mesh.ne == 282
    assert set(scene.convection) == {"wall|bottom"}
    sim = nc.Simulation(scene)
    for _ in sim.steps():
        for s in ("phi", "d"):
            v = sim.store.gf[s].vec.FV().NumPy()
            assert v.min() >= -1e-9 and v.max() <= 1 + 1e-9, s
    assert sim.t == pytest.approx(0.5, rel=1e-12)
    assert sim.store.gf["T"].vec.FV().NumPy().min() < 273.0


def _rigid_rows(pins, dim):
    """Rows of the pinned components of a rigid motion (translations, rotations)."""
    rows = []
    for pin in pins:
        p = np.array(pin.point)
        if dim == 2:
            modes = [(1, 0), (0, 1), (-p[1], p[0])]
        else:
            modes = [(1, 0, 0), (0, 1, 0), (0, 0, 1)] + [np.cross(e, p) for e in np.eye(3)]
        rows += [[m[c] for m in modes] for c in pin.components]
    return np.array(rows, dtype=float)


def test_free_bodies_get_a_statically_determinate_support(tmp_path):
    """Without pins and displacements the pins are chosen automatically: as many pinned
    components as rigid motions (3 in 2D, 6 in 3D), and none of these motions is free."""
    square = load_scene(_write(tmp_path, GOOD, "a.toml")).scene
    vial = load_scene(shipped_scenes()["cryovial"]).scene
    for scene, n in ((square, 3), (vial, 6)):
        rows = _rigid_rows(scene.pins, scene.mesh.dim)
        assert rows.shape == (n, n) and np.linalg.matrix_rank(rows) == n
    held = load_scene(shipped_scenes()["case2"]).scene
    assert len(held.pins) == 0  # held by its displacement conditions: no pins added


def test_cli_runs_a_scene_file_and_refuses_a_bad_one(tmp_path, capsys):
    """``ngcryo run FILE.toml``: a thermal-only square runs to its end (exit 0, summary
    written); a bad entry is exit 2 with its one line."""
    from ngcryo.cli import main

    good = _write(tmp_path, 'physics = ["thermal"]\n' + GOOD, "heat.toml")
    assert main(["run", str(good), "--out", str(tmp_path / "out"), "--no-progress",
                 "-q"]) == 0
    assert (tmp_path / "out" / "summary.json").is_file()
    capsys.readouterr()
    bad = _write(tmp_path, GOOD.replace("n = 2", "n = 0"), "bad.toml")
    assert main(["run", str(bad), "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["ngcryo: error: bad.toml: geometry.n = 0: must be an integer >= 1"]


#: ``ngcryo run FILE.toml``'s time-resolution options: the flag, the file's value, the
#: command line's, a bad value and its one line, where the Scene holds it
STEP_OPTIONS = [
    ("--substep", "substep", 0.02, 0.01, "0", "must be a finite number > 0",
     lambda scene: scene.substep),
    ("--damage-increment", "damage_increment", 0.01, 0.002, "1.5",
     "must be a finite number in (0, 1]", lambda scene: scene.time_step.target_change["d"]),
    ("--front-increment", "front_increment", 0.1, 0.3, "0",
     "must be a finite number in (0, 1]", lambda scene: scene.time_step.target_change["phi"]),
]


@pytest.mark.parametrize("flag, key, in_file, given, bad, allowed, held", STEP_OPTIONS,
                         ids=[o[1] for o in STEP_OPTIONS])
def test_cli_step_controls_reach_a_scene_file(tmp_path, monkeypatch, capsys, flag, key,
                                              in_file, given, bad, allowed, held):
    """``ngcryo run FILE.toml --substep / --damage-increment / --front-increment X``
    replaces the file's solver entry (and is a recorded run option); a resumed run takes
    the stored value and refuses another; a bad value is exit 2 with its one line, before
    any mesh. Nothing is simulated."""
    import ngcryo.case_runner as runner
    import ngcryo.checkpoint as checkpoint
    from ngcryo.cli import main

    ran = []
    monkeypatch.setattr(runner, "run_case", lambda case, out, **kw: ran.append(
        (case, kw["options"])) or {"status": "ok"})
    path = _write(tmp_path, GOOD + f"[solver]\n{key} = {in_file}\n", "f.toml")
    out = str(tmp_path / "out")
    assert main(["run", str(path), "--out", out, "--json", flag, str(given)]) == 0
    case, options = ran[0]
    assert held(case.scene) == given and options[key] == given
    assert main(["run", str(path), "--out", out, "--json"]) == 0
    assert held(ran[1][0].scene) == in_file and key not in ran[1][1]
    monkeypatch.setattr(checkpoint, "read_metadata",
                        lambda folder: {"extra": {"run": options}})
    assert main(["run", str(path), "--resume", out, "--json"]) == 0
    assert held(ran[2][0].scene) == given
    capsys.readouterr()
    assert main(["run", str(path), "--resume", out, flag, str(given / 2)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"ngcryo: error: {flag} {given / 2!r} differs from the interrupted run's "
                   f"{given!r}: a resumed run keeps its options (omit {flag})"]
    built = []
    monkeypatch.setitem(sf._BUILDERS, "square",
                        lambda **kw: built.append(kw) or square_mesh(**kw))
    assert main(["run", str(path), "--out", str(tmp_path / "bad"), flag, bad]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"ngcryo: error: f.toml: solver.{key} = {float(bad)!r}: {allowed}"]
    assert not built and len(ran) == 3


def test_cli_names_the_shipped_scenes():
    """``ngcryo run cryovial`` is the shipped file; a registered case stays a case."""
    from ngcryo.cli import _parser

    assert _parser().parse_args(["run", "cryovial"]).case == str(shipped_scenes()["cryovial"])
    assert _parser().parse_args(["run", "case1"]).case == "case1"


def test_documented_examples_are_valid_toml():
    """Every TOML block of docs/scene-files.md parses, and its 3D example is the shipped
    cryovial.toml."""
    import re
    import tomllib

    text = (ROOT / "docs" / "scene-files.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", text, re.DOTALL)
    assert len(blocks) > 10
    parsed = [tomllib.loads(b) for b in blocks]
    with open(shipped_scenes()["cryovial"], "rb") as fh:
        assert parsed[-1] == tomllib.load(fh)


def test_kidney_file_runs_in_3d():
    """The shipped 3D kidney solid (Case IV's material, held and cooled on its surface; the
    (T, phi) and damage blocks by GMRes / CG with Jacobi, solver.linear_solver) on a coarse
    mesh runs two steps; phi and d stay in [0, 1]."""
    case = load_scene(shipped_scenes()["kidney"], mesh_size=4e-3, end_time=0.1)
    scene = case.scene
    assert scene.mesh.dim == 3 and scene.end_time == pytest.approx(0.1)
    solvers = {tuple(g): scene.newton_options(g).linear_solver for g in scene.resolved_groups()}
    assert solvers == {("thermal", "freezing"): "gmres-jacobi", ("mechanics",): "direct",
                       ("damage",): "cg-jacobi"}
    import tomllib

    with open(shipped_scenes()["kidney"], "rb") as fh:  # (its own mesh: 55,831 tetrahedra)
        assert tomllib.load(fh)["timing"]["end_time"] == 1.21752
    sim = nc.Simulation(scene)
    runs = iter(sim.steps())
    for _ in range(2):
        next(runs)
        for s in ("phi", "d"):
            v = sim.store.gf[s].vec.FV().NumPy()
            assert v.min() >= -1e-9 and v.max() <= 1 + 1e-9, s
    assert sim.store.gf["phi"].vec.FV().NumPy().min() < 0.5  # the seed layer is frozen


def test_linear_solver_entry_is_checked(tmp_path):
    """solver.linear_solver: a bad value, cg-jacobi for the non-symmetric (T, phi) block and
    two solvers for one block are refused in one line before any mesh."""
    import re

    from ngcryo.scene_file import check_scene

    text = shipped_scenes()["kidney"].read_text()
    line = 'linear_solver = {thermal = "gmres-jacobi", damage = "cg-jacobi"}'
    assert line in text
    for value, message in (
            ('{damage = "gmres"}', "solver.linear_solver.damage = 'gmres': allowed: direct, "
                                   "direct-gmres, cg-jacobi, gmres-jacobi"),
            ('{thermal = "cg-jacobi"}', "solver.linear_solver.thermal = 'cg-jacobi': "
                                        "cg-jacobi needs a symmetric tangent")):
        path = _write(tmp_path, text.replace(line, f"linear_solver = {value}"), "k.toml")
        with pytest.raises(ValueError, match="^k.toml: " + re.escape(message)):
            check_scene(path)
