"""Parameter studies (ngcryo.study): validation before any run, stable hashes, a real Dask
LocalCluster, resume without recomputing, a killed worker and a killed study losing no
finished row, a failed run recorded while the others finish, the threshold search.

Every run is Case I at n = 8 and a few steps of dt = 0.02 s (< 1 s each)."""

import hashlib
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from ngcryo.cases import THERMAL_SUBSTEP
from ngcryo.cli import main
from ngcryo.study import (HASH_SCHEMA, ResultsTable, Study, StudyError, build_case,
                          cooling_ramp,
                          load_results, resolved_inputs, run_hash)

TINY = {"mesh_size": 8, "dt": 0.02, "end_time": 0.1}


def _toml(tmp_path, text, name="study.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _data_lines(path):
    if not path.exists():
        return []
    return path.read_text().splitlines()[1:]


# -- validation ------------------------------------------------------------------------------
BAD = [
    ('nmae = "x"\n', r"unknown key 'nmae' \(did you mean 'name'\?\)"),
    ('case = "case9"\n', r"case = 'case9': not a case; allowed: case1, case2, case3, case4"),
    ("[axes]\nGc = [1.0]\n", r"axes.Gc: unknown parameter 'Gc' \(did you mean 'G_c'\?\)"),
    ("[axes]\nG_c = []\n", r"axes.G_c = \[\]: an axis needs at least one value"),
    ("[axes]\nG_c = 1.0\n", r"axes.G_c = 1.0: must be a list"),
    ('[axes]\nG_c = [1.0, "big"]\n', r"axes.G_c = 'big' \(str\): must be a finite real number"),
    ('[fixed]\nmesh_size = "fine"\n', r"fixed.mesh_size = 'fine': must be an integer >= 2"),
    ("[fixed]\nmesh_size = 12.5\n", r"fixed.mesh_size = 12.5: must be an integer >= 2"),
    ("[fixed]\nG_c = -1.0\n", r"DamageParameters.G_c = -1.0: must be > 0"),
    ("[fixed]\ndt = 0\n", r"fixed.dt = 0.0: must be > 0"),
    ("[fixed]\nsubstep = -0.01\n", r"fixed.substep = -0.01: must be > 0"),
    ("[axes]\ndamage_increment = [0.001, 2.0]\n",
     r"axes.damage_increment = 2.0: must be in \(0, 1\]"),
    ("[axes]\nfront_increment = [0.1, 1.5]\n",
     r"axes.front_increment = 1.5: must be in \(0, 1\]"),
    ('[fixed]\nfront_increment = "fine"\n',
     r"fixed.front_increment = 'fine' \(str\): must be a finite real number"),
    ('case = "case3"\n[fixed]\ncooling_rate = 10.0\n',
     r"cooling_rate applies to case1, case2 only, not to case3"),
    ("[fixed]\nT_cold = 200.0\n", r"need cooling_rate"),
    ("[fixed]\nG_c = 1.0\n[axes]\nG_c = [1.0]\n", r"both in fixed and in axes"),
    ("[metrics]\ndamage_threshold = 1.5\n", r"metrics.damage_threshold = 1.5: must be a number"),
    ("[metrics]\nfreeze_measure = \"median\"\n", r"allowed: mean, max, min"),
    ('[search]\naxis = "cooling_rate"\nmetric = "d_maximum"\nbelow = 0.2\nbracket = [1.0, 10.0]\n',
     r"search.metric = 'd_maximum': allowed: d_max"),
    ('[search]\naxis = "cooling_rate"\nmetric = "d_max"\nbelow = 0.2\n',
     r"search.bracket is missing"),
    ("[axes\nG_c = [1.0]\n", r"not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m[:30] for _, m in BAD])
def test_bad_study_file_is_refused_before_any_run(tmp_path, text, message):
    """Unknown keys, wrong types, empty axes, nonexistent cases, out-of-range values: a
    StudyError naming the entry, its value and what is allowed."""
    with pytest.raises(StudyError, match=message):
        Study.from_toml(_toml(tmp_path, text))


def test_cli_exits_2_with_the_message(tmp_path, capsys):
    path = _toml(tmp_path, "[axes]\nG_c = []\n")
    assert main(["study", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "axes.G_c = []: an axis needs at least one value" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    assert main(["study", str(tmp_path / "missing.toml")]) == 2
    assert "does not exist" in capsys.readouterr().err


# -- hashes ----------------------------------------------------------------------------------
def test_hash_is_stable_and_covers_the_inputs(tmp_path):
    """Key order and 1 vs 1.0 do not change a run's hash; any input or metric option does.
    The hash is SHA-256 of the sorted compact JSON of inputs, metric options and what they
    resolve to (material, solver defaults), and a fresh interpreter computes the same."""
    a = Study.from_toml(_toml(tmp_path, "[fixed]\nmesh_size = 8\nG_c = 1\nend_time = 0.1\n",
                              "a.toml"))
    b = Study.from_toml(_toml(tmp_path, "[fixed]\nend_time = 0.1\nG_c = 1.0\nmesh_size = 8.0\n",
                              "b.toml"))
    (ra,), (rb,) = a.runs(), b.runs()
    assert ra.hash == rb.hash and ra.inputs == rb.inputs
    # the case's default is filled in (None: the case's own default largest step)
    assert "dt" in ra.inputs and (ra.inputs["dt"] is None or ra.inputs["dt"] > 0)
    payload = {"inputs": ra.inputs, "metrics": ra.metrics,
               "resolved": resolved_inputs(ra.inputs), "schema": HASH_SCHEMA}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    assert ra.hash == hashlib.sha256(text.encode()).hexdigest()[:16]
    other = Study("case1", fixed={"mesh_size": 8, "G_c": 1.0, "end_time": 0.2}).runs()[0]
    metric = Study("case1", fixed={"mesh_size": 8, "G_c": 1.0, "end_time": 0.1},
                   metrics={"damage_threshold": 0.4}).runs()[0]
    assert len({ra.hash, other.hash, metric.hash}) == 3
    code = ("from ngcryo.study import Study; print(Study('case1', fixed={'G_c': 1, "
            "'end_time': 0.1, 'mesh_size': 8}).runs()[0].hash)")
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout.strip()
    assert out == ra.hash
    assert run_hash(ra.inputs, ra.metrics) == ra.hash


def test_hash_follows_the_resolved_defaults_not_the_version(monkeypatch):
    """ngcryo shall re-run a study point when a default that decides it changes (the cases'
    solver defaults, the case's material), and keep it across a version that changes none:
    the hash covers the resolved inputs, not the version string."""
    import dataclasses

    import ngcryo
    import ngcryo.study as study_module

    run = Study("case1", fixed={"mesh_size": 8, "end_time": 0.1}).runs()[0]
    monkeypatch.setattr(ngcryo, "__version__", "99.0")
    monkeypatch.setattr(study_module, "__version__", "99.0")
    assert run_hash(run.inputs, run.metrics) == run.hash
    changed = dataclasses.replace(study_module.DEFAULTS, damage_increment=0.0025)
    monkeypatch.setattr(study_module, "DEFAULTS", changed)
    assert run_hash(run.inputs, run.metrics) != run.hash
    monkeypatch.undo()
    case3 = Study("case3", fixed={"end_time": 0.1}).runs()[0]
    assert resolved_inputs(case3.inputs)["material"]["freezing"]["beta"] == 8e-3


def test_results_are_read_with_their_column_types(tmp_path):
    """A hash of digits (or digits and one e) stays text when the table is read back; the
    counts are ints, the metrics floats, an empty cell None."""
    from ngcryo.study import ResultsTable

    columns = ["hash", "status", "error", "case", "mesh_size", "d_max", "steps"]
    with ResultsTable(tmp_path / "results.csv", columns) as table:
        table.append({"hash": "1234567890123456", "status": "ok", "error": "", "case": "case1",
                      "mesh_size": 8, "d_max": 0.25, "steps": 12})
        table.append({"hash": "12345e6789012345", "status": "failed", "error": "true",
                      "case": "case3", "mesh_size": 0.0005, "d_max": None, "steps": None})
    rows = load_results(tmp_path)
    assert [r["hash"] for r in rows] == ["1234567890123456", "12345e6789012345"]
    assert rows[0]["steps"] == 12 and isinstance(rows[0]["steps"], int)
    assert rows[0]["mesh_size"] == 8 and rows[1]["mesh_size"] == 0.0005
    assert rows[1]["error"] == "true" and rows[1]["d_max"] is None


def test_study_plots_does_not_import_the_study():
    """study_plots reads the table through ngcryo.io.table: no import cycle with study."""
    import ast

    import ngcryo.study_plots as sp

    tree = ast.parse(Path(sp.__file__).read_text())
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert "study" not in imported and "ngcryo.study" not in imported


def test_cooling_ramp_and_boundary_temperature():
    """273 K -> 193 K at 10 K/s after a 1 s hold; case1 takes it as its boundary value."""
    from ngcryo.cases import case1

    f = cooling_ramp(273.0, 193.0, 10.0, hold_time=1.0)
    assert [f(t) for t in (0.0, 1.0, 5.0, 9.0, 100.0)] == [273.0, 273.0, 233.0, 193.0, 193.0]
    scene = case1(n=4, end_time=0.1, boundary_temperature=f).scene
    assert list(scene.temperature.values()) == [f]
    assert list(case1(n=4, end_time=0.1).scene.temperature.values()) == [193.0]


def test_torn_last_line_is_dropped(tmp_path):
    """A line torn by a kill during its own write is dropped (that run is redone); the rows
    before it stay, and later appends start on a fresh line."""
    path = tmp_path / "results.csv"
    path.write_text("hash,status,x\naaa,ok,1.5\nbbb,o")
    cols = ["hash", "status", "x"]
    with ResultsTable(path, cols) as table:
        assert [r["hash"] for r in table.rows] == ["aaa"]
        table.append({"hash": "ccc", "status": "ok", "x": 2.0})
        with pytest.raises(StudyError, match="another running study"):
            ResultsTable(path, cols).__enter__()
    assert path.read_text() == "hash,status,x\naaa,ok,1.5\nccc,ok,2.0\n"


# -- a real Dask LocalCluster ----------------------------------------------------------------
@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_2x2_study_on_a_local_cluster_then_resume(client, tmp_path):
    """A 2x2 grid runs on 2 Dask worker processes (1 thread each); a second run of the same
    study executes nothing and leaves the table byte for byte."""
    study = Study("case1", fixed=TINY, axes={"cooling_rate": [200.0, 2000.0],
                                              "G_c": [1.0, 1.5]})
    out = tmp_path / "out"
    report = study.run(out, client=client, progress=False)
    assert (report.runs, report.executed, report.ok, report.failed) == (4, 4, 4, 0)
    rows = load_results(out)
    assert sorted(r["hash"] for r in rows) == sorted(r.hash for r in study.runs())
    for r in rows:
        assert r["status"] == "ok" and r["error"] is None and r["threads"] == 1
        assert 0.0 <= r["d_max"] <= 1.0 and 0.0 <= r["damaged_fraction"] <= 1.0
        # dt = 0.02 s is the largest step: at least 5 steps (the damage control adds more)
        assert r["P11_abs_max"] > 0 and r["steps"] >= 5 and r["sim_time"] == pytest.approx(0.1)
        assert 193.0 - 1e-6 <= r["T_min"] <= 273.0
    # the faster ramp has the boundary colder at t = 0.1 s
    t_min = {(r["cooling_rate"], r["G_c"]): r["T_min"] for r in rows}
    assert t_min[(2000.0, 1.0)] < t_min[(200.0, 1.0)]
    assert set(client.run(lambda: os.environ.get("OMP_NUM_THREADS")).values()) == {"1"}
    before = (out / "results.csv").read_bytes()
    again = study.run(out, client=client, progress=False)
    assert (again.skipped, again.executed) == (4, 0)
    assert (out / "results.csv").read_bytes() == before
    assert (out / "d_max.png").stat().st_size > 1000


def test_failed_run_is_recorded_and_the_others_finish(client, tmp_path):
    """dt = 0.5 s > end_time = 0.1 s is refused by the scene in that run only."""
    study = Study("case1", fixed={"mesh_size": 8, "end_time": 0.1}, axes={"dt": [0.02, 0.5]})
    out = tmp_path / "out"
    report = study.run(out, client=client, progress=False)
    assert (report.ok, report.failed) == (1, 1)
    rows = {r["dt"]: r for r in load_results(out)}
    assert rows[0.02]["status"] == "ok" and rows[0.02]["d_max"] is not None
    assert rows[0.5]["status"] == "failed" and rows[0.5]["d_max"] is None
    assert "dt = 0.5: must not exceed end_time = 0.1" in rows[0.5]["error"]
    assert study.run(out, client=client, progress=False, retry_failed=False).executed == 0
    retry = study.run(out, client=client, progress=False)
    assert (retry.executed, retry.failed) == (1, 1)


def test_killed_worker_loses_no_finished_row(client, tmp_path):
    """SIGKILL of a worker process that is running a task, after the first row landed: the
    rows written before are untouched, Dask reruns the lost task, every run ends ok."""
    study = Study("case1", fixed={"mesh_size": 8, "dt": 0.02},
                  axes={"end_time": [0.1, 0.6, 0.8, 1.0, 1.2]})
    out = tmp_path / "out"
    result = []
    worker = threading.Thread(target=lambda: result.append(
        study.run(out, client=client, progress=False, plots=False)))
    worker.start()
    deadline = time.monotonic() + 120
    while not _data_lines(out / "results.csv") and time.monotonic() < deadline:
        time.sleep(0.02)
    before = _data_lines(out / "results.csv")
    assert before, "no row within 120 s"
    busy = [w for w, keys in client.processing().items() if keys]
    assert busy, "no task in flight to interrupt"
    pids = client.run(os.getpid, workers=busy[:1])
    os.kill(next(iter(pids.values())), signal.SIGKILL)
    worker.join(timeout=240)
    assert not worker.is_alive()
    after = _data_lines(out / "results.csv")
    assert after[:len(before)] == before
    assert result[0].ok == 5 and result[0].failed == 0
    assert len({line.split(",")[0] for line in after}) == len(after) == 5


def test_threshold_search(client, tmp_path):
    """Largest end_time with sim_time < 0.15 s (sim_time = end_time: an exactly known
    answer), 2 points per round; a repeated search reuses every evaluation."""
    study = Study("case1", fixed={"mesh_size": 8, "dt": 0.02},
                  search={"axis": "end_time", "metric": "sim_time", "below": 0.15,
                          "bracket": [0.04, 0.4], "points": 2, "rtol": 0.2})
    out = tmp_path / "out"
    report = study.run(out, client=client, progress=False)
    s = json.loads((out / "search.json").read_text())
    assert s["answer"] < 0.15 <= s["first_failing"]
    assert (s["first_failing"] - s["answer"]) / s["first_failing"] <= 0.2
    assert s["monotone"] and not s["note"] and len(s["rounds"]) >= 2
    assert report.executed == s["evaluations"] == len(load_results(out))
    assert (out / "search.png").stat().st_size > 1000
    again = study.run(out, client=client, progress=False, plots=False)
    assert again.executed == 0 and again.search["answer"] == s["answer"]


# -- the local process pool: a killed study resumes -----------------------------------------
def test_killed_study_resumes_without_recomputing(tmp_path):
    """``ngcryo study`` (2 local processes) is SIGKILLed with its workers after its first
    row; the restarted study keeps the finished rows, runs only the rest, and completes."""
    path = _toml(tmp_path, 'case = "case1"\n[fixed]\nmesh_size = 8\ndt = 0.02\n'
                           "[axes]\nend_time = [0.1, 0.6, 0.8, 1.0]\n")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "ngcryo", "study", str(path), "--out",
                             str(out), "--workers", "2"], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not _data_lines(out / "results.csv") and time.monotonic() < deadline:
            assert proc.poll() is None, "the study ended before it could be killed"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    before = _data_lines(out / "results.csv")
    assert 1 <= len(before) < 4
    report = Study.from_toml(path).run(out, workers=2, progress=False, plots=False)
    assert report.skipped == len(before) and report.executed == 4 - len(before)
    after = _data_lines(out / "results.csv")
    assert after[:len(before)] == before and len(after) == 4
    assert all(r["status"] == "ok" for r in load_results(out))


def test_plot_metric(tmp_path):
    from ngcryo.study_plots import plot_metric

    rows = [{"hash": str(k), "status": "ok", "cooling_rate": r, "G_c": g, "d_max": 0.1 * k}
            for k, (r, g) in enumerate([(1.0, 1.0), (10.0, 1.0), (1.0, 2.0), (10.0, 2.0)])]
    rows.append({"hash": "x", "status": "failed", "cooling_rate": 5.0, "G_c": 1.0})
    fig = plot_metric(rows, "cooling_rate", "d_max", hue="G_c", threshold=0.2,
                      path=tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 1000
    assert "1 failed" in fig.axes[0].get_title()
    with pytest.raises(ValueError, match="no ok run"):
        plot_metric(rows, "cooling_rate", "freeze_time")


def test_time_resolution_is_a_run_input_only_when_given(tmp_path):
    """``substep`` / ``damage_increment`` reach the scene; a study without them keeps the
    hash it had before they existed (they are not filled in as defaults)."""
    plain = Study("case1", fixed={"mesh_size": 4, "end_time": 0.1}).runs()[0]
    assert "substep" not in plain.inputs and "damage_increment" not in plain.inputs
    fine = Study("case1", fixed={"mesh_size": 4, "end_time": 0.1, "substep": 0.005,
                                 "damage_increment": 0.001}).runs()[0]
    assert fine.hash != plain.hash
    scene = build_case(fine.inputs).scene
    assert scene.substep == 0.005 and scene.time_step.target_change["d"] == 0.001
    assert build_case(plain.inputs).scene.substep == THERMAL_SUBSTEP  # the case's default


def test_front_increment_axis_reaches_the_step_control():
    """A ``front_increment`` axis of two values: two points whose inputs carry them and
    whose cases' step control has them as the target change of phi; without it the input
    is absent and the case keeps the recipe's 0.2."""
    from ngcryo.cases import FRONT_INCREMENT

    runs = Study("case1", fixed={"mesh_size": 4, "end_time": 0.1},
                 axes={"front_increment": [0.1, 0.05]}).runs()
    assert [r.inputs["front_increment"] for r in runs] == [0.1, 0.05]
    assert len({r.hash for r in runs}) == 2
    for run in runs:
        phi = build_case(run.inputs).scene.time_step.target_change["phi"]
        assert phi == run.inputs["front_increment"]
    plain = Study("case1", fixed={"mesh_size": 4, "end_time": 0.1}).runs()[0]
    assert "front_increment" not in plain.inputs
    assert build_case(plain.inputs).scene.time_step.target_change["phi"] == FRONT_INCREMENT
