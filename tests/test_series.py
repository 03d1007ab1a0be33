"""Per-step integral quantities (ngcryo.output.SeriesRecorder, series.csv of ``ngcryo run``):
each against an independent value -- the AT2 profile's crack energy G_c H, exact integrals
of prescribed phi and d, the closed-form neo-Hookean energy of a homogeneous stretch -- and
a short Case I run whose series.csv agrees with its summary.json."""

import csv
import json
import math

import numpy as np
import pytest
from ngsolve import CoefficientFunction, IfPos, exp, x, y
from ngsolve.meshes import MakeStructured2DMesh

import ngcryo as nc
from ngcryo.case_runner import make_case, run_case
from ngcryo.output import SERIES_COLUMNS, SeriesRecorder

MATERIAL = nc.representative_cases()
G_C, ELL = MATERIAL.damage.G_c, MATERIAL.damage.l


def _sim(nx, ny, length, height, physics=("thermal", "freezing", "mechanics", "damage")):
    """A Simulation on the strip [0, length] x [0, height] (structured quads), initialised;
    the tests overwrite its fields with prescribed ones (no step is taken)."""
    mesh = MakeStructured2DMesh(quads=True, nx=nx, ny=ny,
                                mapping=lambda a, b: (length * a, height * b))
    scene = nc.Scene(mesh=mesh, material=MATERIAL, physics=list(physics), end_time=1.0,
                     dt=1.0, temperature=({"left": MATERIAL.thermal.T_m}
                                          if "thermal" in physics else {}))
    sim = nc.Simulation(scene)
    sim.initialise()
    return sim


def _set(sim, symbol, cf):
    sim.store.gf[symbol].Interpolate(CoefficientFunction(cf))


def _read(path):
    with open(path) as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    return rows


# -- crack energy ----------------------------------------------------------------------------
def _crack_energy_error(nx):
    """Relative error of Gamma for d = exp(-|x - x0| / l) across a strip of length 20 l and
    height H = 2 l (x0 in the middle, on a node): the exact value G_c H (1 - exp(-10 l / l
    * 2)) = G_c H to 2e-9 -- the 1D AT2 optimal profile has int (d^2/(2l) + l/2 d'^2) dx = 1
    on the whole line."""
    length, height = 20 * ELL, 2 * ELL
    sim = _sim(nx, 2, length, height, physics=("mechanics", "damage"))
    _set(sim, "d", exp(-IfPos(x - length / 2, x - length / 2, length / 2 - x) / ELL))
    gamma = SeriesRecorder(sim).values()["crack_energy"]
    exact = G_C * height * (1.0 - math.exp(-length / ELL))
    return gamma / exact - 1.0


def test_crack_energy_of_the_at2_profile_is_gc_times_crack_length():
    """Gamma of the AT2 optimal profile equals G_c x crack length (H per unit thickness)
    within 2 % at h = l/10. The only error is the P1/Q1 interpolation of the profile (the
    integral of the interpolant is exact): it is O(h^2) and positive, (h/l)^2 / 24 to
    leading order (measured: 1.67e-3 at h = l/5, 4.17e-4 at h = l/10) -- so halving h
    must cut it by about 4 (asserted: more than 3)."""
    coarse = _crack_energy_error(100)  # h = l / 5
    fine = _crack_energy_error(200)  # h = l / 10
    print(f"crack energy: relative error {coarse:.3e} at h = l/5, {fine:.3e} at h = l/10")
    assert 0 < fine < 0.02
    assert coarse / fine > 3.0


# -- frozen and damaged fractions ------------------------------------------------------------
def test_frozen_fraction_of_a_prescribed_phi():
    """phi = x / a for x < a, 1 beyond (a on a node, so the interpolant is phi itself):
    int (1 - phi) dV / V = (a H / 2) / (L H) = a / (2 L), to round-off."""
    length, height, a = 1e-2, 2e-3, 3e-3  # nx = 10: a is the node x = 3 h
    sim = _sim(10, 2, length, height)
    _set(sim, "phi", IfPos(x - a, 1.0, x / a))
    value = SeriesRecorder(sim).values()["frozen_fraction"]
    assert value == pytest.approx(a / (2 * length), rel=1e-12)


def test_damaged_fraction_of_a_prescribed_d():
    """d = x / L (linear, so exactly its P1/Q1 interpolant): {d > 0.1} = {x > 0.1 L}, of
    area fraction 0.9. On 7 cells the level set x = 0.1 L crosses one column of cells
    (fraction 1/7 of the area). The indicator's Gauss rule (order 8: 5 x 5 points) is exact
    on every other cell; on the crossed one it misplaces the jump by at most one Gauss
    point's share of the cell width, the largest 1D weight 0.2844 of 5-point Gauss:
    |error| <= 0.2844 / 7. With the level set on a cell edge (10 cells) it is exact."""
    length, height = 1e-2, 1e-3
    sim = _sim(7, 1, length, height, physics=("mechanics", "damage"))
    _set(sim, "d", x / length)
    value = SeriesRecorder(sim).values()["damaged_fraction"]
    print(f"damaged fraction {value:.6f}, exact 0.9")
    assert abs(value - 0.9) <= 0.2844 / 7
    # the same with the level set on a cell edge (x = 0.1 L with 10 cells): exact
    sim = _sim(10, 1, length, height, physics=("mechanics", "damage"))
    _set(sim, "d", x / length)
    assert SeriesRecorder(sim).values()["damaged_fraction"] == pytest.approx(0.9, rel=1e-12)


# -- elastic energy --------------------------------------------------------------------------
def test_elastic_energy_of_a_homogeneous_stretch():
    """u = (lambda_1 - 1) X_1 e_1 + (lambda_2 - 1) X_2 e_2 with pure ice at T_m (phi = 0, so
    eps^T = eps0), p = K ln J^e (the mixed form's stationary pressure) and a uniform d:
    int psi_el dV = V g_d(d) [mu/2 (J^e^(-2/3) tr C^e - 3) + K/2 (ln J^e)^2] with
    F^e = diag(lambda_1, lambda_2, 1) / (1 + eps0) (plane strain), to round-off -- all
    fields are in their finite-element spaces."""
    el, dmg = MATERIAL.elastic, MATERIAL.damage
    l1, l2, d0 = 1.10, 0.97, 0.3
    length, height = 1e-2, 5e-3
    sim = _sim(4, 2, length, height)
    assert sim.fields["mechanics"].formulation == "mixed"
    lam = 1.0 + el.eps0
    Fe = np.array([l1, l2, 1.0]) / lam
    Je = float(np.prod(Fe))
    psi0 = 0.5 * el.mu * (Je ** (-2.0 / 3.0) * float(np.sum(Fe**2)) - 3.0) + 0.5 * el.K * (
        math.log(Je)) ** 2
    g = (1.0 - dmg.k_res) * (1.0 - d0) ** 2 + dmg.k_res
    _set(sim, "T", MATERIAL.thermal.T_m)
    _set(sim, "phi", 0.0)
    _set(sim, "d", d0)
    _set(sim, "u", ((l1 - 1.0) * x, (l2 - 1.0) * y))
    _set(sim, "p", el.K * math.log(Je))
    value = SeriesRecorder(sim).values()["elastic_energy"]
    assert value == pytest.approx(g * psi0 * length * height, rel=1e-9)


def test_inactive_fields_leave_empty_cells(tmp_path):
    """A scene without freezing and damage: their columns are empty (None), not 0."""
    sim = _sim(2, 1, 1e-2, 1e-2, physics=("mechanics",))
    rec = SeriesRecorder(sim, tmp_path / "series.csv")
    rec.start()
    rec.record(0.5)
    rows = _read(tmp_path / "series.csv")
    assert [r["d_max"] for r in rows] == [""] and rows[0]["frozen_fraction"] == ""
    assert float(rows[0]["time"]) == 0.5 and float(rows[0]["elastic_energy"]) == 0.0
    assert set(rec.digest()) == {"elastic_energy"}


# -- end to end ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def case1_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("case1_series")
    summary = run_case(make_case("case1", mesh_size=8, end_time=0.1), out, progress=False)
    return out, summary


def test_case1_series_one_row_per_step_and_summary(case1_run):
    """series.csv has one row per accepted step (the last at the end time); its last d_max
    is summary.json's d_max exactly (same samples), its integral columns' last values and
    maxima are the summary's end and peak; and the frozen fraction never decreases (Case I
    only cools: the ice grows). series.png is written."""
    out, summary = case1_run
    rows = _read(out / "series.csv")
    assert list(rows[0]) == list(SERIES_COLUMNS)
    saved = json.loads((out / "summary.json").read_text())
    assert len(rows) == saved["steps"] == summary["steps"] > 0
    t = np.array([float(r["time"]) for r in rows])
    assert np.all(np.diff(t) > 0) and t[-1] == pytest.approx(0.1, rel=1e-12)
    assert float(rows[-1]["d_max"]) == saved["d_max"]
    for name in ("crack_energy", "elastic_energy", "frozen_fraction", "damaged_fraction"):
        v = np.array([float(r[name]) for r in rows])
        assert saved[name]["end"] == v[-1], name
        assert saved[name]["peak"] == v.max(), name
        assert saved[name]["peak_time"] == t[int(np.argmax(v))], name
    frozen = np.array([float(r["frozen_fraction"]) for r in rows])
    assert np.all(np.diff(frozen) >= -1e-12) and frozen[-1] > frozen[0]
    assert (out / "series.png").stat().st_size > 1000


def test_series_restore_drops_rows_after_the_checkpoint(case1_run, tmp_path):
    """restore() keeps exactly the checkpoint's rows (values bit for bit) and rewrites the
    file; recording continues after them."""
    out, _ = case1_run
    from ngcryo import checkpoint

    sim = nc.Simulation(make_case("case1", mesh_size=8, end_time=0.1).scene)
    ck = checkpoint.load(sim, out / "checkpoint")
    arrays = {k[len("series/"):]: v for k, v in ck.extra_arrays.items()
              if k.startswith("series/")}
    rows = _read(out / "series.csv")
    path = tmp_path / "series.csv"
    path.write_text("stale,rows\n1,2\n")
    rec = SeriesRecorder(sim, path)
    rec.restore({k: v[:3] for k, v in arrays.items()})
    again = _read(path)
    assert again == rows[:3]
    rec.record(1.0)
    assert len(_read(path)) == 4 and float(_read(path)[-1]["time"]) == 1.0
