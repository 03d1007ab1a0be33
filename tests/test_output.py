"""Output writers (ngcryo.output): line profiles, recorder, contour plots, VTK, summary.

Each test checks written numbers against an independent truth: the analytical uniaxial
stress (paper eqs. P11/P22), a linear steady temperature, prescribed initial fields, and
numpy extrema of the GridFunction vectors.
"""

import csv
import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from ngsolve import L2, GridFunction, Integrate, x, y
from ngsolve.comp import IntegrationRuleSpace

from ngcryo import Scene, Simulation, output, representative_cases
from ngcryo.geometry import square_annulus_mesh, square_mesh
from ngcryo.validation.uniaxial import analytical_P22, uniaxial_scene

LAMBDA2_MAX = 1.2
TIMES = (0.25, 0.75)  # recorded pseudo-times of the uniaxial run (steps land on k/4)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _lambda2(t):
    return 1.0 + t * (LAMBDA2_MAX - 1.0)


@pytest.fixture(scope="module")
def uniaxial():
    """Mechanics-only uniaxial square, 4 x 4 Q2/Q1, run to lambda_2 = 1.2 in 4 steps."""
    scene = uniaxial_scene(n=4, lambda2_max=LAMBDA2_MAX, steps=4)
    sim = Simulation(scene)
    rec = output.LineProfileRecorder((0.0, 0.5), (1.0, 0.5), times=TIMES, n=41)
    sim.initialise()
    sim.run(callback=rec)
    return sim, rec


def _thermal_scene(physics=("thermal",), n=6, initial=None, **kw):
    side = 10e-3
    mesh = square_mesh(side, n=n)
    return side, Scene(mesh=mesh, material=representative_cases(), physics=physics,
                       initial=initial or {}, **kw)


@pytest.fixture(scope="module")
def thermal_steady():
    """Thermal only, T = 250 K left, 280 K right, dt >> t_R = 171 s: steady linear T."""
    side, scene = _thermal_scene(end_time=3e6, dt=1e6,
                                 temperature={"left": 250.0, "right": 280.0},
                                 initial={"T": 273.0})
    sim = Simulation(scene)
    sim.run()
    return side, sim


def test_line_profile_uniaxial_stress_is_analytical(uniaxial):
    """The line profile of P22 along X2 = 0.5 is constant and equals paper eq. (P22).

    The uniaxial deformation is homogeneous, so P22 = analytical_P22(1.2) at every point
    (relative 1e-9), P11 = P12 = 0 (traction-free sides, no shear), and s, x, y describe the
    sampled segment exactly.
    """
    sim, _ = uniaxial
    prof = output.line_profile(sim, (0.0, 0.5), (1.0, 0.5), n=401)
    exact = analytical_P22(LAMBDA2_MAX, sim.scene.material.elastic)
    assert set(prof) >= {"s", "x", "y", "P11", "P22", "P12", "psi_el"}
    assert "T" not in prof and "d" not in prof and "H" not in prof  # inactive fields
    assert len(prof["s"]) == 401 and prof["inside"].all()
    np.testing.assert_allclose(prof["s"], np.linspace(0.0, 1.0, 401), atol=1e-15)
    np.testing.assert_allclose(prof["x"], prof["s"], atol=1e-15)
    assert np.all(prof["y"] == 0.5)
    assert np.max(np.abs(prof["P22"] / exact - 1.0)) < 1e-9
    assert np.max(np.abs(prof["P11"])) < 1e-9 * exact
    assert np.max(np.abs(prof["P12"])) < 1e-9 * exact


def test_line_profile_thermal_steady_is_linear(thermal_steady):
    """Steady conduction between T = 250 K (X1 = 0) and 280 K (X1 = L): T = 250 + 30 X1/L.

    After three backward-Euler steps of 1e6 s >> t_R = 171 s the transient is below 1e-9 K,
    and the linear solution lies in the P1 space: the profile matches it to 1e-7 K along a
    diagonal line (arbitrary, not mesh-aligned).
    """
    side, sim = thermal_steady
    prof = output.line_profile(sim, (0.0, 0.1 * side), (side, 0.9 * side), n=101)
    assert [k for k in prof if k not in ("s", "x", "y", "inside")] == ["T"]
    truth = 250.0 + 30.0 * prof["x"] / side
    assert np.max(np.abs(prof["T"] - truth)) < 1e-7
    assert prof["s"][-1] == pytest.approx(side * math.hypot(1.0, 0.8), rel=1e-14)



def _annulus_with_linear_T():
    """Square annulus (side 10 mm) with the initial field T = 250 + 1000 X1 [K]."""
    side = 10e-3
    mesh = square_annulus_mesh(side, maxh=side / 8)
    scene = Scene(mesh=mesh, material=representative_cases(), physics=("thermal",),
                  end_time=1.0, dt=1.0, initial={"T": 250.0 + 1000.0 * x})
    sim = Simulation(scene)
    sim.initialise()
    return sim, side


def test_line_profile_outside_points_are_nan():
    """Points in the hole of the square annulus give NaN; all others the field's value.

    Line X2 = 0 across the annulus [-L/2, L/2]^2 minus [-L/4, L/4]^2: NaN exactly where
    |X1| < L/4 (away from the hole's edges by round-off), and there T equals the prescribed
    initial field 250 + 1000 X1 [K] (P1 interpolation of a linear function: exact).
    """
    sim, side = _annulus_with_linear_T()
    n = 201
    prof = output.line_profile(sim, (-side / 2, 0.0), (side / 2, 0.0), n=n)
    X1 = prof["x"]
    hole = np.abs(X1) < side / 4 - 1e-9 * side
    solid = np.abs(X1) > side / 4 + 1e-9 * side
    assert hole.sum() > 50 and solid.sum() > 50
    assert np.all(np.isnan(prof["T"][hole])) and not prof["inside"][hole].any()
    assert np.all(np.isfinite(prof["T"][solid]))
    np.testing.assert_allclose(prof["T"][solid], 250.0 + 1000.0 * X1[solid], rtol=0,
                               atol=1e-9)


def test_recorder_records_exactly_requested_times(uniaxial, tmp_path):
    """LineProfileRecorder keeps exactly the requested instants, each with its own stress.

    Steps land on t = 0.25, 0.5, 0.75, 1; only 0.25 and 0.75 were requested. Each recorded
    P22 equals eq. (P22) at lambda_2(t) = 1 + 0.2 t. The long CSV has 41 rows per instant
    with the requested time, tau = t / t_ref and the same values; the PNG is written.
    """
    sim, rec = uniaxial
    assert rec.recorded_times == list(TIMES)
    assert rec.missing == []
    el = sim.scene.material.elastic
    for t, prof in rec.profiles:
        assert np.max(np.abs(prof["P22"] / analytical_P22(_lambda2(t), el) - 1.0)) < 1e-9
    path = rec.write_csv(tmp_path / "profiles.csv", t_ref=2.0)
    with open(path) as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    assert len(rows) == 2 * 41
    assert list(rows[0])[:5] == ["time", "tau", "s", "x", "y"]
    times = np.array([float(r["time"]) for r in rows])
    assert sorted(set(times)) == list(TIMES)
    np.testing.assert_allclose([float(r["tau"]) for r in rows], times / 2.0, rtol=1e-9)
    P22 = np.array([float(r["P22"]) for r in rows])
    exact = np.array([analytical_P22(_lambda2(t), el) for t in times])
    assert np.max(np.abs(P22 / exact - 1.0)) < 1e-8  # CSV keeps 10 significant digits
    png = rec.plot(tmp_path / "profiles.png", t_ref=2.0)
    assert png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size > 10_000


def test_recorder_ignores_other_times_and_records_t0(uniaxial):
    """A recorder called with non-matching times records nothing; record() labels t = 0.

    A relative tolerance of 1e-9 decides a match: 0.25 (1 + 1e-12) matches 0.25,
    0.25 (1 + 1e-6) does not.
    """
    sim, _ = uniaxial
    rec = output.LineProfileRecorder((0.0, 0.5), (1.0, 0.5), times=[0.0, 0.25], n=5)

    class Info:
        def __init__(self, t):
            self.time = t

    rec(sim, Info(0.25 * (1 + 1e-6)))
    rec(sim, Info(0.5))
    assert rec.profiles == []
    rec(sim, Info(0.25 * (1 + 1e-12)))
    assert rec.recorded_times == [0.25]
    assert rec.missing == [0.0]
    rec.record(sim, time=0.0)
    assert rec.recorded_times == [0.0, 0.25]


def test_contour_plot_is_valid_png(uniaxial, tmp_path):
    """contour_plot writes a PNG (signature, non-trivial size) of the active paper panels.

    For the mechanics-only scene the panels are P11, P22, P12 (T, phi, d are inactive);
    the vertex values it plots equal the analytical P22 at every vertex.
    """
    sim, _ = uniaxial
    path = output.contour_plot(sim, tmp_path / "contour.png", title="uniaxial")
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 20_000
    vals = output.vertex_values(sim, ["P22"])
    assert vals["points"].shape == (sim.mesh.nv, 2)
    exact = analytical_P22(LAMBDA2_MAX, sim.scene.material.elastic)
    assert np.max(np.abs(vals["P22"] / exact - 1.0)) < 1e-9


def test_contour_plot_thermal_on_annulus(tmp_path):
    """contour_plot works on a triangular mesh with a hole; vertex T equals 250 + 1000 X1."""
    sim, side = _annulus_with_linear_T()
    path = output.contour_plot(sim, tmp_path / "annulus.png", length_ref=side)
    assert path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 10_000
    vals = output.vertex_values(sim)
    np.testing.assert_allclose(vals["T"], 250.0 + 1000.0 * vals["points"][:, 0], atol=1e-9)


def test_vtk_series_files_and_pvd_times(uniaxial, tmp_path):
    """VTKSeries writes NGSolve's fields.vtu, fields_step00001.vtu, ... and a .pvd listing
    exactly the written times with those (relative) file names -- also after one write."""
    sim, _ = uniaxial
    series = output.VTKSeries(sim, tmp_path / "vtk")
    times = [0.5, 1.0, 1.25]
    first = series.write(times[0])
    assert first.name == "fields.vtu" and first.stat().st_size > 1000
    root = ET.parse(series.pvd).getroot()
    assert [float(d.get("timestep")) for d in root.iter("DataSet")] == times[:1]
    for t in times[1:]:
        series.write(t)
    root = ET.parse(series.pvd).getroot()
    sets = list(root.iter("DataSet"))
    assert [float(d.get("timestep")) for d in sets] == times
    assert [d.get("file") for d in sets] == ["fields.vtu", "fields_step00001.vtu",
                                             "fields_step00002.vtu"]
    for d in sets:
        assert (tmp_path / "vtk" / d.get("file")).stat().st_size > 1000
    assert series.labels == ["P11", "P22", "P12", "psi_el", "u"]


def test_vtk_file_holds_the_fields_at_the_element_vertices(uniaxial, tmp_path):
    """The VTU read back (meshio): one quad per element with its own four points, P22 the
    analytical uniaxial stress at every point (single precision), P11 = P12 = 0, and the
    displacement homogeneous: u2 - (lambda_2 - 1) X2 and u1 + (1 - lambda_1) X1 constant."""
    import meshio

    sim, _ = uniaxial
    series = output.VTKSeries(sim, tmp_path / "vtk")
    m = meshio.read(series.write(1.0))
    ne = sim.mesh.ne
    assert [(c.type, c.data.shape) for c in m.cells] == [("quad", (ne, 4))]
    assert m.points.shape == (4 * ne, 3) and np.all(m.points[:, 2] == 0.0)
    np.testing.assert_array_equal(np.sort(m.cells[0].data.ravel()), np.arange(4 * ne))
    exact = analytical_P22(LAMBDA2_MAX, sim.scene.material.elastic)
    assert np.max(np.abs(m.point_data["P22"] / exact - 1.0)) < 1e-6
    assert np.max(np.abs(m.point_data["P11"])) < 1e-6 * exact
    assert np.max(np.abs(m.point_data["P12"])) < 1e-6 * exact
    X = m.points.astype(float)
    u = m.point_data["u"].astype(float)
    assert u.shape == (4 * ne, 3) and np.all(u[:, 2] == 0.0)
    stretch2 = u[:, 1] - (LAMBDA2_MAX - 1.0) * X[:, 1]
    assert np.ptp(stretch2) < 1e-6 * LAMBDA2_MAX
    slope1 = np.polyfit(X[:, 0], u[:, 0], 1)
    assert np.max(np.abs(u[:, 0] - np.polyval(slope1, X[:, 0]))) < 1e-6
    assert slope1[0] < 0.0  # lateral contraction under uniaxial tension


def test_vtk_refuses_non_finite(tmp_path):
    """VTKSeries.write raises ValueError (and writes no .vtu) if an unknown holds NaN/Inf."""
    _, scene = _thermal_scene(end_time=1.0, dt=1.0)
    sim = Simulation(scene)
    sim.initialise()
    series = output.VTKSeries(sim, tmp_path / "vtk")
    sim.store.gf["T"].vec.FV().NumPy()[3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        series.write(0.0)
    sim.store.gf["T"].vec.FV().NumPy()[3] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        series.write(0.0)
    assert list((tmp_path / "vtk").glob("*.vtu")) == []


def test_summary_extrema_and_counters(tmp_path):
    """summary's T and phi extrema equal numpy min/max of the (P1) GridFunction vectors.

    Thermal + freezing scene initialised with T = 250 + 2000 X1 [K] and phi = X2 / L, so
    the truths are also 250 / 250 + 2000 L and 0 / 1. Counters are zero before any step;
    the JSON file round-trips.
    """
    _, scene = _thermal_scene(physics=("thermal", "freezing"), n=5, end_time=1.0, dt=1.0,
                              initial={"T": 250.0 + 2000.0 * x, "phi": y / 10e-3})
    sim = Simulation(scene)
    sim.initialise()
    s = output.summary(sim, wall_time=1.5)
    T = sim.store.gf["T"].vec.FV().NumPy()
    phi = sim.store.gf["phi"].vec.FV().NumPy()
    assert s["T_min"] == pytest.approx(float(T.min()), abs=1e-12)
    assert s["T_max"] == pytest.approx(float(T.max()), abs=1e-12)
    assert s["phi_min"] == pytest.approx(float(phi.min()), abs=1e-14)
    assert s["phi_max"] == pytest.approx(float(phi.max()), abs=1e-14)
    assert s["T_min"] == pytest.approx(250.0) and s["T_max"] == pytest.approx(250.0 + 20.0)
    assert s["phi_min"] == pytest.approx(0.0, abs=1e-14) and s["phi_max"] == pytest.approx(1.0)
    assert "d_max" not in s and "P22_abs_max" not in s
    assert (s["steps"], s["passes"], s["factorizations"], s["retries"]) == (0, 0, 0, 0)
    assert s["wall_time"] == 1.5 and s["time"] == 0.0 and s["block_wall"] == {}
    path = output.write_summary(tmp_path / "out" / "summary.json", s)
    assert json.loads(path.read_text()) == s


def test_summary_of_uniaxial_run(uniaxial):
    """Peak |P22| equals eq. (P22) at lambda_2 = 1.2; |P11|, |P12| ~ 0; the cost counters
    equal the sums over sim.history (4 steps, one pass each); each step's block wall is
    part of its step wall (the parts cannot exceed the whole)."""
    sim, _ = uniaxial
    s = output.summary(sim, wall_time=2.0)
    exact = analytical_P22(LAMBDA2_MAX, sim.scene.material.elastic)
    assert s["P22_abs_max"] == pytest.approx(exact, rel=1e-9)
    assert s["P11_abs_max"] < 1e-9 * exact and s["P12_abs_max"] < 1e-9 * exact
    assert s["steps"] == 4 and s["time"] == pytest.approx(1.0)
    assert s["passes"] == sum(i.report.passes for i in sim.history) == 4
    assert s["newton_iterations"] == {
        "mechanics": sum(i.report.newton_iterations["mechanics"] for i in sim.history)}
    assert s["factorizations"] == sum(i.report.factorizations for i in sim.history)
    assert s["block_factorizations"] == {"mechanics": s["factorizations"]}
    for info in sim.history:
        assert set(info.report.block_wall) == {"mechanics"}
        assert 0.0 < info.report.block_wall["mechanics"] <= info.wall
    assert s["block_wall"]["mechanics"] == pytest.approx(
        sum(i.report.block_wall["mechanics"] for i in sim.history), rel=1e-12)
    assert s["block_wall"]["mechanics"] <= s["step_wall"]
    json.dumps(s, allow_nan=False)


def test_history_projection_is_cell_mean():
    """H on an IntegrationRuleSpace is output as its element mean, not point-evaluated.

    With H = X1 X2 set at the quadrature points of a 3 x 3 unit-square quad mesh, the
    projection equals the exact cell mean (x_c y_c for a bilinear function on a
    rectangle), and its integral equals the integral of X1 X2 = 1/4.
    """
    mesh = square_mesh(1.0, n=3)
    irs = IntegrationRuleSpace(mesh, order=2)
    H = GridFunction(irs)
    H.Interpolate(x * y)
    P = output.project_history(H, irs)
    assert isinstance(P.space, type(L2(mesh, order=0)))
    pts = np.array([[(i + 0.5) / 3, (j + 0.5) / 3] for i in range(3) for j in range(3)])
    vals = np.array([P(mesh(px, py)) for px, py in pts])
    np.testing.assert_allclose(vals, pts[:, 0] * pts[:, 1], rtol=1e-12)
    assert Integrate(P, mesh) == pytest.approx(0.25, rel=1e-12)


def test_scalar_fields_with_damage_include_projected_history():
    """With damage active, scalar_fields has d and H (projected, L2 order 0) and refuses
    names of inactive fields."""
    scene = uniaxial_scene(n=2, lambda2_max=1.1, steps=1)
    scene.physics = ("mechanics", "damage")
    sim = Simulation(scene)
    sim.initialise()
    f = output.scalar_fields(sim)
    assert list(f) == ["d", "P11", "P22", "P12", "psi_el", "H"]
    assert f["H"].space.type == "l2ho"
    with pytest.raises(ValueError, match="inactive"):
        output.scalar_fields(sim, ["T"])


def test_summary_cost_per_block_adds_up():
    """A multirate Case I run (8^2, 0.3 s, with retries of its first step: started at the
    full dt, not the cases' dt/64): the per-block factorizations add up to the total, every
    block has its wall time, and the blocks' walls (all attempts) stay within the steps'
    walls (all attempts)."""
    import dataclasses

    from ngcryo.cases import WHOLE_SQUARE, case1

    scene = case1(n=8, end_time=0.3, **WHOLE_SQUARE).scene
    sim = Simulation(dataclasses.replace(scene, time_step=dataclasses.replace(
        scene.time_step, first_step_fraction=1.0)))
    sim.run()
    s = output.summary(sim)
    blocks = {b.name for b in sim.blocks}
    assert set(s["block_factorizations"]) == set(s["block_wall"]) == blocks
    assert sum(s["block_factorizations"].values()) == s["factorizations"] > 0
    assert s["retries"] > 0
    for info in sim.history:
        assert sum(info.report.block_wall.values()) <= info.wall
    assert sum(s["block_wall"].values()) <= s["step_wall"]
    assert min(s["block_wall"].values()) > 0.0
