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
    sim_full, d_full = _run(case(n=8, grading=1.5, end_time=0.5, quarter=False).scene)
    sim_quarter, d_quarter = _run(case(n=8, grading=1.5, end_time=0.5, quarter=True).scene)
    assert sim_quarter.mesh.ne * 4 == sim_full.mesh.ne
    _assert_same_steps(d_quarter, d_full)
    assert np.allclose([d for _, d in d_quarter], [d for _, d in d_full], rtol=1e-6, atol=0)
    assert d_full[-1][1] > 1e-3  # (there is damage to compare)


def _assert_same_steps(a, b, rtol=1e-10):
    """The same steps: as many, ending at the same times to ``rtol`` (the front increment
    sizes a step by the largest change of phi, a maximum over nodes: round-off on the same
    cells in another order, the solvers' tolerance on other cells)."""
    assert len(a) == len(b)
    assert np.allclose([t for t, _ in a], [t for t, _ in b], rtol=rtol, atol=0)


def test_quarter_is_refused_where_it_does_not_hold():
    with pytest.raises(ValueError, match="only case1, case2, case3 have"):
        make_case("case4", quarter=True)
    with pytest.raises(ValueError, match="even n"):
        case1(n=7, quarter=True)


def _mirrored_annulus(maxh):
    """The whole square annulus made of Case III's quarter mesh and its three mirror
    images (shared vertices on the cuts merged; mirrored triangles re-oriented), so that
    the whole run and the quarter run see the same cells."""
    from netgen.meshing import Element1D, Element2D, FaceDescriptor, MeshPoint, Pnt
    from netgen.meshing import Mesh as NGMesh
    from ngsolve import Mesh

    from ngcryo.cases import L_R
    from ngcryo.geometry import square_annulus_mesh

    q = square_annulus_mesh(L_R, maxh=maxh, quarter=True).ngmesh
    pts = [(p[0], p[1]) for p in q.Points()]
    m = NGMesh(dim=2)
    fd = m.Add(FaceDescriptor(surfnr=1, domin=1, bc=1))
    m.SetMaterial(1, "solid")
    ids = {}

    def vertex(x, y):
        key = (round(x * 1e12), round(y * 1e12))
        if key not in ids:
            ids[key] = m.Add(MeshPoint(Pnt(x, y, 0)))
        return ids[key]

    bc = {"outer": 1, "inner": 2}
    for sx in (1, -1):
        for sy in (1, -1):
            def image(v):
                x, y = pts[v.nr - 1]
                return vertex(sx * x, sy * y)
            flip = sx * sy < 0
            for el in q.Elements2D():
                vs = [image(v) for v in el.vertices]
                m.Add(Element2D(fd, vs[::-1] if flip else vs))
            for el in q.Elements1D():
                name = q.GetBCName(el.index - 1)
                if name in bc:
                    vs = [image(v) for v in el.vertices]
                    m.Add(Element1D(vs[::-1] if flip else vs, index=bc[name]))
    m.SetBCName(0, "outer")
    m.SetBCName(1, "inner")
    return Mesh(m)


def test_case3_quarter_repeats_the_whole_annulus_on_mirrored_cells():
    """Case III's quarter (symmetry conditions on the cuts, no pins) against the whole
    annulus (the paper's pins) on the quarter mesh mirrored into all four quadrants, to
    t = P/2 at maxh L_R/20: the same steps, and max d and the stress to the solvers'
    tolerance."""
    import dataclasses

    from ngsolve import CoefficientFunction

    from ngcryo.cases import L_R, case3

    h, end = L_R / 20, 8.55 / 2
    sim_q, d_q = _run(case3(maxh=h, quarter=True, end_time=end).scene)
    whole = case3(maxh=h, quarter=False, end_time=end).scene
    sim_f, d_f = _run(dataclasses.replace(whole, mesh=_mirrored_annulus(h)))
    assert set(sim_q.mesh.GetBoundaries()) == {"outer", "inner", "cut_x", "cut_y"}
    assert sim_q.mesh.ne * 4 == sim_f.mesh.ne
    _assert_same_steps(d_q, d_f, rtol=1e-4)  # measured: 6e-7, 40 steps each
    assert d_f[-1][1] > 0.01
    dq, df = np.array([d for _, d in d_q]), np.array([d for _, d in d_f])
    # the staggered and Newton tolerances are 1e-4 relative per solve: the runs part by up
    # to 4e-4 of max d on the way and 3.4e-4 at the end (measured); a split of the cells
    # moves max d by 10 %
    assert np.max(np.abs(dq - df)) < 1e-3 * df[-1], np.max(np.abs(dq - df))
    p11_q = CoefficientFunction(sim_q.quantity("P")[0, 0])
    p11_f = CoefficientFunction(sim_f.quantity("P")[0, 0])
    for x, y in ((0.0035, 0.0), (0.003, 0.001), (0.001, 0.004)):
        assert abs(p11_q(sim_q.mesh(x, y)) - p11_f(sim_f.mesh(x, y))) < 1e-3 * 1e3  # Pa
