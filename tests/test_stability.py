"""Stability matrix at CI size: hard settings of Case I (docs/stability.md).

Every row builds Case I (``make_case("case1", ...)``, the whole uniform square) at ``CI_SIZE`` cells per side up to
``CI_END`` s (the 100x step row needs 2 s: its step is 2 s), changes one thing, and runs it
with the cases' own step control. The contract: the run either

* completes -- then at every accepted step phi and d lie in [0, 1] within
  ``scene.bounds_tol`` (0.05, the cases' default; the measured excursion is recorded and
  is 0 in every completed row), d never decreases at any node between steps, T, phi, u, p, d
  and H are finite, no element is inverted (det F > 0 at every element vertex), and the
  written ``summary.json`` holds no NaN, Inf or null (``output.summary`` turns non-finite
  values into null) --
* or stops with :class:`ngcryo.errors.SimulationError` whose message names the block, the
  step, the residual norms and a remedy (the full residual history is on
  ``err.__cause__.history``).

Rows with an extra expectation (the fully fixed square must damage to ~1 in regions
without the linear solver failing, the thaw must melt the initial frozen layer, ...) check
it on the completed run. A row that does not meet its contract today is a strict expected
failure whose reason is the measured diagnostic -- tolerances are not widened.

The step-control statistics (steps, retries, (T, phi) substeps and their Newton
failures, unconverged steps, wall time) go to the test report (``record_property``) and
stdout. ``python tests/test_stability.py [--size N] [--end-time S]`` runs the whole matrix
once, xfail rows included, and prints the Markdown table of docs/stability.md.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pytest
from ngsolve import Det, Grad, Id

from ngcryo import Simulation
from ngcryo.case_runner import make_case
from ngcryo.cases import THERMAL_SUBSTEP, PiecewiseLinear
from ngcryo.errors import ConvergenceError, SimulationError
from ngcryo.output import _VertexSampling, line_profile, summary, write_summary
from ngcryo.scene import DisplacementBC, TimeStepOptions

CI_SIZE = 8  #: cells per side of the CI matrix
CI_END = 0.2  #: end time of the CI matrix [s]
ALL_SIDES = "left|right|top|bottom"
T_M = 273.0


@dataclass(frozen=True)
class Row:
    """One setting of the matrix: how it differs from Case I and what it must satisfy."""

    id: str
    setting: str
    overrides: dict = field(default_factory=dict)
    boundary_temperature: Callable | float | None = None
    substep: float | None = None  #: (T, phi) substep [s] (None: the case's THERMAL_SUBSTEP)
    fixed: bool = False  #: u = 0 on all four sides, no pins
    damage_control: bool = True  #: False: plain cut-back / regrowth, no target_change
    size: int | None = None  #: cells per side at every matrix size (the row is about it)
    ci_size: int | None = None  #: cells per side at CI size only (to save CI time)
    min_end_time: float = 0.0  #: the row needs at least this end time [s]
    expect: Callable | None = None  #: extra check of a completed run's record
    xfail: str | None = None  #: measured diagnostic of a row that fails today


def _expect_fixed(rec):
    assert rec["d_max"] >= 0.99, f"fully fixed, eps0 = 0.09: d_max = {rec['d_max']}"


def _expect_near_incompressible(rec):
    assert rec["d_max"] > 0.0 and math.isfinite(rec["P22_abs_max"])


def _expect_ln2(rec):
    assert rec["T_min"] >= 77.0 - 1e-6 and rec["T_max"] <= T_M + 0.1


def _expect_thaw(rec):
    # the boundary heats to 1.2 T_m: the initial frozen layer (phi ~ 0.04 at the boundary
    # nodes) melts, and T stays between T_m and the boundary temperature
    assert rec["phi_min"] > 0.5, f"thaw: phi_min = {rec['phi_min']} (the layer did not melt)"
    assert rec["T_min"] >= T_M - 0.1 and rec["T_max"] <= 1.2 * T_M + 1e-6


#: the thaw: the boundary temperature ramps 273 K -> 1.2 T_m = 327.6 K over the run
THAW = "thaw"

ROWS = [
    Row("reference", f"Case I as is (193 K boundary, substep <= {THERMAL_SUBSTEP:g} s, "
        "dt <= 0.25 s)"),
    Row("substep-0.2s", "(T, phi) substep 0.2 s (10x the backward-Euler cap 0.02 s, 5x "
        "BDF2's 0.04 s)", substep=0.2),
    Row("substep-2s", "(T, phi) substep 2 s, 50-100x the default (end time 2 s)",
        substep=2.0, ci_size=6, min_end_time=2.0),
    Row("step-0.2s", "every block: dt = substep = 0.2 s, no damage-increment control",
        substep=0.2, damage_control=False),
    Row("step-2s", "every block: dt = substep = 2 s, no damage-increment control "
        "(end time 2 s)", substep=2.0, damage_control=False, min_end_time=2.0),
    Row("M=1e-3", "mobility M = 1e-3 m^3/(J s) (1000x)", {"M": 1e-3}),
    Row("M=1e-8", "mobility M = 1e-8 m^3/(J s) (1/100)", {"M": 1e-8}),
    Row("K/mu=1e4", "near-incompressible K = 1e4 mu = 1e8 Pa (mixed u-p)", {"K": 1e8},
        expect=_expect_near_incompressible),
    Row("LN2-77K", "liquid-nitrogen boundary 77 K on the 273 K sample",
        boundary_temperature=77.0, expect=_expect_ln2),
    Row("fixed-eps0=0.09", "u = 0 on all sides, eps0 = 0.09", {"eps0": 0.09}, fixed=True,
        expect=_expect_fixed,
        xfail="stops at step 2 (t = 3.9e-4 s): the first mechanics iterate of the step is "
              "non-finite, and at dt / 2 the mechanics Newton reaches its iteration limit "
              "(residual u 0.21 -> 6.6e-6 in 50 iterations) below dt_min: the initial "
              "frozen layer's eps0 = 0.09 in a fully fixed square"),
    Row("fixed-eps0=0.09-n6", "as above on 6 x 6 cells", {"eps0": 0.09}, fixed=True, size=6,
        expect=_expect_fixed,
        xfail="stops at step 2 (t = 3.1e-3 s) after 5 retries, the last at the mechanics "
              "Newton's iteration limit: the damaged boundary ring under eps0 = 0.09 (see "
              "docs/modelling-choices.md 'Case IV')"),
    Row("fixed-eps0=0.09-intact", "as fixed-eps0=0.09 with DamageParameters.compression = "
        "'intact' (Case IV's choice: compressed volume keeps its stiffness)",
        {"eps0": 0.09, "compression": "intact"}, fixed=True, expect=_expect_fixed,
        xfail="stops at step 1 (t = 0) after 5 retries: the mechanics Newton line search "
              "fails at every dt down to dt_min, at d = 0 on this mesh"),
    Row("coarse-n4", "4 x 4 cells: h = 2.5 mm > interface width sqrt(beta/f0) = 1.7 mm "
        "(initial layer 0.2 mm)", size=4),
    Row(THAW, "thaw: boundary ramp 273 K -> 1.2 T_m = 327.6 K on the partly frozen start",
        expect=_expect_thaw),
]


def build_scene(row: Row, size: int | None = None, end_time: float | None = None):
    """The row's Case I variant: (case, scene, size, end time)."""
    n = row.size or size or row.ci_size or CI_SIZE
    end = max(end_time or CI_END, row.min_end_time)
    bt = row.boundary_temperature
    if row.id == THAW:
        bt = PiecewiseLinear((0.0, end), (T_M, 1.2 * T_M))
    case = make_case("case1", mesh_size=n, end_time=end, grading=0.0, quarter=False,
                     overrides={**row.overrides, **({} if bt is None else
                                                    {"boundary_temperature": bt})})
    scene = case.scene
    if row.substep is not None:
        h = row.substep
        dt = min(max(scene.dt, h), end) if row.damage_control else h
        scene = dataclasses.replace(scene, substep=h, dt=dt)
    if not row.damage_control:
        scene = dataclasses.replace(
            scene, time_step=TimeStepOptions(substep_scheme="backward-euler"))
    if row.fixed:
        scene = dataclasses.replace(scene, pins=(), displacement=(
            DisplacementBC(ALL_SIDES, 0, 0.0), DisplacementBC(ALL_SIDES, 1, 0.0)))
    return case, scene, n, end


def _finite_json(value, path=""):
    """Paths of null / non-finite numbers in a JSON document."""
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in _finite_json(v, f"{path}.{k}")]
    if isinstance(value, list):
        return [p for i, v in enumerate(value) for p in _finite_json(v, f"{path}[{i}]")]
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return [path]
    return []


#: summary entries that may legitimately be null
_OPTIONAL = {".wall_time"}


def run_row(row: Row, size: int | None = None, end_time: float | None = None,
            folder=None) -> dict:
    """Run one row; returns the record (outcome, invariants as measured, statistics)."""
    _, scene, n, end = build_scene(row, size, end_time)
    t0 = time.perf_counter()
    sim = Simulation(scene)
    first = sim.blocks[0]
    counts = {"substep_failures": 0}
    solve = first.solve

    def counting_solve(*args, **kwargs):  # Newton failures of the substepped (T, phi) block
        try:
            return solve(*args, **kwargs)
        except ConvergenceError:
            counts["substep_failures"] += 1
            raise

    first.solve = counting_solve
    rec = {"row": row.id, "setting": row.setting, "n": n, "end_time": end,
           "bounds_tol": scene.bounds_tol, "bounds_excursion": 0.0, "d_decrease": 0.0,
           "nonfinite": [], "J_min": math.inf, "dt_max_taken": 0.0, "dt_min_taken": math.inf,
           "substep_max_mean": 0.0, "error": None, "cause_history": None}
    sampling = _VertexSampling(sim.mesh)
    J = Det(Id(2) + Grad(sim.store.gf["u"]))
    d_prev = None
    try:
        for info in sim.steps():
            vectors = {sym: gf.vec.FV().NumPy() for sym, gf in sim.store.gf.items()}
            vectors["H"] = sim.fields["damage"].history.vec.FV().NumPy()
            for sym, v in vectors.items():
                if not np.all(np.isfinite(v)) and sym not in rec["nonfinite"]:
                    rec["nonfinite"].append(sym)
                    rec["nonfinite_from_step"] = rec.get("nonfinite_from_step", info.step)
            phi = sim.store.gf["phi"].vec.FV().NumPy()
            d = sim.store.gf["d"].vec.FV().NumPy()
            rec["bounds_excursion"] = max(rec["bounds_excursion"], -phi.min(), phi.max() - 1,
                                          -d.min(), d.max() - 1)
            if d_prev is not None:
                rec["d_decrease"] = max(rec["d_decrease"], float(np.max(d_prev - d)))
            d_prev = d.copy()
            rec["J_min"] = min(rec["J_min"], float(np.min(sampling.samples(J))))
            rec["dt_max_taken"] = max(rec["dt_max_taken"], info.dt)
            rec["dt_min_taken"] = min(rec["dt_min_taken"], info.dt)
            if info.report.substeps:
                rec["substep_max_mean"] = max(rec["substep_max_mean"],
                                              info.dt / info.report.substeps)
        rec["outcome"] = "converged"
    except SimulationError as err:
        rec["outcome"] = "stopped"
        rec["error"] = str(err)
        cause = err.__cause__
        rec["cause_history"] = getattr(cause, "history", None)
        rec["cause_field"] = getattr(cause, "field", None)
    wall = time.perf_counter() - t0
    data = summary(sim, wall)
    if folder is not None:  # what a run writes: strict JSON, read back
        data = json.loads(write_summary(folder / "summary.json", data).read_text())
    rec["summary_null"] = [p for p in _finite_json(data) if p not in _OPTIONAL]
    for key in ("steps", "retries", "substeps", "substep_retries", "unconverged_steps",
                "d_max", "phi_min", "phi_max", "T_min", "T_max", "P22_abs_max", "time"):
        rec[key] = data.get(key)
    rec["substep_failures"] = counts["substep_failures"]
    rec["wall"] = wall
    return rec


def _stats_line(rec) -> str:
    return (f"{rec['row']} (n = {rec['n']}, end {rec['end_time']} s): {rec['outcome']}, "
            f"steps {rec['steps']}, retries {rec['retries']}, substeps {rec['substeps']} "
            f"(Newton failures {rec['substep_failures']}, substep_retries "
            f"{rec['substep_retries']}), unconverged "
            f"{rec['unconverged_steps']}, dt {rec['dt_min_taken']:.3g}..{rec['dt_max_taken']:.3g}"
            f" s, d_max {rec['d_max']}, J_min {rec['J_min']:.3g}, wall {rec['wall']:.1f} s"
            + (f"; stopped: {rec['error']}" if rec["error"] else ""))


def check_stopped(rec) -> None:
    """A stop must be a SimulationError naming the block, the step, residuals, a remedy."""
    msg = rec["error"]
    assert re.search(r"\bstep \d+ at t = ", msg), msg
    assert re.search(r"\((thermal\+freezing|mechanics|damage)\)|staggered|step control",
                     msg), f"no block named: {msg}"
    assert re.search(r"residual[^\[]*\[[-+0-9.e]+", msg), f"no residual norms: {msg}"
    assert "Remedy:" in msg, msg
    assert rec["cause_history"], "the ConvergenceError behind the stop has no history"


def check_completed(rec) -> None:
    """The invariants every completed run must satisfy (module docstring)."""
    assert rec["time"] == pytest.approx(rec["end_time"], rel=1e-12)
    assert rec["bounds_excursion"] <= rec["bounds_tol"], rec["bounds_excursion"]
    assert rec["d_decrease"] <= 0.0, f"d decreased by {rec['d_decrease']} at a node"
    assert not rec["nonfinite"], (f"non-finite {rec['nonfinite']} from step "
                                  f"{rec.get('nonfinite_from_step')}")
    assert rec["J_min"] > 0.0, f"inverted element: det F = {rec['J_min']:.3g} at a vertex"
    assert not rec["summary_null"], f"null / non-finite in summary.json: {rec['summary_null']}"


_CACHE: dict = {}


def _record(row: Row, tmp_path) -> dict:
    if row.id not in _CACHE:
        _CACHE[row.id] = run_row(row, folder=tmp_path)
    return _CACHE[row.id]


@pytest.mark.parametrize("row", [pytest.param(r, id=r.id, marks=() if r.xfail is None else
                                              pytest.mark.xfail(strict=True, reason=r.xfail))
                                 for r in ROWS])
def test_stability_row(row, tmp_path, record_property):
    """Each hard setting completes with the invariants of the module docstring and its own
    expectation. The rows known to stop are strict expected failures: their stop must name
    block, step, residuals and a remedy, and a row that starts to complete fails the
    suite until its expectation is written down. Step-control statistics are recorded."""
    rec = _record(row, tmp_path)
    for key in ("outcome", "steps", "retries", "substeps", "substep_failures",
                "substep_retries", "unconverged_steps", "wall", "d_max", "J_min",
                "bounds_excursion"):
        value = rec[key]  # plain Python: xdist serializes the report, not numpy scalars
        record_property(key, value.item() if isinstance(value, np.generic) else value)
    print(_stats_line(rec))
    if rec["outcome"] == "stopped":
        check_stopped(rec)  # a stop must carry a complete diagnostic ...
        # ... and is a failure of the row: every row must complete, except the strict
        # expected failures (``Row.xfail``), whose stop this is
        pytest.fail(f"{row.id} must complete: {rec['error']}")
    check_completed(rec)
    if row.expect is not None:
        row.expect(rec)


def test_stopped_run_diagnostic(tmp_path):
    """The fully fixed eps0 = 0.09 square at 8 x 8 stops: the SimulationError names the
    step, its time, the block (mechanics), the residual norms and a remedy, and carries the
    ConvergenceError with its residual history."""
    rec = _record(next(r for r in ROWS if r.id == "fixed-eps0=0.09"), tmp_path)
    assert rec["outcome"] == "stopped"
    check_stopped(rec)
    assert re.match(r"step \d+ at t = [0-9.e+-]+ s: cut below dt_min", rec["error"])
    assert "failing: mechanics (Newton" in rec["error"]
    assert rec["cause_field"] == "mechanics" and len(rec["cause_history"]) >= 1


def test_stopped_run_message_has_residual_history(tmp_path):
    """The stop message itself carries the residual history: one line per retry with the
    first and last residual norms of the failing solve (equal to those on
    ``err.__cause__.history`` for the last retry), and a remedy for each kind of failure
    among the retries: more Newton iterations or a smaller load increment for an
    iteration-limit failure, eps0 and k_res for a line-search failure, and a smaller dt
    for non-finite values."""
    rec = _record(next(r for r in ROWS if r.id == "fixed-eps0=0.09"), tmp_path)
    msg = rec["error"]
    vectors = re.findall(r"\[[-+0-9.e]+(?:, [-+0-9.e]+)*\]", msg)
    assert len(vectors) >= 2, msg
    retries = int(re.search(r"after (\d+) retries", msg).group(1))
    lines = [ln for ln in msg.splitlines() if ln.startswith("  dt = ")]
    assert len(lines) == retries >= 2, msg
    first, last = rec["cause_history"][0], rec["cause_history"][-1]
    n = len(rec["cause_history"])
    first_shown = "[" + ", ".join(f"{v:.3g}" for v in first) + "]"
    shown = (f"{first_shown} (1 iterate)" if n == 1 else  # failed at its first iterate
             first_shown + " -> [" + ", ".join(f"{v:.3g}" for v in last) + f"] ({n} iterates)")
    assert lines[-1].endswith("mechanics: " + shown), (lines[-1], shown)
    assert "failing: mechanics (Newton" in msg
    lines = msg.splitlines()
    remedies = [ln for ln in lines if ln.startswith(("Remedy:", "Also failed ("))]
    assert remedies, msg
    if "no convergence in" in msg:
        assert any("NewtonOptions.max_its" in ln for ln in remedies), remedies
    if "line search" in msg:
        assert any("eps0" in ln and "k_res" in ln for ln in remedies), remedies
    if "non-finite values" in msg:
        assert any(ln.startswith("Also failed (non-finite values") and "smaller dt" in ln
                   for ln in remedies), remedies
    # the damage-increment control redoing a step is no failure and has no remedy
    assert "Also failed (damage-increment control" not in msg, msg


# -- no volumetric locking at K / mu = 1e4 ----------------------------------------------------
def _p22_profile(n, K, formulation):
    """Case I without damage (so that the stress field is comparable across meshes) at
    t = 0.1 s: P22 at 48 cell-centred points along the paper's line X2 = L_R / 2."""
    case = make_case("case1", mesh_size=n, end_time=0.1, overrides={"K": K}, grading=0.0,
                     quarter=False)
    scene = dataclasses.replace(case.scene, physics=("thermal", "freezing", "mechanics"),
                                groups=(("thermal", "freezing"), ("mechanics",)),
                                time_step=TimeStepOptions(substep_scheme="backward-euler"),
                                mechanics_formulation=formulation)
    sim = Simulation(scene)
    sim.run()
    (x0, y0), (x1, _) = case.line
    h = (x1 - x0) / 48
    prof = line_profile(sim, (x0 + h / 2, y0 + 1e-6 * h), (x1 - h / 2, y0 + 1e-6 * h), n=48,
                        names=["P22"])
    return np.asarray(prof["P22"])


def test_no_volumetric_locking_at_K_over_mu_1e4():
    """Mixed u-p at K = 1e4 mu: the peak |P22| along the line (the frozen boundary layer in
    compression) is the same on 6 x 6 and 12 x 12 cells (1384.0 and 1384.6 Pa measured;
    1266 Pa at 24 x 24, where the layer starts to be resolved), and it does not grow with K
    (K = 1e3 mu: 0.12 % lower). The displacement formulation on the same 6 x 6 mesh locks:
    its peak is > 100 x larger (7.2e5 Pa, 520 x, measured) and grows ~ K."""
    mixed6 = np.max(np.abs(_p22_profile(6, 1e8, "mixed")))
    mixed12 = np.max(np.abs(_p22_profile(12, 1e8, "mixed")))
    mixed6_soft = np.max(np.abs(_p22_profile(6, 1e7, "mixed")))
    disp6 = np.max(np.abs(_p22_profile(6, 1e8, "displacement")))
    print(f"max |P22| [Pa]: mixed n=6 {mixed6:.1f}, n=12 {mixed12:.1f}, n=6 K=1e3 mu "
          f"{mixed6_soft:.1f}; displacement n=6 {disp6:.4g}")
    assert abs(mixed6 - mixed12) <= 0.01 * mixed12
    assert abs(mixed6 - mixed6_soft) <= 0.01 * mixed6
    assert 500.0 < mixed6 < 5000.0  # of order 3 mu eps0 (= 900 Pa), not of K eps0
    assert disp6 > 100.0 * mixed6


# -- the matrix as a table (docs/stability.md) ------------------------------------------------
def _table(records, rows) -> str:
    lines = [("| row | setting | n | end [s] | outcome | steps | retries | substeps "
              "(failed) | unconverged | dt taken [s] | d_max | wall [s] |"),
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in records:
        outcome = r["outcome"]
        row = rows[r["row"]]
        if r["outcome"] == "converged":
            try:
                check_completed(r)
                if row.expect is not None:
                    row.expect(r)
            except AssertionError as err:
                outcome = f"converged, but: {str(err).splitlines()[0]}"
        else:  # the headline of the stop message (the rest is printed on stderr)
            outcome = f"stopped: {r['error'].splitlines()[0]}"
        dts = ("-" if r["dt_max_taken"] == 0 else
               f"{r['dt_min_taken']:.3g} .. {r['dt_max_taken']:.3g}")
        lines.append(f"| {r['row']} | {r['setting']} | {r['n']} | {r['end_time']:g} | "
                     f"{outcome} | {r['steps']} | {r['retries']} | {r['substeps']} "
                     f"({r['substep_retries']}) | {r['unconverged_steps']} | {dts} | "
                     f"{r['d_max']:.3g} | {r['wall']:.1f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(description="run the stability matrix once, print the table")
    p.add_argument("--size", type=int, default=CI_SIZE)
    p.add_argument("--end-time", type=float, default=CI_END)
    p.add_argument("--rows", nargs="*", default=None, help="row ids (default: all)")
    p.add_argument("--json", default=None, help="also write the records to this file")
    a = p.parse_args()
    records = []
    for row in ROWS:
        if a.rows and row.id not in a.rows:
            continue
        rec = run_row(row, None if a.size == CI_SIZE else a.size, a.end_time)
        print(_stats_line(rec), file=sys.stderr, flush=True)
        records.append(rec)
        if a.json:
            with open(a.json, "w") as fh:
                json.dump(records, fh, indent=1, default=str)
    print(_table(records, {r.id: r for r in ROWS}))
