"""BDF2 substeps of the (T, phi) block (``TimeStepOptions.substep_scheme = "bdf2"``).

Independent truths:

* the variable-step BDF2 difference (a0 w - a1 w_n + a2 w_{n-1}) / h is exact for any
  trajectory quadratic in time, for any ratio of substeps (Taylor: its error is O(h^2 w'''));
* on linear heat conduction the error against a run with 32x shorter substeps falls
  fourfold per halving of the substep (order 2; backward Euler's twofold, order 1);
* a checkpoint carries the two-level history, so a resumed run repeats the uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from ngsolve import GridFunction

from ngcryo import Simulation, checkpoint
from ngcryo.scene import TimeStepOptions

sys.path.insert(0, str(Path(__file__).parent))
from test_substep_error import _scene as _heat_scene  # noqa: E402


def _scene(scheme, substep, end_time=10.0):
    scene = _heat_scene(substep=substep, end_time=end_time)
    return dataclasses.replace(scene, time_step=dataclasses.replace(
        scene.time_step, substep_scheme=scheme))


def _final_T(scheme, substep, end_time=10.0):
    sim = Simulation(_scene(scheme, substep, end_time))
    sim.run()
    return sim, sim.store.gf["T"].vec.FV().NumPy().copy()


@pytest.mark.parametrize("h, h_prev", [(0.007, 0.004), (0.003, 0.009), (0.005, 0.005)])
def test_bdf2_difference_is_exact_for_a_quadratic(h, h_prev):
    """T(t) = a + b t + c t^2 per node at t_n - h_prev and t_n: (T(t_n + h) - T_old) / dt,
    with the old level and dt of ``Substepper.set_time_level``, equals T'(t_n + h) =
    b + 2 c (t_n + h) to rounding."""
    sim = Simulation(_scene("bdf2", 0.02, end_time=2.0))
    sim.initialise()
    rng = np.random.default_rng(2)
    n = sim.store.gf["T"].vec.size
    a, b, c = rng.normal(size=(3, n))
    t_n = 0.3
    w = lambda t: a + b * t + c * t * t  # noqa: E731
    sim.substepper.set_levels({"T": w(t_n - h_prev)})
    sim.store.gf_old["T"].vec.FV().NumPy()[:] = w(t_n)
    sim.substepper.set_time_level(h, h_prev)
    old = GridFunction(sim.store.spaces["T"])
    old.Set(sim.store.state(old=True)["T"])  # P1 nodal interpolation of the combination
    derivative = (w(t_n + h) - old.vec.FV().NumPy()) / sim.dt.Get()
    np.testing.assert_allclose(derivative, b + 2 * c * (t_n + h), rtol=1e-8, atol=1e-8)


def test_bdf2_converges_at_second_order_on_heat_conduction():
    """max |T - T_ref| at 10 s, substeps 0.4, 0.2, 0.1 s against 0.0125 s (BDF2): observed
    order of BDF2 >= 1.8 (measured 2.02, 2.01), of backward Euler 0.9-1.1 (0.99, 0.99), and
    BDF2 at 0.4 s beats backward Euler at 0.1 s (measured 5.1e-3 against 4.1e-2 K)."""
    _, ref = _final_T("bdf2", 0.0125)
    errors = {}
    for scheme in ("backward-euler", "bdf2"):
        errors[scheme] = [float(np.max(np.abs(_final_T(scheme, h)[1] - ref)))
                          for h in (0.4, 0.2, 0.1)]
    print("errors [K]:", errors)
    orders = {s: [math.log2(x / y) for x, y in zip(e, e[1:])] for s, e in errors.items()}
    assert min(orders["bdf2"]) >= 1.8, orders
    assert all(0.9 <= o <= 1.1 for o in orders["backward-euler"]), orders
    assert errors["bdf2"][0] < errors["backward-euler"][-1]


def test_bdf2_resume_repeats_the_uninterrupted_run(tmp_path):
    """Save after step 2 of 5, load into a fresh Simulation, continue: the same substeps and
    final T as the uninterrupted run (the carried level w_{n-1} is in the checkpoint)."""
    ref, T_ref = _final_T("bdf2", 0.1)
    first = Simulation(_scene("bdf2", 0.1))
    for info in first.steps():
        if info.step == 2:
            break
    checkpoint.save(first, tmp_path / "ck")
    resumed = Simulation(_scene("bdf2", 0.1))
    checkpoint.load(resumed, tmp_path / "ck")
    assert resumed.substepper.last == first.substepper.last is not None
    resumed.run()
    assert [i.report.substeps for i in resumed.history] == [i.report.substeps
                                                            for i in ref.history]
    np.testing.assert_allclose(resumed.store.gf["T"].vec.FV().NumPy(), T_ref, rtol=1e-10)
    # without the carried level the first substep after the resume is backward Euler
    resumed_without = Simulation(_scene("bdf2", 0.1))
    checkpoint.load(resumed_without, tmp_path / "ck")
    resumed_without.substepper.last = None
    resumed_without.run()
    assert np.max(np.abs(resumed_without.store.gf["T"].vec.FV().NumPy() - T_ref)) > 1e-8


def test_bad_substep_scheme_is_refused():
    with pytest.raises(ValueError, match=r"TimeStepOptions\.substep_scheme = 'bdf3': allowed "
                                         r"\['backward-euler', 'bdf2'\]"):
        TimeStepOptions(substep_scheme="bdf3")
    scene = dataclasses.replace(_scene("bdf2", 0.02), substep=None,
                                groups=(("thermal", "freezing"),))
    scene.validate()  # (the default scheme: without substeps it does not apply)
