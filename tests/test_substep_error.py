"""Error-controlled (T, phi) substeps (``TimeStepOptions.substep_tolerance``).

Independent truths:

* the estimate of :meth:`Simulation._substep_error` is exact for a trajectory quadratic in
  time: backward Euler's local error on ``w' = b + 2 c t`` is ``c h^2`` for any substep
  ``h`` and previous substep ``h_prev``;
* backward Euler with the local error held at ``tol`` per substep has a global error
  ``O(sqrt(tol))`` and needs ``O(1 / sqrt(tol))`` substeps: on linear heat conduction a
  quarter of the tolerance halves the error against a run with fixed substeps of 0.005 s
  (80x shorter than the controlled ones on average), and doubles the substeps (measured:
  1.83 and 1.74);
* a checkpoint carries the substep history, so a resumed run takes the uninterrupted
  run's substeps.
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


def _scene(tolerance=None, substep=BASE, end_time=END):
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
                                            adapt_substeps=tolerance is not None))
    return scene


def test_estimate_is_the_local_error_of_backward_euler_on_a_quadratic():
    """T(t) = a + b t + c t^2 per node: T_{n-1}, T_n exact, the new state backward Euler's
    (exact + c h^2); the estimate per unit tolerance is max |c| h^2 / tol for unequal h,
    h_prev."""
    sim = Simulation(_scene({"T": 0.5}, end_time=DT))
    sim.initialise()
    sim._substeps(0.0, 1e-3)  # allocates the substep vectors
    rng = np.random.default_rng(1)
    t_n, h_prev, h = 0.3, 0.004, 0.007
    n = sim.store.gf["T"].vec.size
    a, b, c = rng.normal(size=(3, n))
    w = lambda t: a + b * t + c * t * t  # noqa: E731
    sim._substep_before["T"].FV().NumPy()[:] = w(t_n - h_prev)
    sim.store.gf_old["T"].vec.FV().NumPy()[:] = w(t_n)
    sim.store.gf["T"].vec.FV().NumPy()[:] = w(t_n + h) + c * h * h
    expected = float(np.max(np.abs(c))) * h * h / 0.5
    assert sim._substep_error(["T"], h, h_prev) == pytest.approx(expected, rel=1e-9)


def _run(scene):
    sim = Simulation(scene)
    sim.run()
    substeps = sum(i.report.substeps for i in sim.history)
    return sim.store.gf["T"].vec.FV().NumPy().copy(), substeps


@pytest.fixture(scope="module")
def reference():
    """Fixed substeps of 0.005 s."""
    return _run(_scene(substep=0.005))


def test_global_error_halves_when_the_tolerance_is_quartered(reference):
    ref, _ = reference
    errors, counts = [], []
    for tol in (0.01, 0.0025):
        T, substeps = _run(_scene({"T": tol}))
        errors.append(float(np.max(np.abs(T - ref))))
        counts.append(substeps)
    print(f"T errors {errors} K, substeps {counts}")
    assert 1.6 <= errors[0] / errors[1] <= 2.6  # O(sqrt(tol)): 2
    assert 1.6 <= counts[1] / counts[0] <= 2.6  # O(1 / sqrt(tol)): 2


def test_resume_takes_the_uninterrupted_substeps(tmp_path):
    """Save after step 4 of 10, load into a fresh Simulation, continue: the same substeps
    (and retries) per step as the uninterrupted run, the same substep history."""
    tol = {"T": 0.01}
    ref = Simulation(_scene(tol))
    ref.run()
    first = Simulation(_scene(tol))
    for info in first.steps():
        if info.step == 4:
            break
    checkpoint.save(first, tmp_path / "ck")
    resumed = Simulation(_scene(tol))
    checkpoint.load(resumed, tmp_path / "ck")
    assert resumed.substep_last == first.substep_last is not None
    for sym, vec in first._substep_carry.items():
        np.testing.assert_array_equal(resumed._substep_carry[sym].FV().NumPy(),
                                      vec.FV().NumPy())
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
                                time_step=TimeStepOptions(target_change={"T": target}))
    sim = Simulation(scene)
    sim.initialise()
    start = sim.store.gf["T"].vec.FV().NumPy().copy()
    info = next(sim.steps())
    assert info.report.substeps == round(DT / BASE)
    end = sim.store.gf["T"].vec.FV().NumPy()
    measured = sim._change_ratio() * target
    mat = scene.material
    rate = 2 * math.pi ** 2 * mat.thermal.K_R / (mat.thermal.C_v * SIDE ** 2)
    assert measured == pytest.approx(float(np.max(np.abs(end - start))), rel=1e-12)
    assert measured == pytest.approx(20.0 * (1.0 - math.exp(-rate * DT)), rel=0.05)
