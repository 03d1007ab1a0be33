"""Representative cases (paper §5) at a tiny size: the run writes its outputs and obeys the
symmetry and bound laws the paper's Case I must satisfy."""

import json

import numpy as np
import pytest

from ngcryo import Simulation
from ngcryo.case_runner import make_case, run_case
from ngcryo.output import line_profile


@pytest.fixture(scope="module")
def case1_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("case1")
    case = make_case("case1", mesh_size=20, end_time=0.1)
    summary = run_case(case, out, progress=False)
    return case, out, summary


def test_case1_writes_outputs(case1_run):
    """ngcryo run case1 shall write profiles, contours, a ParaView series and summary.json."""
    _, out, summary = case1_run
    for name in ("profiles.csv", "profiles.png", "contours.png", "summary.json",
                 "vtk/fields.pvd", "evolution/contours_tau0.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 100, name
    assert json.loads((out / "summary.json").read_text())["steps"] == summary["steps"] > 0


def test_case1_bounds(case1_run):
    """0 <= phi <= 1 (within 1e-6; phi is not clipped: the lumped Allen-Cahn terms keep it
    there) and T between the boundary and initial temperature. (d is projected onto
    [d_old, 1] after every solve; that mechanism is tested in tests/test_damage.py.)"""
    _, _, s = case1_run
    assert s["phi_min"] >= -1e-6 and s["phi_max"] <= 1 + 1e-6
    assert s["T_min"] >= 193.0 - 1e-6 and s["T_max"] <= 273.0 + 1e-6


def test_case1_symmetric_about_midline():
    """Case I is symmetric about X1 = L_R/2: the profiles of T, phi, d and P22 along
    X2 = L_R/2 are mirror images to 1e-6 of their range (the structured mesh and the pins
    respect the symmetry)."""
    case = make_case("case1", mesh_size=20, end_time=0.05, grading=0.0, quarter=False)
    sim = Simulation(case.scene)
    sim.run()
    (x0, y0), (x1, _) = case.line
    # cell-centred samples: P is discontinuous across elements, so no sample may sit on an
    # element edge (where either neighbour may be evaluated)
    h = (x1 - x0) / 200
    prof = line_profile(sim, (x0 + h / 2, y0 + 1e-3 * h), (x1 - h / 2, y0 + 1e-3 * h), n=200,
                        names=["T", "phi", "d", "P22"])
    for name in ("T", "phi", "d", "P22"):
        v = np.asarray(prof[name])
        scale = max(np.ptp(v), 1e-30)
        assert np.max(np.abs(v - v[::-1])) < 1e-6 * scale, name


def test_existing_output_folder_is_refused(tmp_path):
    """A non-empty output folder is refused (ValueError) and left untouched."""
    (tmp_path / "keep.txt").write_text("earlier run")
    with pytest.raises(ValueError, match="not empty"):
        run_case(make_case("case1", mesh_size=10, end_time=0.01), tmp_path, progress=False)
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_blocks_take_their_fields_newton_options():
    """Scene.newton_by_field: the cases' mechanics block has the monotone line search, the
    (T, phi) and damage blocks the scene-wide options."""
    from ngcryo.cases import CASE_MECHANICS_NEWTON, CASE_NEWTON, case1
    from ngcryo.simulation import Simulation

    sim = Simulation(case1(n=4, end_time=0.1).scene)
    options = {b.name: b.options for b in sim.blocks}
    assert options["mechanics"] is CASE_MECHANICS_NEWTON
    assert options["mechanics"].max_growth == 1.0
    assert options["thermal+freezing"] is CASE_NEWTON and options["damage"] is CASE_NEWTON
