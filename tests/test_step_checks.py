"""What every step is checked for, and what the step report counts.

* det F = det(I + grad u) <= 0 at an integration point (an inverted element) and a
  non-finite damage history H are refused with a BoundsError, which cuts the step;
* failed (T, phi) substeps are counted (``StepReport.substep_retries``, summed in
  ``summary.json``).
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from ngsolve import IfPos, x

import ngcryo as nc
from ngcryo.case_runner import make_case
from ngcryo.errors import BoundsError, ConvergenceError, SimulationError
from ngcryo.geometry import square_mesh
from ngcryo.output import summary
from ngcryo.scene import TimeStepOptions

L = 1e-2  #: side of the square [m]


def _mechanics_sim(physics=("mechanics",), **kw):
    mesh = square_mesh(L, n=4)
    scene = nc.Scene(mesh=mesh, material=kw.pop("material", nc.representative_cases()),
                     physics=list(physics), end_time=1.0, dt=0.25,
                     displacement=kw.pop("displacement", [nc.DisplacementBC("bottom", 1, 0.0)]),
                     pins=[nc.Pin((0.0, 0.0), (0,))], **kw)
    return nc.Simulation(scene)


def test_inverted_half_is_counted():
    """u_1 = -2 (X1 - L/2) on the right half, 0 on the left (exact in P2 on the 4 x 4 mesh,
    whose lines include X1 = L/2): F_11 = -1 on the right half, det F = -1 there and 1 on
    the left, so exactly half of the integration points are inverted, min det F = -1."""
    sim = _mechanics_sim(("mechanics", "damage"))
    sim.initialise()
    sim.store.gf["u"].Interpolate((IfPos(x - L / 2, -2.0 * (x - L / 2), 0.0), 0.0))
    with pytest.raises(BoundsError) as err:
        sim.check_bounds()
    assert err.value.field == "u" and isinstance(err.value, ConvergenceError)
    m = re.search(r"det\(I \+ grad u\) <= 0 at (\d+) of (\d+) integration points "
                  r"\(min ([-+0-9.e]+)\)", str(err.value))
    assert m, str(err.value)
    bad, total = int(m.group(1)), int(m.group(2))
    assert total == sim.fields["damage"].history.space.ndof  # the history's points
    assert 2 * bad == total and float(m.group(3)) == pytest.approx(-1.0, rel=1e-12)
    assert "(mechanics)" in str(err.value)
    sim.store.gf["u"].Interpolate((0.1 * x, 0.0))  # det F = 1.1 > 0: accepted
    sim.check_bounds()


def test_non_finite_history_is_refused():
    """A NaN in H (ln J of an inverted element) is refused, naming H; the damage update
    would otherwise skip it silently (its growth NaN > 0 is False)."""
    sim = _mechanics_sim(("mechanics", "damage"))
    sim.initialise()
    sim.check_bounds()
    h = sim.fields["damage"].history.vec.FV().NumPy()
    h[[3, 7]] = [np.nan, np.inf]
    with pytest.raises(BoundsError) as err:
        sim.check_bounds()
    assert err.value.field == "H"
    assert f"H has 2 non-finite values of {h.size}" in str(err.value)
    sim.check_bounds(["u"])  # (T, phi)-style partial checks leave H to the full step


def test_compression_through_zero_volume_stops_before_inverting():
    """Linear elasticity (which converges to any state) under u_2(top) = -1.5 L t: F_22 =
    1 - 1.5 t, so det F <= 0 everywhere for t >= 2/3. Every step that would cross t = 2/3
    is refused and cut, the accepted states stay uninverted, and the run stops just before
    t = 2/3 (within dt_min = dt / 1024) with a message naming u and the inverted points."""
    mat = nc.representative_cases().with_values(model="linear")
    sim = _mechanics_sim(material=mat, mechanics_formulation="displacement",
                         displacement=[nc.DisplacementBC("bottom", 1, 0.0),
                                       nc.DisplacementBC("top", 1, lambda t: -1.5 * L * t)])
    with pytest.raises(SimulationError) as err:
        for _ in sim.steps():
            u2 = sim.store.gf["u"].vec.FV().NumPy()
            assert np.all(np.isfinite(u2))
    cause = err.value.__cause__
    assert isinstance(cause, BoundsError) and cause.field == "u"
    dt_min = 0.25 / 1024
    assert 2 / 3 - 2 * dt_min < sim.t < 2 / 3
    assert sum(i.retries for i in sim.history) > 0  # crossings were cut and retried
    msg = str(err.value)
    m = re.findall(r"det\(I \+ grad u\) <= 0 at (\d+) of (\d+) integration points", msg)
    assert m and all(a == b for a, b in m), msg  # det F uniform: all points at once
    assert "failing: u (inverted elements or non-finite H)" in msg
    assert "Remedy: elements invert" in msg


def _case1_large_substeps():
    """Case I at 8 x 8 to 1 s with dt = substep = 0.2 s (10 x the default substep) and no
    damage-increment control: the (T, phi) Newton fails on some 0.2 s substeps."""
    case = make_case("case1", mesh_size=8, end_time=1.0)
    return dataclasses.replace(case.scene, substep=0.2, dt=0.2,
                               time_step=TimeStepOptions(substep_scheme="backward-euler"))


def test_failed_substeps_are_counted():
    """StepReport.substep_retries counts every cut (T, phi) substep; summary.json sums them.
    The independent count wraps the (T, phi) block's Newton and the substeps' bounds check
    (the only places a substep fails); the run completes."""
    sim = nc.Simulation(_case1_large_substeps())
    failures = {"n": 0}
    solve, check = sim.blocks[0].solve, sim.check_bounds

    def counting_solve(*args, **kwargs):
        try:
            return solve(*args, **kwargs)
        except ConvergenceError:
            failures["n"] += 1
            raise

    def counting_check(symbols=None):
        try:
            return check(symbols)
        except BoundsError:
            if symbols is not None:
                failures["n"] += 1
            raise

    sim.blocks[0].solve, sim.check_bounds = counting_solve, counting_check
    sim.run()
    data = summary(sim)
    assert math.isclose(sim.t, 1.0, rel_tol=1e-12)
    assert failures["n"] > 0
    assert data["substep_retries"] == failures["n"]
    assert data["substep_retries"] == sum(i.report.substep_retries for i in sim.history)
    assert data["substeps"] == sum(i.report.substeps for i in sim.history) >= 5
