"""Case I is symmetric about both mid-lines of the square, Case II about x = L_R/2 and, up
to a rigid translation, about y = L_R/2: their lower-left quarters with symmetry conditions
on the cuts (``quarter=True``, the cheap route to the finest reference levels) must repeat
the full runs on the same cells."""

import numpy as np
import pytest

from ngcryo import Simulation
from ngcryo.case_runner import make_case
from ngcryo.cases import case1, case2


def _run(scene):
    sim = Simulation(scene)
    out = [(info.time, float(np.max(sim.store.gf["d"].vec.FV().NumPy())))
           for info in sim.steps()]
    return sim, out


@pytest.mark.parametrize("case", [case1, case2], ids=["case1", "case2"])
def test_quarter_with_symmetry_conditions_repeats_the_full_square(case):
    sim_full, d_full = _run(case(n=8, grading=1.5, end_time=0.5).scene)
    sim_quarter, d_quarter = _run(case(n=8, grading=1.5, end_time=0.5, quarter=True).scene)
    assert sim_quarter.mesh.ne * 4 == sim_full.mesh.ne
    assert [t for t, _ in d_quarter] == [t for t, _ in d_full]  # the same steps
    assert np.allclose([d for _, d in d_quarter], [d for _, d in d_full], rtol=1e-6, atol=0)
    assert d_full[-1][1] > 1e-3  # (there is damage to compare)


def test_quarter_is_refused_where_it_does_not_hold():
    with pytest.raises(ValueError, match="only case1, case2, case3 have"):
        make_case("case4", quarter=True)
    with pytest.raises(ValueError, match="even n"):
        case1(n=7, quarter=True)


def test_case3_quarter_agrees_with_the_full_annulus_within_the_mesh_error():
    """Case III's quarter is meshed on its own (not the full mesh's quarter), so it repeats
    the full run only up to the discretization error: at maxh = L_R/20 the two max d lie
    2.3 % apart, while one split of the cells changes max d by about 13 %
    (docs/accuracy.md). Wrong symmetry conditions (e.g. the cuts free) would not agree."""
    from ngcryo.cases import L_R, case3

    sim_q, d_q = _run(case3(maxh=L_R / 20, quarter=True).scene)
    sim_f, d_f = _run(case3(maxh=L_R / 20).scene)
    assert set(sim_q.mesh.GetBoundaries()) == {"outer", "inner", "cut_x", "cut_y"}
    assert d_f[-1][1] > 0.01
    assert abs(d_q[-1][1] - d_f[-1][1]) < 0.05 * d_f[-1][1]
