"""History sampling inside a step (``TimeStepOptions.sample_history``).

Truths: H is a maximum over time, so taking psi_0 at more instants of the same steps can
only raise it, pointwise, and d with it; a step of one substep has no inner instant, so it
is left exactly as without sampling; the sampling leaves the fields as they were.

The scenes evaluate psi_0 pointwise from the displacement (``history_energy =
"displacement"``), which depends on (T, phi) inside a step; the default pressure evaluation
reads (T, phi) only through u and p, linear in time within a step, so its samples rarely
raise H.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ngcryo import Simulation
from ngcryo.cases import WHOLE_SQUARE, case1
from ngcryo.scene import TimeStepOptions

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.solver_options import fixed_steps  # noqa: E402


def _fixed(dt, substep, sample, n=8, end=0.2, per_substep=1):
    scene = fixed_steps(case1(n=n, dt=dt, end_time=end, **WHOLE_SQUARE).scene, substep, rtol=1e-8)
    return dataclasses.replace(scene, history_energy="displacement",
                               time_step=dataclasses.replace(
                                   scene.time_step, sample_history=sample,
                                   samples_per_substep=per_substep))


def _run(scene):
    sim = Simulation(scene)
    H = []
    for _ in sim.steps():
        H.append(sim.fields["damage"].history.vec.FV().NumPy().copy())
    return sim, H


def test_sampling_endpoints_and_inner_instants():
    """In a third step of 0.05 s (substeps 0.01 s), solved but not accepted: a sample at
    theta = 1 with the step's end values, or at theta = 0 with its start values (psi_0 of
    the last step's end, already in H_old), leaves H as without samples, to rounding; the
    substeps' own samples raise H somewhere and lower it nowhere (a maximum over more
    instants of the same displacement path)."""
    sim = Simulation(_fixed(0.05, 0.01, True))
    steps = sim.steps()
    next(steps)
    next(steps)
    sim.try_step(0.05)  # the third step, not accepted: gf_old, H_old are the second's
    store, damage = sim.store, sim.fields["damage"]
    end = {s: store.gf[s].vec.FV().NumPy().copy() for s in ("T", "phi")}
    start = {s: sim.substepper.step_start[s].FV().NumPy().copy() for s in ("T", "phi")}
    inner = sim.ctx.extras["history_samples"]
    assert [round(theta, 12) for theta, _ in inner] == [0.2, 0.4, 0.6, 0.8]

    def history(samples):
        damage.restore_history()
        damage.update_history(damage.psi0, store, samples)
        return damage.history.vec.FV().NumPy().copy()

    plain = history(None)
    scale = float(np.max(plain))
    np.testing.assert_allclose(history([(1.0, end)]), plain, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(history([(0.0, start)]), plain, rtol=0, atol=1e-12 * scale)
    sampled = history(inner)
    assert np.all(sampled >= plain) and float(np.max(sampled - plain)) > 1e-6 * scale


def test_samples_inside_substeps():
    """samples_per_substep = 4 in the step 0.40-0.45 s (16^2, substeps 0.01 s, the front
    through the first elements), solved but not accepted. Its instants nest: every 4th is a
    substep end (m = 1), every 2nd a substep end or midpoint (m = 2), all four substep ends
    inside the step; a quarter-point is the mean of its neighbours (T, phi linear in time
    between levels). H, a maximum over more instants of the same path, is raised somewhere
    (psi_0 peaks inside a substep where the front passes) and lowered nowhere by each
    refinement."""
    sim = Simulation(_fixed(0.05, 0.01, True, n=16, end=1.0, per_substep=4))
    steps = sim.steps()
    for _ in range(8):
        next(steps)
    assert sim.t == pytest.approx(0.4)
    sim.try_step(0.05)
    store, damage = sim.store, sim.fields["damage"]
    samples = sim.ctx.extras["history_samples"]
    assert [round(t, 12) for t, _ in samples] == [round(0.05 * k, 12) for k in range(1, 20)]
    for (_, before), (_, mid), (_, after) in zip(samples[1::2], samples[2::2], samples[3::2]):
        for sym in ("T", "phi"):
            np.testing.assert_allclose(mid[sym], 0.5 * (before[sym] + after[sym]),
                                       rtol=1e-14, atol=1e-12)

    def history(subset):
        damage.restore_history()
        damage.update_history(damage.psi0, store, subset)
        return damage.history.vec.FV().NumPy().copy()

    h1, h2, h4 = history(samples[3::4]), history(samples[1::2]), history(samples)
    scale = float(np.max(h1))
    for coarse, fine in ((h1, h2), (h2, h4)):
        assert np.all(fine >= coarse) and float(np.max(fine - coarse)) > 1e-3 * scale


def test_a_step_of_one_substep_is_not_sampled():
    """dt = substep: no instant inside a step, the run equals the unsampled one exactly."""
    a, _ = _run(_fixed(0.02, 0.02, False, end=0.1))
    b, _ = _run(_fixed(0.02, 0.02, True, end=0.1))
    for s in ("T", "phi", "u", "d"):
        np.testing.assert_array_equal(a.store.gf[s].vec.FV().NumPy(),
                                      b.store.gf[s].vec.FV().NumPy())


def test_sampling_restores_the_fields():
    """update_history with samples returns u, T, phi exactly as they were."""
    sim = Simulation(_fixed(0.05, 0.01, True))
    steps = sim.steps()
    next(steps)
    next(steps)
    store, damage = sim.store, sim.fields["damage"]
    before = {s: store.gf[s].vec.FV().NumPy().copy() for s in ("u", "T", "phi")}
    samples = [(0.5, {"T": before["T"] + 10.0, "phi": np.clip(before["phi"] - 0.3, 0, 1)})]
    damage.update_history(damage.psi0, store, samples)
    for s, v in before.items():
        np.testing.assert_array_equal(store.gf[s].vec.FV().NumPy(), v)


def test_sample_history_needs_substeps():
    scene = dataclasses.replace(case1(n=2, end_time=0.1, **WHOLE_SQUARE).scene, substep=None,
                                time_step=TimeStepOptions(sample_history=True))
    with pytest.raises(ValueError, match=r"sample_history = True needs multirate substeps"):
        scene.validate()
    with pytest.raises(ValueError, match=r"TimeStepOptions\.sample_history"):
        TimeStepOptions(sample_history=1)
    for bad in (0, 17, 1.5, True):
        with pytest.raises(ValueError, match=r"TimeStepOptions\.samples_per_substep = "):
            TimeStepOptions(sample_history=True, samples_per_substep=bad)
    with pytest.raises(ValueError, match=r"samples_per_substep = 2 needs sample_history"):
        TimeStepOptions(samples_per_substep=2)
