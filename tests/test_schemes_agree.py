"""The cases' multirate scheme and the paper's own grouping reach the same answer.

Requirement: ngcryo's multirate stepping of the cases -- BDF2 (T, phi) substeps inside
mechanics/damage steps sized by the damage increment, (T, phi), then (u, p), then d --
shall converge to the same damage as the paper's scheme (§4.1: monolithic (u, p, T, phi),
then d, one backward-Euler step size), as h and dt go to zero together.

Truth: both are consistent discretizations of the same equations, so their difference is a
discretization error and must shrink under refinement (measured: Case I to 0.3 s, max d
apart by 0.10 % and 0.035 % at 16^2 and 32^2, paper steps 0.01 and 0.005 s).
"""

import dataclasses

import numpy as np
import pytest

from ngcryo import PAPER_GROUPS, Simulation
from ngcryo.case_runner import make_case
from ngcryo.scene import TimeStepOptions


def _max_d(scene) -> float:
    sim = Simulation(scene)
    sim.run()
    return float(np.max(sim.quantity("d").vec.FV().NumPy()))


def _pair(refine: int):
    """(multirate, paper scheme) max d of Case I, 16^2 x 2^refine, to t = 0.3 s; the paper
    scheme with backward-Euler steps of 0.01 s / 2^refine."""
    multirate = make_case("case1", 16, end_time=0.3, refine=refine, grading=0.0,
                          quarter=False).scene
    paper = dataclasses.replace(multirate, groups=PAPER_GROUPS, substep=None,
                                dt=0.01 / 2**refine,
                                time_step=TimeStepOptions(substep_scheme="backward-euler"))
    return _max_d(multirate), _max_d(paper)


def test_multirate_and_paper_grouping_converge_to_the_same_max_d():
    (m0, p0), (m1, p1) = _pair(0), _pair(1)
    gap0, gap1 = abs(p0 / m0 - 1.0), abs(p1 / m1 - 1.0)
    assert gap0 < 3e-3 and gap1 < 1e-3, (gap0, gap1)
    assert gap1 < 0.5 * gap0, (gap0, gap1)
    # the gap is far below the mesh error of either scheme (max d moves by ~80 % here)
    assert gap1 < 0.01 * abs(m1 / m0 - 1.0)
