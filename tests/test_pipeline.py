"""The run loop and its outputs (ngcryo.pipeline).

ngcryo shall drive every output of a run from one loop: each output is told when the run
starts, after every accepted step (with whether the step ends at an output instant), when
it fails and when it ends, and an output can stop the run. A new output is a small class
attached to the loop; no solver code changes.
"""

from __future__ import annotations

import pytest

from ngcryo import Scene, Simulation, representative_cases
from ngcryo import pipeline as pl
from ngcryo.geometry import square_mesh


def _scene(end_time=4.0, dt=1.0, output_times=(0.0, 2.0)):
    """Thermal-only square, 4 x 4, cooled from the left: a few cheap steps."""
    return Scene(mesh=square_mesh(10e-3, n=4), material=representative_cases(),
                 physics=("thermal",), end_time=end_time, dt=dt, output_times=output_times,
                 temperature={"left": 250.0}, initial={"T": 273.0})


class Recorder(pl.Output):
    """Every hook call, in order."""

    key = "recorder"

    def __init__(self):
        self.calls = []

    def setup(self, loop):
        self.calls.append(("setup", loop.sim.t))

    def start(self, loop):
        self.calls.append(("start", loop.sim.t))

    def step(self, loop, info):
        self.calls.append(("step", info.time, loop.at_output))

    def close(self, loop):
        self.calls.append(("close",))

    def finish(self, loop):
        self.calls.append(("finish", loop.complete))


def test_outputs_see_start_every_step_the_output_instants_and_the_end():
    """setup and start come once before the first step, each accepted step is reported with
    its output-instant flag (t = 2 s is one, the end is not unless listed), then close and
    finish with the run complete."""
    rec = Recorder()
    loop = pl.RunLoop(Simulation(_scene()), [rec]).run()
    assert rec.calls[:2] == [("setup", 0.0), ("start", 0.0)]
    steps = [c for c in rec.calls if c[0] == "step"]
    assert [c[1] for c in steps] == pytest.approx([1.0, 2.0, 3.0, 4.0])
    assert [c[2] for c in steps] == [False, True, False, False]
    assert rec.calls[-2:] == [("close",), ("finish", True)]
    assert loop.complete and loop.failure is None and not loop.stopped


def test_an_output_can_stop_the_run():
    """A step hook that returns True ends the loop after that step: the run is stopped,
    not complete, and finish is still called."""
    rec = Recorder()
    stop = pl.Callback(lambda loop, info: info.time >= 2.0 - 1e-12)
    loop = pl.RunLoop(Simulation(_scene()), [rec, stop]).run()
    assert [c[1] for c in rec.calls if c[0] == "step"] == pytest.approx([1.0, 2.0])
    assert loop.stopped and not loop.complete
    assert rec.calls[-1] == ("finish", False)


def test_given_instants_override_the_scene_and_callbacks_filter_on_them():
    """``instants`` decides the output flag; ``Callback(at_output_only=True)`` runs only
    there."""
    seen = []
    loop = pl.RunLoop(Simulation(_scene(output_times=(0.0, 1.0, 3.0))),
                      [pl.Callback(lambda loop, info: seen.append(info.time),
                                   at_output_only=True)], instants=(3.0,))
    loop.run()
    assert seen == pytest.approx([3.0])


def test_checkpoint_payload_collects_each_outputs_state_under_its_key():
    """Outputs with a key contribute arrays under ``key/name`` and extra under ``key``."""

    class Stateful(pl.Output):
        key = "mine"

        def checkpoint_arrays(self):
            return {"a": [1.0]}

        def checkpoint_extra(self):
            return {"n": 1}

    loop = pl.RunLoop(Simulation(_scene()), [Stateful(), pl.Callback(lambda *a: None)])
    arrays, extra = loop.checkpoint_payload()
    assert arrays == {"mine/a": [1.0]} and extra == {"mine": {"n": 1}}


def test_one_warning_when_pardiso_is_missing(monkeypatch, caplog):
    """Without MKL's pardiso ngcryo shall say so once per process (the solves fall back to
    umfpack/sparsecholesky), not at every run."""
    from ngcryo import case_runner
    from ngcryo.solvers import block

    monkeypatch.setattr(block, "_PARDISO", False)
    monkeypatch.setattr(case_runner, "_PARDISO_CHECKED", False)
    with caplog.at_level("WARNING", logger="ngcryo"):
        assert case_runner.warn_without_pardiso() is False
        assert case_runner.warn_without_pardiso() is False
    warnings = [r for r in caplog.records if "pardiso" in r.getMessage()]
    assert len(warnings) == 1 and warnings[0].levelname == "WARNING"
