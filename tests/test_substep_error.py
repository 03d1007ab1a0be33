"""Error-controlled (T, phi) substeps (``TimeStepOptions.substep_tolerance``).

Independent truths:

* the estimate of :meth:`Substepper.error` is exact for a trajectory quadratic in
  time: backward Euler's local error on ``w' = b + 2 c t`` is ``c h^2`` for any substep
  ``h`` and previous substep ``h_prev``; BDF2's (Milne's device on three earlier levels) is
  exact for a cubic: the local error of variable-step BDF2 on ``w' = b + 2 c t + 3 e t^2``
  is ``e h^2 (h + h_prev)^2 / (2 h + h_prev)`` (2 e h^3 / 3 for equal substeps), which
  follows from the scheme alone (checked here by solving one BDF2 step of that ODE);
* backward Euler with the local error held at ``tol`` per substep has a global error
  ``O(sqrt(tol))`` and needs ``O(1 / sqrt(tol))`` substeps: on linear heat conduction a
  quarter of the tolerance halves the error against a run with fixed BDF2 substeps of
  0.02 s (within 7e-8 K of one with 0.005 s substeps, 1e4x below the controlled runs'
  errors), and doubles the substeps (measured: 1.83 and 1.74); BDF2, a second-order method, has ``O(tol^(2/3))`` and
  ``O(tol^(-1/3))``: a quarter of the tolerance divides the error by 4^(2/3) = 2.5 and
  multiplies the substeps by 4^(1/3) = 1.6;
* a checkpoint carries the substep history, so a resumed run takes the uninterrupted
  run's substeps (both schemes).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from ngsolve import pi, sin, x, y

from ngcryo import Scene, Simulation, checkpoint, representative_cases
from ngcryo.geometry import square_mesh
from ngcryo.scene import TimeStepOptions
from ngcryo.solvers.newton import NewtonOptions

SIDE = 10e-3  #: [m]
T_WALL = 293.0  #: boundary temperature [K], 20 K above T_m: phi stays 1 (no freezing)
DT, END = 2.0, 20.0  #: steps of the second group (phi) and end time [s]
BASE = 0.02  #: Scene.substep: the largest substep without error control, the smallest with


def _scene(tolerance=None, substep=BASE, end_time=END, scheme="backward-euler"):
    """Heat conduction on a 12^2 square: T = T_WALL on the boundary, initially
    T_WALL + 20 K sin(pi x / L) sin(pi y / L) (decay time L^2 C_v / (2 pi^2 K_R) = 8.7 s), no
    freezing (T > T_m, phi = 1). (T) is the substepped group, phi the second one, so that
    the substeps meet only backward Euler's own time error; with ``tolerance`` they grow
    from ``substep`` up to the step DT."""
    scene = Scene(mesh=square_mesh(SIDE, n=12), material=representative_cases(),
                  physics=("thermal", "freezing"), groups=(("thermal",), ("freezing",)),
                  end_time=end_time, dt=DT, substep=substep,
                  temperature={"left|right|top|bottom": T_WALL},
                  initial={"T": T_WALL + 20.0 * sin(pi * x / SIDE) * sin(pi * y / SIDE)},
                  newton=NewtonOptions(rtol=1e-10, xtol=1e-10),
                  time_step=TimeStepOptions(substep_tolerance=tolerance or {},
                                            adapt_substeps=tolerance is not None,
                                            substep_scheme=scheme))
    return scene


def test_estimate_is_the_local_error_of_backward_euler_on_a_quadratic():
    """T(t) = a + b t + c t^2 per node: T_{n-1}, T_n exact, the new state backward Euler's
    (exact + c h^2); the estimate per unit tolerance is max |c| h^2 / tol for unequal h,
    h_prev."""
    sim = Simulation(_scene({"T": 0.5}, end_time=DT))
    sim.initialise()
    rng = np.random.default_rng(1)
    t_n, h_prev, h = 0.3, 0.004, 0.007
    n = sim.store.gf["T"].vec.size
    a, b, c = rng.normal(size=(3, n))
    w = lambda t: a + b * t + c * t * t  # noqa: E731
    sim.substepper.set_levels({"T": w(t_n - h_prev)})
    sim.store.gf_old["T"].vec.FV().NumPy()[:] = w(t_n)
    sim.store.gf["T"].vec.FV().NumPy()[:] = w(t_n + h) + c * h * h
    expected = float(np.max(np.abs(c))) * h * h / 0.5
    assert sim.substepper.error(h, h_prev) == (pytest.approx(expected, rel=1e-9), 1)


def _bdf2_step(w0, w1, f, h_prev, h):
    """One variable-step BDF2 step of w' = f(t) from w(t1 - h_prev) = w0, w(t1) = w1 to
    t1 + h (the coefficients of ``Substepper.set_time_level``)."""
    omega = h / h_prev
    a0 = (1.0 + 2.0 * omega) / (1.0 + omega)
    old = (1.0 + omega) / a0 * w1 - omega ** 2 / ((1.0 + omega) * a0) * w0
    return old + h / a0 * f


def test_estimate_is_the_local_error_of_bdf2_on_a_cubic():
    """T(t) = a + b t + c t^2 + e t^3 per node: three earlier levels exact, the new state
    one BDF2 step of T' = b + 2 c t + 3 e t^2 from the exact two last levels; its error is
    e h^2 (h + h_prev)^2 / (2 h + h_prev), which the order-2 estimate returns per unit
    tolerance for unequal h_prev2, h_prev, h (the quadratic part is integrated exactly)."""
    sim = Simulation(_scene({"T": 0.5}, end_time=DT, scheme="bdf2"))
    sim.initialise()
    rng = np.random.default_rng(2)
    t_n, h_prev2, h_prev, h = 0.3, 0.005, 0.004, 0.007
    n = sim.store.gf["T"].vec.size
    a, b, c, e = rng.normal(size=(4, n))
    w = lambda t: a + b * t + c * t * t + e * t ** 3  # noqa: E731
    sim.substepper.set_levels({"T": w(t_n - h_prev)}, {"T": w(t_n - h_prev - h_prev2)})
    sim.store.gf_old["T"].vec.FV().NumPy()[:] = w(t_n)
    t1 = t_n + h
    new = _bdf2_step(w(t_n - h_prev), w(t_n), b + 2 * c * t1 + 3 * e * t1 * t1, h_prev, h)
    local = e * h * h * (h + h_prev) ** 2 / (2 * h + h_prev)
    np.testing.assert_allclose(new - w(t1), local, rtol=1e-6, atol=1e-14)  # the scheme's
    sim.store.gf["T"].vec.FV().NumPy()[:] = new
    expected = float(np.max(np.abs(local))) / 0.5
    assert sim.substepper.error(h, h_prev, h_prev2) == (
        pytest.approx(expected, rel=1e-6), 2)


def _run(scene):
    sim = Simulation(scene)
    sim.run()
    substeps = sum(i.report.substeps for i in sim.history)
    return sim.store.gf["T"].vec.FV().NumPy().copy(), substeps


@pytest.fixture(scope="module")
def reference():
    """Fixed BDF2 substeps of BASE = 0.02 s: 6.6e-8 K from fixed 0.005 s substeps
    (measured), 1e4x below the smallest error of the controlled runs (1e-3 K)."""
    return _run(_scene(substep=BASE, scheme="bdf2"))


@pytest.mark.parametrize("scheme, tolerance, ratios", [
    ("backward-euler", 0.01, (2.0, 2.0)),
    ("bdf2", 0.001, (4 ** (2 / 3), 4 ** (1 / 3)))])
def test_global_error_falls_at_the_schemes_rate_when_the_tolerance_is_quartered(
        reference, scheme, tolerance, ratios):
    """Error ratio 4^(p/(p+1)) and substep ratio 4^(1/(p+1)) for order p (1 or 2), within
    -20 % / +30 % (backward Euler: 1.6-2.6, as before; the ramp from the first substep of
    0.02 s and the one substep per step at least are counts the tolerance does not set:
    measured 0.87x of both for BDF2).
    BDF2 at a 10x tighter tolerance: at 0.01 K its substeps reach the step (2 s) over most
    of the run, where the tolerance does not bind."""
    ref, _ = reference
    errors, counts = [], []
    for tol in (tolerance, tolerance / 4):
        T, substeps = _run(_scene({"T": tol}, scheme=scheme))
        errors.append(float(np.max(np.abs(T - ref))))
        counts.append(substeps)
    print(f"{scheme}: T errors {errors} K, substeps {counts}")
    error_ratio, count_ratio = ratios
    assert 0.8 * error_ratio <= errors[0] / errors[1] <= 1.3 * error_ratio
    assert 0.8 * count_ratio <= counts[1] / counts[0] <= 1.3 * count_ratio


@pytest.mark.parametrize("scheme", ["backward-euler", "bdf2"])
def test_resume_takes_the_uninterrupted_substeps(tmp_path, scheme):
    """Save after step 4 of 10, load into a fresh Simulation, continue: the same substeps
    (and retries) per step as the uninterrupted run, the same substep history (BDF2: also
    the level before, which its estimate uses)."""
    tol = {"T": 0.01}
    ref = Simulation(_scene(tol, scheme=scheme))
    ref.run()
    first = Simulation(_scene(tol, scheme=scheme))
    for info in first.steps():
        if info.step == 4:
            break
    checkpoint.save(first, tmp_path / "ck")
    resumed = Simulation(_scene(tol, scheme=scheme))
    checkpoint.load(resumed, tmp_path / "ck")
    saved, loaded = first.substepper.state_dict(), resumed.substepper.state_dict()
    assert loaded["last"] == saved["last"] is not None
    assert loaded["last2"] == saved["last2"]
    assert (saved["last2"] is not None) == (scheme == "bdf2")
    assert sorted(loaded) == sorted(saved)
    assert ("carry2/T" in saved) == (scheme == "bdf2")
    for key, value in saved.items():
        np.testing.assert_array_equal(loaded[key], value)
    resumed.run()
    counts = [(i.report.substeps, i.report.substep_retries) for i in resumed.history]
    assert counts == [(i.report.substeps, i.report.substep_retries) for i in ref.history]
    assert max(c for c, _ in counts) > 1  # the tolerance binds: more than one per step


def test_target_change_of_a_substepped_field_counts_the_whole_step():
    """``target_change`` on the substepped T measures the change over the step, not over
    its last substep: one step of DT = 2 s in 100 substeps of 0.02 s decays the centre's
    20 K excess by 20 (1 - exp(-2 pi^2 K_R DT / (C_v L^2))) = 4.1 K (the slowest mode,
    within the 12^2 mesh's and backward Euler's few per cent), 100x the last substep's."""
    target = 1e3  # measures only (the step is never redone for it)
    scene = dataclasses.replace(_scene(end_time=DT),
                                time_step=TimeStepOptions(target_change={"T": target},
                                                          substep_scheme="backward-euler"))
    sim = Simulation(scene)
    sim.initialise()
    start = sim.store.gf["T"].vec.FV().NumPy().copy()
    info = next(sim.steps())
    assert info.report.substeps == round(DT / BASE)
    end = sim.store.gf["T"].vec.FV().NumPy()
    measured = sim.controller.change_ratio(sim.store, sim.substepper.step_start) * target
    mat = scene.material
    rate = 2 * math.pi ** 2 * mat.thermal.K_R / (mat.thermal.C_v * SIDE ** 2)
    assert measured == pytest.approx(float(np.max(np.abs(end - start))), rel=1e-12)
    assert measured == pytest.approx(20.0 * (1.0 - math.exp(-rate * DT)), rel=0.05)
