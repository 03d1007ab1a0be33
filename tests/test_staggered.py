"""The staggered loop's acceptance test (``StaggeredOptions.contraction_estimate``).

Truths: for a linear contraction x_k = x* + rho^k e the distance of x_k to the fixed point
is rho / (1 - rho) times its change |x_k - x_{k-1}| (exactly, for a scalar), so the
estimate accepts the first pass whose *error* is below rel_tol, one pass before the test on
the change; the accepted states of a run differ from the change test's by no more than
the tolerance allows (each within rel_tol of its step's fixed point, on the same steps).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from ngcryo import Simulation
from ngcryo.cases import case1
from ngcryo.solvers.staggered import MAX_CONTRACTION, StaggeredOptions, staggered_converged

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.solver_options import fixed_steps  # noqa: E402


def _geometric(rho, e, passes):
    """Changes and errors of x_k = x* + rho^k e, k = 1..passes, from x_0 = x* + e."""
    x = [e * rho ** k for k in range(passes + 1)]  # x_k - x*
    return [abs(x[k] - x[k - 1]) for k in range(1, passes + 1)], [abs(v) for v in x[1:]]


@pytest.mark.parametrize("rho", [0.3, 0.01, 1e-3])
def test_estimate_accepts_the_first_pass_within_the_tolerance(rho):
    rel_tol = 1e-4
    changes, errors = _geometric(rho, 0.37, 12)
    by_change = next(k for k in range(1, 13) if staggered_converged(changes[:k], rel_tol))
    by_estimate = next(k for k in range(1, 13)
                       if staggered_converged(changes[:k], rel_tol, contraction_estimate=True))
    first_within = next(k for k in range(1, 13) if errors[k - 1] <= rel_tol * (1 + 1e-12))
    assert by_estimate == max(first_within, 2)  # the estimate needs two passes
    assert errors[by_estimate - 1] <= rel_tol * (1 + 1e-12)
    assert by_estimate <= by_change


def test_estimate_is_not_trusted_without_a_clear_contraction():
    """rho >= 1/2 (slow or no contraction): only the change itself decides."""
    for rho in (MAX_CONTRACTION, 0.9, 1.0, 2.0):
        changes = [1e-3, 1e-3 * rho]
        assert staggered_converged(changes, 1e-4, True) == (changes[-1] <= 1e-4)
    assert not staggered_converged([0.0, 2e-4], 1e-4, True)
    assert not staggered_converged([2e-4], 1e-4, True)  # one pass: no rate yet


def test_bad_contraction_estimate_is_named():
    with pytest.raises(ValueError, match="StaggeredOptions.contraction_estimate"):
        StaggeredOptions(contraction_estimate=1)


def _run(estimate):
    scene = fixed_steps(case1(n=12, dt=0.05, end_time=0.6).scene, 0.01, rtol=1e-8)
    scene = dataclasses.replace(scene, staggered=dataclasses.replace(
        scene.staggered, contraction_estimate=estimate))
    sim = Simulation(scene)
    sim.run()
    return sim, sim.store.gf["d"].vec.FV().NumPy().copy()


def test_runs_agree_within_the_tolerance_with_fewer_passes():
    """Case I 12^2, 12 fixed steps of 0.05 s (Newton rtol 1e-8): the estimate saves passes,
    and d at the end differs from the change test's run by less than rel_tol per step
    (relative, in the discrete l2 norm)."""
    plain, d_plain = _run(False)
    fast, d_fast = _run(True)
    steps = len(plain.history)
    assert steps == len(fast.history) == 12
    passes = [sum(i.report.passes for i in sim.history) for sim in (plain, fast)]
    assert passes[1] < passes[0]
    rel_tol = plain.scene.staggered.rel_tol
    diff = np.linalg.norm(d_fast - d_plain) / np.linalg.norm(d_plain)
    print(f"passes {passes}, relative l2 difference of d {diff:.2e}")
    assert diff <= steps * rel_tol
