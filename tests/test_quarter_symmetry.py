"""Case I is symmetric about both mid-lines of the square: its lower-left quarter with
symmetry conditions on the cuts (benchmarks.accuracy.quarter_scene, the cheap route to the
finest reference levels) must repeat the full run on the same cells."""

import numpy as np

from benchmarks.accuracy import quarter_scene
from ngcryo import Simulation
from ngcryo.cases import case1


def _run(scene):
    sim = Simulation(scene)
    out = [(info.time, float(np.max(sim.store.gf["d"].vec.FV().NumPy())))
           for info in sim.steps()]
    return sim, out


def test_quarter_with_symmetry_conditions_repeats_the_full_square():
    full = case1(n=8, grading=1.5, end_time=0.5).scene
    sim_full, d_full = _run(full)
    sim_quarter, d_quarter = _run(quarter_scene(full, 8, 1.5))
    assert sim_quarter.mesh.ne * 4 == sim_full.mesh.ne
    assert [t for t, _ in d_quarter] == [t for t, _ in d_full]  # the same steps
    assert np.allclose([d for _, d in d_quarter], [d for _, d in d_full], rtol=1e-6, atol=0)
    assert d_full[-1][1] > 1e-3  # (there is damage to compare)
