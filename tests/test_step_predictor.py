"""The step predictor of the quasi-static mechanics (``TimeStepOptions.step_predictor``).

Truth: a homogeneous stretch ``u = (a t X1, 0)`` prescribed on the whole boundary of a
neo-Hookean square is the exact solution (P2 displacements hold it exactly), and it is
linear in time, so the linear extrapolation of the last two accepted steps must reproduce
it to the levels' solver error -- over unequal steps, where a wrong step ratio would miss it by
O(1) of an increment. The extrapolated level is checkpointed: a resumed run predicts what
the uninterrupted one does."""

from __future__ import annotations

import numpy as np
import pytest
from ngsolve import CoefficientFunction, GridFunction, x

import ngcryo as nc
from ngcryo import checkpoint
from ngcryo.geometry import square_mesh

L = 1e-2  #: side [m]
RATE = 0.02  #: stretch rate a [1/s]: 2 % at t = 1 s


def _scene():
    edges = "left|right|top|bottom"
    # first step dt/4, doubling after each easy step: 0.25, 0.5, 1, 1 x 0.4 s (unequal)
    steps = nc.TimeStepOptions(first_step_fraction=0.25, growth=2.0, grow_after=1)
    return nc.Scene(mesh=square_mesh(L, n=4), material=nc.representative_cases(),
                    physics=["mechanics"], end_time=1.1, dt=0.4,
                    displacement=[nc.DisplacementBC(edges, 0, lambda t: RATE * t * x),
                                  nc.DisplacementBC(edges, 1, 0.0)],
                    time_step=steps)


def _spy(sim):
    """Record (t, predicted u) each time the predictor has two levels to extrapolate."""
    block = next(b for b in sim.blocks if "u" in b.symbols)
    predict, guesses = block.predictor, []

    def spy():
        ready = sim.step_predictor.carry is not None
        predict()
        if ready:
            guesses.append((sim.time.Get(), sim.store.gf["u"].vec.FV().NumPy().copy()))

    block.predictor = spy
    return guesses


def _exact(sim, t):
    gf = GridFunction(sim.store.spaces["u"])
    gf.Interpolate(CoefficientFunction((RATE * t * x, 0.0)))
    return gf.vec.FV().NumPy()


def test_predictor_is_exact_for_a_motion_linear_in_time():
    sim = nc.Simulation(_scene())
    guesses = _spy(sim)
    sim.run()
    dts = [info.dt for info in sim.history]
    assert len(set(round(dt, 12) for dt in dts)) >= 3, dts  # unequal steps were taken
    assert len(guesses) == len(dts) - 1  # every step but the first
    # the levels are Newton solutions (round-off here: 2e-15 m); a wrong step ratio would
    # be off by a fraction of an increment, >= 2e-6 m
    scale = RATE * sim.t * L
    for t, guess in guesses:
        assert np.max(np.abs(guess - _exact(sim, t))) <= 1e-9 * scale, t


def test_predictor_level_survives_a_checkpoint(tmp_path):
    first = nc.Simulation(_scene())
    first_guesses = _spy(first)
    for info in first.steps():
        if info.step == 2:
            break
    checkpoint.save(first, tmp_path / "ck")
    resumed = nc.Simulation(_scene())
    checkpoint.load(resumed, tmp_path / "ck")
    saved, loaded = first.step_predictor.state_dict(), resumed.step_predictor.state_dict()
    assert loaded["last"] == saved["last"] == first.history[-1].dt
    np.testing.assert_array_equal(loaded["carry/u"], saved["carry/u"])
    resumed_guesses = _spy(resumed)
    next(resumed.steps())
    next(first.steps())
    (t1, g1), (t2, g2) = first_guesses[-1], resumed_guesses[-1]
    assert t1 == t2
    np.testing.assert_array_equal(g1, g2)


def test_predictor_can_be_switched_off():
    scene = _scene()
    scene.time_step = nc.TimeStepOptions(first_step_fraction=0.25, growth=2.0, grow_after=1,
                                         step_predictor=False)
    sim = nc.Simulation(scene)
    assert all(b.predictor is None for b in sim.blocks)
    with pytest.raises(ValueError, match="step_predictor"):
        nc.TimeStepOptions(step_predictor="yes")
