"""Studies over a scene file (``scene = "file.toml"`` in a study): each point is the scene
loaded with the point's values, the hash covers the file's content, bad input is refused
before any mesh is built.

The scene is a 3 x 3 (4 x 4 in the study) square frozen from its edges for 0.2 s."""

import numpy as np
import pytest

import ngcryo
import ngcryo.scene_file as sf
from ngcryo.cli import main
from ngcryo.geometry import square_mesh
from ngcryo.study import Study, StudyError, build_case, latest_results

SCENE = """name = "tiny"
[geometry]
shape = "square"
side = 0.01
n = 3
[boundary."left|right|top|bottom"]
temperature = {csv = "bath.csv"}
[initial]
T = 273.0
[initial.seed]
thickness = 2e-4
[timing]
end_time = 0.3
dt = 0.05
"""
BATH = "time_s,T_K\n0,273\n0.1,193\n"

STUDY = """scene = "scenes/tiny.toml"
[fixed]
mesh_size = 4
end_time = 0.2
[axes]
G_c = [1.0, 1.5]
"""


def _folder(tmp_path, scene=SCENE, study=STUDY):
    (tmp_path / "scenes").mkdir(parents=True, exist_ok=True)
    (tmp_path / "scenes" / "tiny.toml").write_text(scene)
    (tmp_path / "scenes" / "bath.csv").write_text(BATH)
    (tmp_path / "study.toml").write_text(study)
    return tmp_path / "study.toml"


def test_study_over_a_scene_file_is_load_scene_with_the_point(tmp_path):
    """Every row's max d and steps are those of load_scene with the same overrides, run
    step by step here (max of d's nodal values, P1)."""
    study = Study.from_toml(_folder(tmp_path))
    assert [r.inputs for r in study.runs()] == [
        {"G_c": g, "end_time": 0.2, "mesh_size": 4, "scene": "scenes/tiny.toml"}
        for g in (1.0, 1.5)]
    report = study.run(tmp_path / "out", workers=1, progress=False, plots=False)
    assert (report.ok, report.failed) == (2, 0)
    rows = {r["G_c"]: r for r in latest_results(tmp_path / "out")}
    for g in (1.0, 1.5):
        case = ngcryo.load_scene(tmp_path / "scenes" / "tiny.toml", end_time=0.2,
                                 mesh_size=4, overrides={"G_c": g})
        assert case.scene.mesh.ne == 16 and case.scene.material.damage.G_c == g
        sim = ngcryo.Simulation(case.scene)
        for _ in sim.steps():
            pass
        assert sim.t == pytest.approx(0.2, rel=1e-12)
        d_max = float(np.max(sim.store.gf["d"].vec.FV().NumPy()))
        assert d_max > 0
        assert (rows[g]["scene"], rows[g]["steps"]) == ("scenes/tiny.toml", sim.step_count)
        assert rows[g]["d_max"] == pytest.approx(d_max, rel=1e-12)
    assert rows[1.0]["d_max"] > rows[1.5]["d_max"]  # tougher: less damage
    again = study.run(tmp_path / "out", workers=1, progress=False, plots=False)
    assert (again.skipped, again.executed) == (2, 0)


def test_hash_covers_the_scene_files_content(tmp_path):
    """The same content in another folder is the same run; a changed scene file or a
    changed file it reads (the bath's CSV) is another."""
    hashes = lambda path: [r.hash for r in Study.from_toml(path).runs()]
    first = hashes(_folder(tmp_path / "a"))
    assert len(set(first)) == 2
    assert hashes(_folder(tmp_path / "b")) == first
    assert hashes(_folder(tmp_path / "c", SCENE.replace("T = 273.0", "T = 272.0"))) != first
    path = _folder(tmp_path / "d")
    (tmp_path / "d" / "scenes" / "bath.csv").write_text(BATH.replace("193", "203"))
    changed = hashes(path)
    assert set(changed).isdisjoint(first)


BAD = [
    ('scene = "scenes/nowhere.toml"\n', "scene = 'scenes/nowhere.toml': no such file"),
    ('scene = "scenes/tiny.toml"\ncase = "case1"\n', "give one base"),
    ('scene = "scenes/tiny.toml"\n[fixed]\ncooling_rate = 10.0\n',
     ("fixed.cooling_rate: not for a scene base (scenes/tiny.toml), which sets it in its "
      "file; allowed: mesh_size, dt, end_time, substep, damage_increment, front_increment and "
      "the material")),
    ('scene = "scenes/tiny.toml"\n[axes]\nfront_increment = [0.1, 1.5]\n',
     "axes.front_increment = 1.5: must be in (0, 1]"),
    ('scene = "scenes/tiny.toml"\n[axes]\nmesh_size = [4, 2.5]\n',
     "axes.mesh_size = 2.5: must be an integer >= 1 (geometry.n, cells per side"),
    ('scene = "scenes/tiny.toml"\n[axes]\nG_c = [1.0, -1.0]\n',
     "axes.G_c = -1.0: tiny.toml: material.G_c = -1.0:"),
    ('scene = "scenes/tiny.toml"\n[fixed]\ndt = 0.5\nend_time = 0.2\n',
     "fixed.dt = 0.5: tiny.toml: timing.dt = 0.5: must not exceed end_time = 0.2"),
    ('scene = "scenes/tiny.toml"\n[fixed]\nGc = 1.0\n', "did you mean 'G_c'"),
]


@pytest.mark.parametrize("study, message", BAD, ids=[m[:30] for _, m in BAD])
def test_bad_scene_study_is_refused_before_any_mesh(tmp_path, monkeypatch, study, message):
    """One line naming the entry, its value and what is allowed; no mesh built."""
    built = []
    monkeypatch.setitem(sf._BUILDERS, "square",
                        lambda **kw: built.append(kw) or square_mesh(**kw))
    with pytest.raises(StudyError) as err:
        Study.from_toml(_folder(tmp_path, study=study))
    text = str(err.value)
    assert "\n" not in text and text.startswith(str(tmp_path / "study.toml") + ": ")
    assert message in text, text
    assert not built


def test_a_shipped_scene_by_name_and_the_cli(tmp_path, capsys):
    """``scene = "cryovial"`` is the shipped file, its mesh size its maxh; the CLI refuses a
    bad scene study with exit 2 and the one line."""
    run = Study(scene="cryovial", fixed={"mesh_size": 3e-3, "end_time": 1.0}).runs()[0]
    assert run.scene_path == str(sf.shipped_scenes()["cryovial"])
    assert run.inputs == {"end_time": 1.0, "mesh_size": 3e-3, "scene": "cryovial"}
    with pytest.raises(StudyError, match="mesh_size = 0: must be a number > 0 "
                                         r"\(geometry.maxh \[m\] of cryovial\)"):
        Study(scene="cryovial", fixed={"mesh_size": 0})
    path = _folder(tmp_path, study='scene = "scenes/tiny.toml"\n[fixed]\nperiod = 2.0\n')
    assert main(["study", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fixed.period: not for a scene base" in err[0]
    assert not (tmp_path / "out").exists()


def test_front_increment_axis_of_a_scene_base(tmp_path):
    """A ``front_increment`` axis over a scene file: two points whose inputs carry the
    values, each loaded with it as the step control's target change of phi (replacing the
    file's solver.front_increment); a point without it keeps the file's."""
    scene = SCENE + "[solver]\nfront_increment = 0.15\n"
    study = ('scene = "scenes/tiny.toml"\n[fixed]\nmesh_size = 4\n'
             "[axes]\nfront_increment = [0.1, 0.05]\n")
    runs = Study.from_toml(_folder(tmp_path, scene, study)).runs()
    assert [r.inputs for r in runs] == [
        {"front_increment": v, "mesh_size": 4, "scene": "scenes/tiny.toml"} for v in (0.1, 0.05)]
    assert len({r.hash for r in runs}) == 2
    for run in runs:
        phi = build_case(run.inputs, run.scene_path).scene.time_step.target_change["phi"]
        assert phi == run.inputs["front_increment"]
    plain = Study(scene=str(tmp_path / "scenes" / "tiny.toml"), fixed={"mesh_size": 4}).runs()[0]
    assert "front_increment" not in plain.inputs
    assert build_case(plain.inputs, plain.scene_path).scene.time_step.target_change["phi"] == 0.15
