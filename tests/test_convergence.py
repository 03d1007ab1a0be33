"""Refinement sequences and their error estimate (``ngcryo.convergence``, ``--refine``).

Truths: Richardson extrapolation is exact on a sequence q_k = q + C 2^(-p k); a uniform
split multiplies the cells by 4 per level in 2D and keeps the boundary and the area; the
damage of Case I converges in h (and dt, refined with it) at the order docs/accuracy.md
states.
"""

import math

import pytest
from ngsolve import CoefficientFunction, Integrate

from ngcryo.case_runner import make_case
from ngcryo.cases import L_R
from ngcryo.convergence import converge, richardson


def test_richardson_recovers_order_and_limit_of_a_manufactured_sequence():
    """q_k = 0.3 + 0.1 2^(-1.5 k): order 1.5 and limit 0.3 to round-off."""
    q = [0.3 + 0.1 * 2 ** (-1.5 * k) for k in range(3)]
    r = richardson(q)
    assert r["reliable"]
    assert r["order"] == pytest.approx(1.5, abs=1e-12)
    assert r["limit"] == pytest.approx(0.3, abs=1e-14)
    assert r["errors"][-1] == pytest.approx(0.1 * 2 ** -3, rel=1e-10)


def test_richardson_with_cell_sizes_recovers_order_and_limit():
    """Levels that are not halvings (n = 64, 96, 128 cells per side): q = 0.04 - 3 h^1.8
    gives order 1.8 and limit 0.04 from the sizes h = 1/n."""
    h = [1 / 64, 1 / 96, 1 / 128]
    r = richardson([0.04 - 3.0 * x ** 1.8 for x in h], sizes=h)
    assert r["reliable"]
    assert r["order"] == pytest.approx(1.8, abs=1e-9)
    assert r["limit"] == pytest.approx(0.04, abs=1e-13)
    with pytest.raises(ValueError, match="sizes"):
        richardson([1.0, 2.0, 3.0], sizes=[1.0, 2.0, 3.0])


@pytest.mark.parametrize("q", [[1.0, 0.5, 0.8], [1.0, 0.9, 0.7], [1.0, 1.0, 1.0]])
def test_richardson_claims_no_order_for_a_sequence_that_is_not_asymptotic(q):
    """Sign change, growing or zero differences: no order, and the finest level's error is
    bounded by the last difference."""
    r = richardson(q)
    assert not r["reliable"] and r["order"] is None
    assert r["errors"][-1] == pytest.approx(abs(q[-1] - q[-2]))


@pytest.mark.parametrize("name, size, area", [("case1", 4, 0.25), ("case4", 2.5e-3, 0.43300)])
def test_refine_splits_every_cell_and_scales_the_step_controls(name, size, area):
    """refine = 2: 16x the cells, the same boundary names, the area of the geometry (the
    kidney's curved outline, 0.43300 L_R^2 (ngcryo.geometry.kidney_mesh), re-curved after
    the split: to 1e-4), the substep cap and the damage increment / 4."""
    coarse = make_case(name, size, end_time=0.1)
    fine = make_case(name, size, end_time=0.1, refine=2)
    mc, mf = coarse.scene.mesh, fine.scene.mesh
    assert mf.ne == 16 * mc.ne
    assert set(mf.GetBoundaries()) == set(mc.GetBoundaries())
    one = CoefficientFunction(1.0)
    exact = area * L_R**2
    assert Integrate(one, mf) == pytest.approx(exact, rel=1e-4)
    assert abs(Integrate(one, mf) - exact) <= abs(Integrate(one, mc) - exact) + 1e-12
    assert fine.scene.substep == pytest.approx(coarse.scene.substep / 4)
    assert fine.scene.time_step.target_change["d"] == pytest.approx(
        coarse.scene.time_step.target_change["d"] / 4)


@pytest.mark.parametrize("refine", [-1, 1.5, True, 7])
def test_refine_refuses_bad_values_by_name(refine):
    with pytest.raises(ValueError, match="refine"):
        make_case("case1", 4, end_time=0.1, refine=refine)


def test_case1_max_d_converges_at_first_order_in_h_and_dt(tmp_path):
    """Case I to t = 0.5 s on the uniform square at 16^2, 32^2, 64^2 (substep cap and
    damage increment halved
    with h): successive differences of max d shrink by about 2.3 per level -- observed
    order 1.2 (docs/accuracy.md) -- and the estimated limit lies beyond the finest value in
    the direction the sequence moves."""
    result = converge("case1", levels=3, end_time=0.5, mesh_size=16, out=tmp_path,
                      grading=0.0, quarter=False)  # the whole uniform square
    q = [lev["d_max"] for lev in result["levels"]]
    d1, d2 = q[1] - q[0], q[2] - q[1]
    assert d1 > 0 and d2 > 0
    r = result["d_max"]
    assert r["reliable"]
    assert 0.9 < r["order"] < 1.6, r
    assert r["limit"] > q[-1]
    assert math.isclose(r["limit"], q[-1] + d2 / (2 ** r["order"] - 1), rel_tol=1e-12)


@pytest.mark.slow
def test_case1_to_3_s_refinement_sequence(tmp_path):
    """The full-size sequence of docs/accuracy.md: Case I to t = 3 s at 32^2, 64^2, 128^2
    with the step controls halved with h (about 20 min on 2 cores). max d rises with every
    level and its differences shrink (0.0052, 0.0039 measured), Gamma likewise; the
    sequence is slower than first order (observed 0.42 for max d), so no Richardson limit
    is claimed for it."""
    result = converge("case1", levels=3, end_time=3.0, out=tmp_path)
    for q in ("d_max", "crack_energy"):
        v = [lev[q] for lev in result["levels"]]
        assert v[0] < v[1] < v[2], (q, v)
        assert v[2] - v[1] < v[1] - v[0], (q, v)
