"""Validation 2 (paper §4.3): planar freezing front against the Neumann solution.

CI size: the paper's spacing (n = 400 cells over L_R, 12.5 um) and half of it, on the
planar-symmetric strip (see ``ngcryo.validation.stefan``); full size with
``ngcryo validate stefan --full``. The same front in a 3D bar of tetrahedra (``dim=3``).
"""

import pytest

from ngcryo.validation.stefan import neumann_lambda, run_stefan

TAUS = (0.25, 0.5, 0.75, 1.0)
#: stated tolerances |s/s_Neumann - 1| per tau: the diffuse-interface model's own error is
#: largest early, when the front has travelled only a few interface widths from its initial
#: layer (the Neumann solution starts from s = 0 with infinite speed).
TOLERANCE = {0.25: 0.035, 0.5: 0.025, 0.75: 0.02, 1.0: 0.02}


@pytest.fixture(scope="module")
def fronts():
    runs = {(1e-6, 200): run_stefan(1e-6, 200, 0.2, TAUS),
            (1e-6, 400): run_stefan(1e-6, 400, 0.1, TAUS)}
    for M in (1e-5, 1e-4):
        runs[(M, 200)] = run_stefan(M, 200, 0.2, TAUS)
    return runs


def test_neumann_lambda_matches_paper():
    """lambda of lambda e^lambda^2 erf(lambda) = St/sqrt(pi) for St = 0.0333 is 0.1284.

    (paper §4.3: s/L_R = 0.2568 sqrt(tau)).
    """
    St = 1.71e6 * (273.0 - 0.99 * 273.0) / 1.4e8
    assert St == pytest.approx(0.0333, abs=1e-4)
    assert neumann_lambda(St) == pytest.approx(0.1284, abs=1e-4)


def test_discretization_converged(fronts):
    """Halving h and dt changes the front at tau = 1 by < 0.2 % (M = 1e-6, the sharpest).

    What remains against the Neumann solution is then the diffuse-interface model's error.
    """
    a, b = fronts[(1e-6, 200)]["front"][-1], fronts[(1e-6, 400)]["front"][-1]
    assert abs(b / a - 1.0) < 2e-3


@pytest.mark.parametrize("M", [1e-6, 1e-5, 1e-4])
def test_front_within_tolerance_of_neumann(fronts, M):
    """ngcryo shall put the phi = 0.5 front within 2 % of the sharp-interface (Neumann)
    position at tau = 1 for M in {1e-6, 1e-5, 1e-4} (paper §4.3), and within the stated
    ``TOLERANCE`` at tau = 0.25, 0.5, 0.75.

    Sanity (not truth): an independent implementation of the same equations gives about
    -0.6 % (M = 1e-6) and +1.4 % (M = 1e-4) at tau = 1.
    """
    r = fronts[(M, 400)] if (M, 400) in fronts else fronts[(M, 200)]
    for tau, s, s_exact in zip(r["tau"], r["front"], r["neumann"]):
        assert abs(s / s_exact - 1.0) < TOLERANCE[round(tau, 2)], (tau, s, s_exact)


def test_front_speed_increases_with_mobility(fronts):
    """Larger mobility means less kinetic undercooling, hence a faster front (paper Fig.)."""
    s = [fronts[(M, 200)]["front"][-1] for M in (1e-6, 1e-5, 1e-4)]
    assert s[0] < s[1] < s[2]


@pytest.mark.slow
def test_full_size_converged_and_within_tolerance():
    """Full size (paper spacing n = 400 and n = 800, dt 0.1 and 0.05 s): halving h and dt
    changes the front at tau = 1 by < 0.2 %, and each M is within 2 % of Neumann at tau = 1.
    """
    fine = {M: run_stefan(M, 800, 0.05, TAUS) for M in (1e-6, 1e-5, 1e-4)}
    coarse = run_stefan(1e-6, 400, 0.1, TAUS)
    assert abs(fine[1e-6]["front"][-1] / coarse["front"][-1] - 1.0) < 2e-3
    for M, r in fine.items():
        assert abs(r["front"][-1] / r["neumann"][-1] - 1.0) < TOLERANCE[1.0], M


def test_front_in_a_3d_bar_matches_neumann_and_the_2d_strip():
    """ngcryo shall move the planar front of paper §4.3 in 3D as in 2D: on a bar of
    100 x 1 x 1 hexahedral cells split into 600 tetrahedra (M = 1e-6, dt = 0.4 s) the
    phi = 0.5 front is within ``TOLERANCE`` of the Neumann solution at every tau, and within
    1e-5 (relative) of the 2D strip with the same spacing and steps (measured: 2e-7; the
    heat and Allen--Cahn equations are the same 1D problem on both meshes, with lumped P1
    terms)."""
    bar = run_stefan(1e-6, 100, 0.4, TAUS, dim=3)
    strip = run_stefan(1e-6, 100, 0.4, TAUS)
    assert bar["steps"] == strip["steps"]
    for tau, s, s_exact, s_2d in zip(bar["tau"], bar["front"], bar["neumann"], strip["front"]):
        assert abs(s / s_exact - 1.0) < TOLERANCE[round(tau, 2)], (tau, s, s_exact)
        assert abs(s / s_2d - 1.0) < 1e-5, (tau, s, s_2d)
