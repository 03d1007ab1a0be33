"""No run lost: checkpoints, resume after SIGKILL, SIGINT/SIGTERM, atomic writes.

Case I at 8 x 8 cells (dt = 0.01 s), a few tens of steps; about 30 s in all on 2 cores.

Tolerances (docs/stability.md, "No run lost"): a resumed run is not bit-for-bit the
uninterrupted one, because NGSolve's sparsecholesky gives round-off-different solutions for
the same matrix from two factorizations (two uninterrupted runs already differ by ~1e-14
relative in u, p, d). With ``reuse_factorization=False`` the resumed run agrees with the
uninterrupted one to that round-off (asserted: 1e-10 of each field's max); with the default
modified Newton the resumed run refactorizes where the uninterrupted one takes chord steps,
so they agree to the Newton tolerance (asserted: 1e-7 of each field's max at rtol 1e-9;
CLI runs with the cases' rtol 1e-4: ``CLI_TOL``).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ngcryo import Simulation, checkpoint, output
from ngcryo.case_runner import make_case, run_case
from ngcryo.scene import TimeStepOptions
from ngcryo import io as report

N, DT = 8, 0.01
ROOT = Path(__file__).resolve().parents[1]


def _scene(end_time=0.06, reuse=True, **overrides):
    scene = make_case("case1", mesh_size=N, dt=DT, end_time=end_time, **(
        {"overrides": overrides} if overrides else {})).scene
    # tight Newton in every block (not the cases' 1e-4): the comparison is then at
    # round-off level
    tight = dict(reuse_factorization=reuse, rtol=1e-9, xtol=1e-9)
    scene.newton = dataclasses.replace(scene.newton, **tight)
    scene.newton_by_field = {k: dataclasses.replace(v, **tight)
                             for k, v in scene.newton_by_field.items()}
    scene.time_step = TimeStepOptions(substep_scheme="backward-euler")  # fixed steps of DT
    return scene


def _vectors(sim) -> dict:
    out = {s: gf.vec.FV().NumPy().copy() for s, gf in sim.store.gf.items()}
    out["H"] = sim.fields["damage"].history.vec.FV().NumPy().copy()
    return out


def _relative_differences(a: dict, b: dict) -> dict:
    return {k: float(np.max(np.abs(a[k] - b[k])) / max(np.max(np.abs(a[k])), 1e-300))
            for k in a}


# -- (a) in-process round trip ----------------------------------------------------------------
@pytest.mark.parametrize("reuse, tol", [(False, 1e-10), (True, 1e-7)])
def test_round_trip_continues_like_an_uninterrupted_run(tmp_path, reuse, tol):
    """Save after step 3 of 6, load into a fresh Simulation, continue: every field (u, p, T,
    phi, d, H) equals the uninterrupted run's within tol of its max; t, step count, the
    step controller and the step history are restored exactly."""
    ref = Simulation(_scene(reuse=reuse))
    ref.run()
    first = Simulation(_scene(reuse=reuse))
    for info in first.steps():
        if info.step == 3:
            break
    checkpoint.save(first, tmp_path / "ck")
    resumed = Simulation(_scene(reuse=reuse))
    checkpoint.load(resumed, tmp_path / "ck")
    assert (resumed.t, resumed.step_count) == (first.t, 3)
    assert resumed.controller.state_dict() == first.controller.state_dict()
    assert [i.time for i in resumed.history] == [i.time for i in first.history]
    resumed.run()
    assert resumed.step_count == ref.step_count == 6
    assert resumed.t == pytest.approx(ref.t, rel=1e-15)
    diffs = _relative_differences(_vectors(ref), _vectors(resumed))
    print(f"reuse_factorization={reuse}: relative max differences {diffs}")
    assert all(d <= tol for d in diffs.values()), diffs
    assert [i.report.passes for i in resumed.history][:3] == [
        i.report.passes for i in first.history]


# -- (d) another scene ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ck")
    sim = Simulation(_scene(end_time=0.02))
    sim.run()
    checkpoint.save(sim, folder)
    return folder


@pytest.mark.parametrize("scene, match", [
    (lambda: make_case("case1", mesh_size=N + 2, dt=DT, end_time=0.02).scene, r"ndof\.T"),
    (lambda: _scene(end_time=0.02, G_c=1.0),
     r"material\.damage\.G_c: 1\.5 in the checkpoint, 1\.0 in this scene"),
    (lambda: _scene(end_time=0.04), r"end_time: 0\.02 in the checkpoint, 0\.04"),
])
def test_checkpoint_of_another_scene_is_refused(saved, scene, match):
    """Loading into a scene with another mesh, material or end time raises ValueError naming
    the mismatch, and leaves the simulation untouched (still uninitialised)."""
    sim = Simulation(scene())
    with pytest.raises(ValueError, match=match):
        checkpoint.load(sim, saved)
    assert not sim.initialised and sim.t == 0.0


def test_corrupt_or_missing_checkpoint_is_refused(saved, tmp_path):
    """No checkpoint, another format version, or arrays whose SHA-256 differs: ValueError."""
    sim = Simulation(_scene(end_time=0.02))
    with pytest.raises(ValueError, match="no checkpoint"):
        checkpoint.load(sim, tmp_path)
    meta = json.loads((saved / checkpoint.METADATA).read_text())
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / meta["arrays"]).write_bytes((saved / meta["arrays"]).read_bytes()[:-10] + b"0" * 10)
    (bad / checkpoint.METADATA).write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="corrupt"):
        checkpoint.load(sim, bad)
    (bad / checkpoint.METADATA).write_text(json.dumps({**meta, "version": 99}))
    with pytest.raises(ValueError, match="format version 99"):
        checkpoint.load(sim, bad)


# -- (e) interrupted writes -------------------------------------------------------------------
def test_interrupted_writes_leave_no_partial_file(saved, tmp_path, monkeypatch):
    """A writer that fails mid-way leaves the previous file intact (or none) and no temporary
    file: CSV, checkpoint (npz + json), and a VTK file."""
    class Boom(RuntimeError):
        pass

    def failing_column():
        yield 1.0
        yield 2.0
        raise Boom

    target = report.write_csv(tmp_path / "a.csv", {"x": [1.0, 2.0]})
    before = target.read_bytes()
    with pytest.raises(Boom):
        report.write_csv(target, {"x": failing_column()})
    with pytest.raises(Boom):
        report.write_csv(tmp_path / "new.csv", {"x": failing_column()})
    assert target.read_bytes() == before and not (tmp_path / "new.csv").exists()

    ck = tmp_path / "ck"
    sim = Simulation(_scene(end_time=0.02))
    checkpoint.load(sim, saved)
    checkpoint.save(sim, ck)
    meta_before = (ck / checkpoint.METADATA).read_bytes()
    real_savez = np.savez

    def savez_then_fail(fh, **arrays):
        real_savez(fh, **arrays)
        fh.truncate(100)
        raise Boom

    monkeypatch.setattr(np, "savez", savez_then_fail)
    sim.step_count += 1  # a new arrays file name
    with pytest.raises(Boom):
        checkpoint.save(sim, ck)
    monkeypatch.setattr(np, "savez", real_savez)
    assert (ck / checkpoint.METADATA).read_bytes() == meta_before
    assert sorted(p.name for p in ck.iterdir()) == sorted(
        [checkpoint.METADATA, json.loads(meta_before)["arrays"]])
    checkpoint.load(Simulation(_scene(end_time=0.02)), ck)  # still complete and valid

    vtk = output.VTKSeries(sim, tmp_path / "vtk")
    vtk.write(0.0)
    pvd_before = vtk.pvd.read_bytes()

    def partial_vtu(path):  # the VTU writer dying half-way through its file
        path.write_text("<VTKFile")
        raise Boom

    monkeypatch.setattr(vtk, "_write_file", partial_vtu)
    with pytest.raises(Boom):
        vtk.write(0.01)
    assert sorted(p.name for p in (tmp_path / "vtk").glob("*.vtu")) == ["fields.vtu"]
    assert vtk.pvd.read_bytes() == pvd_before and vtk.series == [(0.0, "fields.vtu")]
    assert list(vtk._staging.iterdir()) == []
    leftovers = [p for p in tmp_path.rglob(report.TEMP_GLOB)]
    assert leftovers == []


# -- run_case: overwrite, resume in process ---------------------------------------------------
def test_overwrite_removes_the_earlier_run_only(tmp_path):
    """--overwrite removes the earlier run's files (no stale VTK file of a longer run stays)
    and keeps files that are not a run's; --resume without a checkpoint is refused."""
    (tmp_path / "vtk").mkdir()
    (tmp_path / "vtk" / "fields_step00007.vtu").write_text("old run")
    (tmp_path / "summary.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="no checkpoint"):
        run_case(make_case("case1", mesh_size=N, end_time=0.02), tmp_path, resume=True,
                 progress=False)
    assert (tmp_path / "vtk" / "fields_step00007.vtu").exists()  # refused: untouched
    summary = run_case(make_case("case1", mesh_size=N, end_time=0.02), tmp_path,
                       overwrite=True, progress=False)
    assert summary["status"] == "complete"
    assert sorted(p.name for p in (tmp_path / "vtk").iterdir()) == ["fields.pvd",
                                                                   "fields.vtu"]
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert checkpoint.read_metadata(tmp_path / "checkpoint")["extra"]["complete"] is True


def _read_csv(path) -> dict:
    with open(path) as fh:
        rows = list(csv.reader(line for line in fh if not line.startswith("#")))
    return {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}


def _state_arrays(out) -> dict:
    meta = checkpoint.read_metadata(Path(out) / "checkpoint")
    with np.load(Path(out) / "checkpoint" / meta["arrays"]) as data:
        return {k: data[k] for k in data.files if k.startswith(("gf/", "H"))}


#: CLI runs (the cases' Newton rtol 1e-4): the quasi-static blocks keep their factorization
#: across steps (NewtonOptions.reuse_factorization), so after a resume they refactorize where
#: the uninterrupted run takes chord steps; both runs' fields are within the solver error of the
#: exactly solved steps -- at most 9e-7 of max d on the same steps (benchmarks/RESULTS.md,
#: "case1-solver", rtol 1e-4) -- so they agree to twice that
CLI_TOL = 2e-6


def _compare_runs(a, b, tol=1e-7):
    """Same summary (but wall times and solver counters), same profiles.csv and series.csv
    (one row per step: none lost or repeated by a resume), same VTK file list, same final
    fields (relative to each field's max)."""
    sa, sb = (json.loads((Path(o) / "summary.json").read_text()) for o in (a, b))
    skip = {"wall_time", "step_wall", "block_wall", "newton_iterations", "factorizations",
            "block_factorizations"}
    series = {"crack_energy", "elastic_energy", "frozen_fraction", "damaged_fraction"}
    for key in sa:
        if key in skip:
            continue
        if isinstance(sa[key], float):
            assert sb[key] == pytest.approx(sa[key], rel=tol, abs=1e-12), key
        elif key in series:  # {"end", "peak", "peak_time"} of series.csv
            assert sb[key] == pytest.approx(sa[key], rel=tol, abs=1e-12), key
        elif key == "provenance":  # (the commit of a working tree may move between runs)
            assert {**sb[key], "git_commit": None} == {**sa[key], "git_commit": None}, key
        else:
            assert sb[key] == sa[key], key
    for name in ("profiles.csv", "series.csv"):
        pa, pb = _read_csv(Path(a) / name), _read_csv(Path(b) / name)
        assert list(pa) == list(pb), name
        assert all(len(pa[key]) == len(pb[key]) for key in pa), name
        for key in pa:
            scale = max(np.nanmax(np.abs(pa[key])), 1e-300)
            assert np.allclose(pa[key], pb[key], rtol=0, atol=tol * scale,
                               equal_nan=True), (name, key)
    assert (Path(a) / "vtk" / "fields.pvd").read_text() == (
        Path(b) / "vtk" / "fields.pvd").read_text()
    fa, fb = _state_arrays(a), _state_arrays(b)
    diffs = _relative_differences(fa, fb)
    assert all(d <= tol for d in diffs.values()), diffs
    return diffs


def _instant_case(end_time):
    """Case I with output instants inside the short run (VTK files and profiles mid-run)."""
    case = make_case("case1", mesh_size=N, dt=DT, end_time=end_time)
    # fixed steps of DT (the step numbers below), backward-Euler substeps
    case.scene.time_step = TimeStepOptions(substep_scheme="backward-euler")
    # the paper's staggered test (on the change): the accepted passes are converged to
    # ~1e-8, so the comparison at 1e-7 sees restart errors, not the 2e-7 difference (measured)
    # that a kept vs fresh factorization leaves in a pass accepted by the contraction
    # estimate (the cases' default; the CLI tests below run it, at CLI_TOL)
    case.scene.staggered = dataclasses.replace(case.scene.staggered,
                                               contraction_estimate=False)
    case.instants = (0.0, 0.05, 0.1)
    case.scene.output_times = case.instants
    return case


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("uninterrupted")
    run_case(_instant_case(0.12), out, progress=False)
    return out


def test_run_case_resume_writes_the_same_files(uninterrupted, tmp_path, monkeypatch):
    """A run killed at step 10 (last checkpoint at step 8, a VTK file written after it) and
    resumed writes the uninterrupted run's files: the later VTK file is dropped and
    rewritten under the same name."""
    out = tmp_path / "run"
    real_save, real_write = checkpoint.save, output.VTKSeries.write
    calls = []

    def save(sim, folder, *args, **kw):
        calls.append(sim.step_count)
        return real_save(sim, folder, *args, **kw)

    def write_then_die(self, time=None):
        path = real_write(self, time)
        if time == pytest.approx(0.1):  # the t = 0.1 s file is written, its checkpoint not
            raise SystemExit("killed")
        return path

    monkeypatch.setattr(checkpoint, "save", save)
    monkeypatch.setattr(output.VTKSeries, "write", write_then_die)
    with pytest.raises(SystemExit):
        run_case(_instant_case(0.12), out, progress=False, checkpoint_every=3)
    monkeypatch.undo()
    assert calls == [3, 5, 6, 9]  # every 3rd step from the start, the instant t = 0.05 s
    assert (out / "vtk" / "fields_step00002.vtu").exists()  # written after the checkpoint
    summary = run_case(_instant_case(0.12), out, progress=False, resume=True)
    assert summary["status"] == "complete" and summary["steps"] == 12
    pvd = (out / "vtk" / "fields.pvd").read_text()
    assert "fields_step00002.vtu" in pvd
    _compare_runs(uninterrupted, out)


# -- (b), (c) real subprocesses ---------------------------------------------------------------
def _cli(*args, out, **popen):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "ngcryo", "run", "case1", *args],
                            cwd=out.parent, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **popen)


def _wait_for(predicate, proc, timeout=60.0):
    t0 = time.monotonic()
    while not predicate():
        if proc.poll() is not None:
            raise AssertionError(f"process ended early ({proc.returncode}): "
                                 f"{proc.stderr.read()}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError("timeout")
        time.sleep(0.01)


def _step_of_checkpoint(out) -> int:
    try:
        return json.loads((out / "checkpoint" / "checkpoint.json").read_text())["step_count"]
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return 0


END = 0.4  # 40 steps of 0.01 s: about 2 s of stepping


@pytest.fixture(scope="module")
def cli_uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "full"
    proc = _cli("--mesh-size", str(N), "--end-time", str(END), "--out", out.name, out=out)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    return out


def test_sigkill_then_resume_equals_uninterrupted(cli_uninterrupted, tmp_path):
    """SIGKILL a real `ngcryo run` after its third checkpoint (one per step), resume it with
    --resume: summary, profiles, VTK list and final fields equal the uninterrupted run's."""
    out = tmp_path / "killed"
    proc = _cli("--mesh-size", str(N), "--end-time", str(END), "--out", out.name,
                "--checkpoint-every", "1", out=out)
    _wait_for(lambda: _step_of_checkpoint(out) >= 3, proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    meta = checkpoint.read_metadata(out / "checkpoint")
    assert not meta["extra"]["complete"] and meta["t"] < END - 1e-9, "killed too late"
    assert not (out / "summary.json").exists()
    done = _cli("--resume", out.name, "--checkpoint-every", "1", out=out)
    _, err = done.communicate(timeout=120)
    assert done.returncode == 0, err
    diffs = _compare_runs(cli_uninterrupted, out, tol=CLI_TOL)
    print(f"killed at step {meta['step_count']}; resumed vs uninterrupted: {diffs}")


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_checkpoints_and_says_how_to_resume(cli_uninterrupted, tmp_path, sig, status):
    """SIGINT (SIGTERM) during a run: exit 130 (143) after the current step, a checkpoint, the
    outputs so far (summary status "interrupted") and the exact resume command; for SIGINT
    that command completes the run like the uninterrupted one."""
    out = tmp_path / "stopped"
    proc = _cli("--mesh-size", str(N), "--end-time", str(END), "--out", out.name, out=out)
    _wait_for(lambda: (out / "vtk" / "fields.vtu").exists(), proc)  # stepping has begun
    time.sleep(0.3)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    command = f"ngcryo run case1 --resume {out.name}"
    assert f"resume with: {command}" in err
    meta = checkpoint.read_metadata(out / "checkpoint")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["steps"] == meta["step_count"]
    assert 0 < meta["t"] < END
    assert (out / "profiles.csv").is_file() and (out / "contours.png").is_file()
    if sig == signal.SIGINT:
        done = _cli(*command.split()[3:], out=out)
        _, err = done.communicate(timeout=120)
        assert done.returncode == 0, err
        _compare_runs(cli_uninterrupted, out, tol=CLI_TOL)


def test_sigkill_then_resume_repeats_the_default_run_exactly(tmp_path):
    """Case I at its default size to t = 2 s with restart points every 5 steps: SIGKILLed
    after the checkpoint of step 10 and resumed, the run takes the uninterrupted run's steps
    and substeps and ends with its fields, profiles and series to round-off (1e-10; both
    runs drop their factorizations at every restart point, so neither carries solver
    state that a checkpoint cannot hold)."""
    args = ("--end-time", "2.0", "--checkpoint-every", "5", "--checkpoint-wall", "0")
    whole = tmp_path / "whole"
    proc = _cli(*args, "--out", whole.name, out=whole)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    out = tmp_path / "killed"
    proc = _cli(*args, "--out", out.name, out=out)
    _wait_for(lambda: _step_of_checkpoint(out) >= 10, proc, timeout=600)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert checkpoint.read_metadata(out / "checkpoint")["step_count"] in (10, 15)
    done = _cli("--resume", out.name, "--checkpoint-every", "5", "--checkpoint-wall", "0",
                out=out)
    _, err = done.communicate(timeout=600)
    assert done.returncode == 0, err
    sa, sb = (json.loads((o / "summary.json").read_text()) for o in (whole, out))
    for key in ("steps", "substeps", "passes", "retries", "newton_iterations"):
        assert sb[key] == sa[key], key
    assert sb["d_max"] == pytest.approx(sa["d_max"], rel=1e-10)
    _compare_runs(whole, out, tol=1e-10)
