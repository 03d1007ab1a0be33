"""Contour plots of slice planes through a 3D mesh (``ngcryo.output.slice_values``,
``contour_plot`` in 3D, a scene file's ``outputs.slices``): the sampled values are the
field on the plane, blank outside the body, and ``ngcryo run`` plots the chosen planes."""

import numpy as np
import pytest
from matplotlib.image import imread

import ngcryo
from ngcryo.case_runner import run_case
from ngcryo.output import default_slices, slice_values

BOX = """physics = ["thermal"]
[geometry]
shape = "box"
size = [4e-3, 2e-3, 3e-3]
maxh = 1e-3
[initial]
T = "250 + 1000 * x + 2000 * z"
[timing]
end_time = 0.1
dt = 0.05
{outputs}
"""
VIAL = """physics = ["thermal"]
[geometry]
shape = "cryovial"
radius = 5e-3
height = 12.7e-3
maxh = 2.5e-3
[timing]
end_time = 0.1
"""


def _scene(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return ngcryo.load_scene(path)


def _initialised(case):
    sim = ngcryo.Simulation(case.scene)
    sim.initialise()
    return sim


def test_slice_values_are_the_field_on_the_plane(tmp_path):
    """A linear initial T (interpolated exactly on straight tetrahedra) sampled on planes
    of each normal equals the formula at every grid point; the grid spans the box."""
    sim = _initialised(_scene(tmp_path, BOX.format(outputs="")))
    assert default_slices(sim.mesh) == (("x", 2e-3), ("y", 1e-3), ("z", 1.5e-3))
    for normal, at, axes, shape in (("z", 1.1e-3, ("x", "y"), (20, 41)),
                                    ("x", 2.5e-3, ("y", "z"), (41, 27)),
                                    ("y", 0.7e-3, ("x", "z"), (31, 41))):
        data = slice_values(sim, normal, at, n=41, names=["T"])
        assert data["axes"] == axes and data["T"].shape == shape and data["inside"].all()
        U, V = np.meshgrid(data["u"], data["v"])
        xyz = {axes[0]: U, axes[1]: V, normal: at}
        np.testing.assert_allclose(data["T"], 250 + 1000 * xyz["x"] + 2000 * xyz["z"],
                                   rtol=1e-12)


def test_slice_is_blank_outside_the_body(tmp_path):
    """Across the cylinder X_1^2 + X_2^2 <= R^2: NaN outside (beyond its polygonal
    approximation), values inside."""
    sim = _initialised(_scene(tmp_path, VIAL))
    data = slice_values(sim, "z", 6e-3, n=61, names=["T"])
    U, V = np.meshgrid(data["u"], data["v"])
    r = np.hypot(U, V)
    assert np.isnan(data["T"][r > 5e-3 * (1 + 1e-4)]).all()
    assert np.isfinite(data["T"][r < 0.95 * 5e-3]).all()
    assert (r > 5e-3).any() and np.array_equal(np.isfinite(data["T"]), data["inside"])


def test_run_plots_the_chosen_planes(tmp_path):
    """``ngcryo run`` of a 3D scene: contours.png and one panel set per output instant,
    one row per plane (two chosen planes: 2/3 of the height of the default three)."""
    two = _scene(tmp_path, BOX.format(outputs='[outputs]\nslices = [{normal = "z", at = '
                                      '1e-3}, {normal = "x", at = 0.0}]'), "two.toml")
    assert two.extra["slices"] == (("z", 1e-3), ("x", 0.0))
    run_case(two, tmp_path / "two", progress=False)
    run_case(_scene(tmp_path, BOX.format(outputs=""), "three.toml"), tmp_path / "three",
             progress=False)
    heights = {}
    for name in ("two", "three"):
        out = tmp_path / name
        assert {p.name for p in (out / "evolution").iterdir()} == {
            "contours_tau0.png", f"contours_tau{0.1 / two.t_R:.4g}.png"}
        heights[name] = imread(out / "contours.png").shape[0]
    assert heights["two"] / heights["three"] == pytest.approx(2 / 3, rel=0.1)


BAD = [
    (BOX.format(outputs='[outputs]\nslices = [{normal = "w", at = 0.0}]'),
     "s.toml: outputs.slices[0].normal = 'w': allowed: x, y, z"),
    (BOX.format(outputs='[outputs]\nslices = [{normal = "z", at = 5e-3}]'),
     "s.toml: outputs.slices[0].at = 0.005: outside the mesh: its z lies in [0, 0.003] m"),
    (BOX.format(outputs='[outputs]\nslices = [{normal = "z"}]'),
     "s.toml: outputs.slices[0].at: missing"),
    (BOX.format(outputs='[outputs]\nslices = {normal = "z", at = 0.0}'),
     "s.toml: outputs.slices = {'normal': 'z', 'at': 0.0}: must be a list of planes"),
    (('[geometry]\nshape = "square"\nside = 0.01\nn = 2\n[timing]\nend_time = 1.0\n'
      '[outputs]\nslices = [{normal = "z", at = 0.0}]\n'),
     "s.toml: outputs.slices = [{'normal': 'z', 'at': 0.0}]: only for a 3D geometry"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m[8:40] for _, m in BAD])
def test_bad_slices_are_refused(tmp_path, text, message):
    with pytest.raises(ValueError) as err:
        _scene(tmp_path, text)
    assert "\n" not in str(err.value) and message in str(err.value), str(err.value)
