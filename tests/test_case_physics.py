"""Physical checks of the representative cases (paper §5) at CI size.

Each assertion is a statement of the paper's §5 turned into a number, on coarse meshes
(12 x 12 squares, annulus and kidney at maxh = L_R/16) over the paper's full time spans
(Cases I-III) -- coarse, but the statements are about the model, not the resolution. The
laws every case must obey (0 <= phi, d <= 1, d never decreases, no NaN) are checked at
every step of every run.
"""

import numpy as np
import pytest

from ngcryo import Simulation
from ngcryo.case_runner import make_case
from ngcryo.cases import L_R
from ngcryo.output import summary
from ngcryo.parameters import representative_cases

BOUND_TOL = 1e-6  #: phi, d may leave [0, 1] by round-off only


class Run:
    """A case run to its end with per-step records and the step-wise invariants checked."""

    def __init__(self, name, size, end_time=None, **overrides):
        self.case = make_case(name, mesh_size=size, end_time=end_time, overrides=overrides)
        self.sim = Simulation(self.case.scene)
        self.records = []
        d_prev = None
        for info in self.sim.steps():
            phi = self.sim.store.gf["phi"].vec.FV().NumPy()
            d = self.sim.store.gf["d"].vec.FV().NumPy()
            for name_, v in (("phi", phi), ("d", d)):
                assert np.all(np.isfinite(v)), f"{name_} not finite at t = {info.time}"
                assert v.min() >= -BOUND_TOL and v.max() <= 1 + BOUND_TOL, (
                    f"{name_} in [{v.min()}, {v.max()}] at t = {info.time}")
            if d_prev is not None:  # irreversibility, nodally
                assert np.all(d >= d_prev - 1e-12), f"d decreased at t = {info.time}"
            d_prev = d.copy()
            rec = summary(self.sim)
            rec["t"] = info.time
            rec["H_max"] = float(self.sim.fields["damage"].history.vec.FV().NumPy().max())
            if self.case.probe is not None:
                pt = self.sim.mesh(*self.case.probe)
                rec["psi_probe"] = float(self.sim.quantity("psi_el")(pt))
                rec["phi_probe"] = float(self.sim.quantity("phi")(pt))
            self.records.append(rec)

    def series(self, key):
        return np.array([r["t"] for r in self.records]), np.array([r[key] for r in
                                                                     self.records])

    def at(self, t):
        """Record of the step that ends at time t (an output instant, hit exactly)."""
        rec = min(self.records, key=lambda r: abs(r["t"] - t))
        assert abs(rec["t"] - t) <= 1e-9 * max(t, 1.0)
        return rec


@pytest.fixture(scope="module")
def case1_full():
    return Run("case1", 12)


@pytest.fixture(scope="module")
def case2_full():
    return Run("case2", 12)


@pytest.fixture(scope="module")
def case3_full():
    return Run("case3", L_R / 16)


def _stress_peak(run):
    return max(max(r["P11_abs_max"], r["P22_abs_max"]) for r in run.records)


def test_case1_stresses_relax_but_damage_stays(case1_full):
    """Case I, §5.1: once the sample has frozen through (tau = 0.2) the stresses have relaxed
    to below 10 % of their peak during freezing, while damage formed by the stress peak:
    more than the 0.005 increment of one step (0.011 at the peak at 12^2). (That it
    remains is the irreversibility projection, tested in tests/test_damage.py.)"""
    run = case1_full
    end = run.records[-1]
    assert end["phi_max"] < 0.01  # frozen through
    peak = _stress_peak(run)
    end_stress = max(end["P11_abs_max"], end["P22_abs_max"])
    assert end_stress < 0.1 * peak, (end_stress, peak)
    t_peak = max(run.records, key=lambda r: max(r["P11_abs_max"], r["P22_abs_max"]))
    assert t_peak["d_max"] > 0.005


def test_case2_constrained_stress_stays_and_damage_similar(case1_full, case2_full):
    """Case II, §5.2: with u_2 prescribed on top and bottom, P22 stays non-zero and
    non-uniform at the end (unlike Case I), and the constraint, which holds strain energy
    that the free body releases, leaves Case II's peak damage not below Case I's."""
    sim = case2_full.sim
    (x0, y0), (x1, _) = case2_full.case.line
    xs = np.linspace(x0 + 1e-6, x1 - 1e-6, 101)
    P = np.asarray(sim.quantity("P")(sim.mesh(xs, y0 + 0 * xs))).reshape(len(xs), -1)
    p22 = P[:, 3]
    end1 = case1_full.records[-1]
    end2 = case2_full.records[-1]
    assert np.mean(np.abs(p22)) > 5 * end1["P22_abs_max"]  # held by the constraint
    print("Case II P22 along the line at the end:", np.round(p22[::10], 2))
    assert np.ptp(p22) > 0.03 * np.mean(np.abs(p22))  # non-uniform (7 % measured at 12^2)
    assert end2["d_max"] >= end1["d_max"]


@pytest.mark.xfail(strict=True, reason=(
    "not reproduced with the pressure evaluation of psi_0: max d grows by 13 % after tau_C "
    "at maxh L_R/16 (2.6 % at the default L_R/40, docs/cases.md), against the paper's "
    "'damage is not induced while thawing' (asserted here to 1 %)"))
def test_case3_no_damage_while_thawing(case3_full):
    """Case III, §5.3 (the paper's claim): max d at the end equals its value at C
    (tau_C = P/2) within 1 %."""
    run = case3_full
    at_c, end = run.at(run.case.scene.end_time / 2), run.records[-1]
    assert end["d_max"] - at_c["d_max"] <= 0.01 * at_c["d_max"]


def test_case3_damage_while_freezing_and_history_kept_while_thawing(case3_full):
    """Case III, §5.3: d grows by more than one step's increment (0.005) before C (0.017
    at maxh L_R/16), and the history field max H at the end is within 5 % of its value at
    C (thawing does not load the sample beyond its freezing peak)."""
    run = case3_full
    at_c, end = run.at(run.case.scene.end_time / 2), run.records[-1]
    assert at_c["d_max"] > 0.005
    assert end["H_max"] <= 1.05 * at_c["H_max"]


def test_case3_front_passes_probe_while_freezing(case3_full):
    """Case III: the inward freezing front crosses the probe (-0.375, 0) L_R during the
    cooling phase A-C, and the thaw brings phi at the probe back up after C."""
    run = case3_full
    period = run.case.scene.end_time
    t, phi = run.series("phi_probe")
    crossing = t[np.argmax(phi < 0.5)]
    assert 0 < crossing < period / 2
    assert phi[-1] > phi[np.argmin(np.abs(t - period / 2))]


def test_case4_damage_earlier_higher_and_everywhere(case2_full):
    """Case IV, §5.4: with the whole kidney boundary fixed, damage develops earlier, higher
    than in Case II, and "early on in the entire sample". Run to the paper's middle instant
    tau = 0.00356 (0.61 s) at maxh L_R/30:

    * max d exceeds Case II's at the same time by > 1.5x (measured 2.6x: 0.361 vs 0.139);
    * the whole sample is damaged: min d > 0.5 max d (0.9 measured at 0.61 s; at the end,
      1.22 s on the default mesh: d in [0.475, 0.519]), the confined water included -- its
      hydrostatic compression drives damage as much as the ice's;
    * every staggered loop converged (the compaction bands of the paper's fully degraded
      model do not form with ``compression="intact"``, docs/modelling-choices.md).

    Not asserted: the paper's "severe localization near the curved region" -- d's maximum
    sits at the hilum shoulders and at the ends alike (within 0.1 %) on these meshes."""
    t_mid = 0.00356 * representative_cases().thermal.reference_time(L_R)  # 0.61 s
    kidney = Run("case4", L_R / 30, end_time=t_mid)
    t_end = kidney.records[-1]["t"]
    t2, d2 = case2_full.series("d_max")
    d_case2 = float(np.interp(t_end, t2, d2))
    end = kidney.records[-1]
    print("Case IV d_max", end["d_max"], "Case II", d_case2, "at", t_end)
    assert end["d_max"] > 1.5 * d_case2
    d = kidney.sim.store.gf["d"].vec.FV().NumPy()
    assert d.min() > 0.5 * d.max()
    assert end["unconverged_steps"] == 0
