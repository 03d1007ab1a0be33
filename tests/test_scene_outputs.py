"""Named probes and lines and VTK instants of a scene file's ``[outputs]``: the files of
``ngcryo run`` against the same scene stepped here, the instants landed on exactly, and
points outside the mesh refused."""

import csv
import re

import numpy as np
import pytest

import ngcryo
from ngcryo.case_runner import run_case
from ngcryo.output import line_profile, scalar_fields

SCENE = """name = "two_probes"
[geometry]
shape = "square"
side = 0.01
n = 3
[boundary."left|right|top|bottom"]
temperature = 193.0
[initial]
T = 273.0
[initial.seed]
thickness = 2e-4
[timing]
end_time = 0.2
dt = 0.05
output_times = [0.0, 0.1, 0.2]
[outputs]
probe = [0.005, 0.005]
vtk_times = [0.033, 0.12]
[outputs.probes]
centre = [0.005, 0.005]
corner = [0.002, 0.008]
[outputs.lines]
mid = [[0.0, 0.005], [0.01, 0.005]]
diagonal = [[0.001, 0.001], [0.009, 0.009]]
"""
FIELDS = ["T", "phi", "d", "P11", "P22", "P12", "psi_el"]


def _read(path):
    with open(path) as fh:
        rows = list(csv.reader(line for line in fh if not line.startswith("#")))
    return rows[0], np.array(rows[1:], dtype=float)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """``run_case`` of the scene, and the same scene stepped here (its step times and its
    end state)."""
    folder = tmp_path_factory.mktemp("scene")
    path = folder / "s.toml"
    path.write_text(SCENE)
    run_case(ngcryo.load_scene(path), folder / "out", progress=False)
    sim = ngcryo.Simulation(ngcryo.load_scene(path).scene)
    times = [info.time for info in sim.steps()]
    return folder / "out", sim, times


def test_named_probes_are_the_fields_at_their_points(run):
    out, sim, times = run
    cfs = scalar_fields(sim, FIELDS)
    for name, point in (("centre", (0.005, 0.005)), ("corner", (0.002, 0.008))):
        header, values = _read(out / "probes" / f"{name}.csv")
        assert header == ["time", *FIELDS]
        np.testing.assert_allclose(values[:, 0], times, rtol=1e-9)
        mp = sim.mesh(*point)
        end = [float(cfs[f](mp)) for f in FIELDS]  # (the run refreshes its tangents at
        np.testing.assert_allclose(values[-1, 1:], end, rtol=1e-6)  # restart points)
        assert values[-1, 1] < 273.0  # the point has cooled: not a constant
    # the same run's line "mid" passes through the centre: its sample 200 at the end
    header, mid = _read(out / "lines" / "mid.csv")
    at = mid[(mid[:, 0] == 0.2)][200]
    assert (at[3], at[4]) == (0.005, 0.005)
    _, centre = _read(out / "probes" / "centre.csv")
    np.testing.assert_allclose(centre[-1, 1:], [at[header.index(f)] for f in FIELDS],
                               rtol=1e-9)
    header, single = _read(out / "probe.csv")  # the single form, as before
    assert header == ["time", "psi_el", "phi"]
    _, centre = _read(out / "probes" / "centre.csv")
    np.testing.assert_allclose(single[:, 1:], centre[:, [7, 2]], rtol=1e-9)


def test_named_lines_are_profiles_at_the_output_instants(run):
    out, sim, _ = run
    for name, ends in (("mid", ((0.0, 0.005), (0.01, 0.005))),
                       ("diagonal", ((0.001, 0.001), (0.009, 0.009)))):
        header, values = _read(out / "lines" / f"{name}.csv")
        assert header[:5] == ["time", "tau", "s", "x", "y"]
        assert set(header[5:]) == {*FIELDS, "H"}
        assert sorted(set(values[:, 0])) == [0.0, 0.1, 0.2]
        assert len(values) == 3 * 401
        assert (out / "lines" / f"{name}.png").stat().st_size > 1000
        last = values[values[:, 0] == 0.2]
        direct = line_profile(sim, *ends, names=["T", "d"])
        for f in ("T", "d"):
            np.testing.assert_allclose(last[:, header.index(f)], direct[f], rtol=1e-6)
    assert (out / "profiles.csv").is_file()  # the default line, as before


def test_vtk_at_the_requested_instants_and_the_end(run):
    out, _, times = run
    pvd = (out / "vtk" / "fields.pvd").read_text()
    written = [float(t) for t in re.findall(r'timestep="([^"]+)"', pvd)]
    assert written == pytest.approx([0.033, 0.12, 0.2], rel=1e-12, abs=0)
    for t in (0.033, 0.12):  # a step ends there (dt = 0.05 does not land on them)
        assert min(abs(s - t) for s in times) < 1e-12
    assert len(list((out / "vtk").glob("*.vtu"))) == 3


def _write(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


BAD = [
    (SCENE.replace("corner = [0.002, 0.008]", "corner = [0.02, 0.008]"),
     ("s.toml: outputs.probes.corner = [0.02, 0.008]: lies outside the mesh (its bounding "
      "box is [0, 0.01] x [0, 0.01] m)")),
    (SCENE.replace("mid = [[0.0, 0.005], [0.01, 0.005]]", "mid = [[0.0, 0.02], [0.01, 0.02]]"),
     "s.toml: outputs.lines.mid = [[0.0, 0.02], [0.01, 0.02]]: runs outside the mesh"),
    (SCENE.replace("centre =", '"a b" ='),
     "outputs.probes.a b = [0.005, 0.005]: the name must be letters"),
    (SCENE.replace("vtk_times = [0.033, 0.12]", "vtk_times = [0.033, 0.5]"),
     "outputs.vtk_times = [0.033, 0.5]: must lie in [0, end_time = 0.2]"),
    (SCENE.replace("corner = [0.002, 0.008]", "corner = [0.002, 0.008, 0.0]"),
     "outputs.probes.corner = [0.002, 0.008, 0.0]: must be a point [x, y]"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m[:40] for _, m in BAD])
def test_bad_outputs_are_refused(tmp_path, text, message):
    with pytest.raises(ValueError) as err:
        ngcryo.load_scene(_write(tmp_path, text))
    assert "\n" not in str(err.value) and message in str(err.value), str(err.value)


def test_a_shorter_run_drops_the_later_vtk_instants(tmp_path):
    case = ngcryo.load_scene(_write(tmp_path, SCENE), end_time=0.1)
    assert case.extra["vtk_times"] == (0.033,)
    assert 0.033 in case.scene.output_times and 0.12 not in case.scene.output_times
