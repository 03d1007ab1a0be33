"""``ngcryo.freezing_scene``, a user's own scene from Python: the same scene as Case I's
builder (another construction, ``ngcryo.cases._base_scene``) and as the equivalent scene
file, stepped to the same max d; bad arguments refused in one line before assembly."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from ngsolve import x, y

import ngcryo as nc
from ngcryo.cases import L_R, T_COLD, case1
from ngcryo.geometry import read_gmsh, square_mesh

ROOT = Path(__file__).resolve().parents[1]
PLATE = ROOT / "geometries" / "plate_hole_v22.msh"  # 2 x 1 mm, a hole; Gmsh groups


def _values(cf, mesh):
    """A number, or a CF at every vertex."""
    if isinstance(cf, (int, float)):
        return np.array([float(cf)])
    pts = np.array([v.point for v in mesh.vertices])[:, :mesh.dim]
    return np.asarray(cf(mesh(*pts.T))).ravel()


def _same_scene(a, b):
    """Every Scene field equal, the initial fields equal at every vertex."""
    for f in dataclasses.fields(a):
        if f.name not in ("mesh", "initial"):
            assert getattr(a, f.name) == getattr(b, f.name), f.name
    assert set(a.initial) == set(b.initial)
    for key in a.initial:
        assert np.array_equal(_values(a.initial[key], a.mesh), _values(b.initial[key], b.mesh))


def _run(case):
    """(steps, max d after every step)."""
    sim = nc.Simulation(case.scene)
    d = [float(np.max(sim.store.gf["d"].vec.FV().NumPy())) for _ in sim.steps()]
    return sim.step_count, d


def test_case1_from_the_factory_is_case1():
    """Case I's set-up given to freezing_scene (the whole 4 x 4 square at 193 K, the
    paper's seed eq. ic_c with its distance, the case's pins) is the scene case1() builds,
    field by field, and takes the same steps to the same max d, bit for bit."""
    ref = case1(n=4, quarter=False, grading=0.0, end_time=0.5)
    dist = nc.cases._min(nc.cases._min(x, L_R - x), nc.cases._min(y, L_R - y))
    mine = nc.freezing_scene(
        square_mesh(L_R, n=4), end_time=0.5, temperature={"left|right|top|bottom": T_COLD},
        seed={"distance": dist, "thickness": 0.02 * L_R, "steepness": 80.0 / L_R},
        pins=ref.scene.pins, output_times=[0.0], reference_length=L_R, name="case1")
    _same_scene(ref.scene, mine.scene)
    assert mine.t_R == ref.t_R
    assert mine.instants == tuple(t for t in ref.instants if t <= 0.5)
    run = _run(mine)
    assert run == _run(ref)
    assert run[0] >= 5 and run[1][-1] > 0.005  # damage has grown


SCENE = """name = "plate"
[geometry]
file = "{msh}"
[boundary."left|right|top|bottom".convection]
h = 2000.0
T_bath = {{csv = "bath.csv"}}
[boundary.hole]
heat_flux = -50.0
[initial.seed]
boundaries = ["left", "right", "top", "bottom"]
thickness = 5e-5
[timing]
end_time = 0.6
dt = 0.2
output_times = [0.0, 0.3, 0.6]
[outputs]
probe = [0.0005, 0.0005]
vtk_times = [0.1]
[outputs.probes]
edge = [0.0001, 0.0005]
"""
BATH = "# bath\ntime_s,T_K\n0,273\n0.25,213\n1,193\n"


def test_factory_is_the_equivalent_scene_file(tmp_path):
    """A Gmsh plate cooled through convection to a bath from a CSV table, with a heat flux
    on its hole and a seed on its outer edges: the scene file and the factory give the
    same Scene (the cases' recipe, automatic pins, the table's kinks landed on) and the
    same steps and max d."""
    (tmp_path / "bath.csv").write_text(BATH)
    (tmp_path / "plate.toml").write_text(SCENE.format(msh=PLATE))
    from_file = nc.load_scene(tmp_path / "plate.toml")
    bath = nc.PiecewiseLinear((0.0, 0.25, 1.0), (273.0, 213.0, 193.0))
    mine = nc.freezing_scene(
        read_gmsh(PLATE), end_time=0.6, dt=0.2, name="plate",
        convection={"left|right|top|bottom": nc.Convection(h=2000.0, T_bath=bath)},
        heat_flux={"hole": -50.0}, output_times=[0.0, 0.3, 0.6], probe=(5e-4, 5e-4),
        vtk_times=[0.1], probes={"edge": (1e-4, 5e-4)},
        seed={"boundaries": ["left", "right", "top", "bottom"], "thickness": 5e-5})
    _same_scene(from_file.scene, mine.scene)
    assert mine.scene.output_times == (0.0, 0.1, 0.25, 0.3, 0.6)  # the VTK instant, the
    # bath's kink at 0.25 s
    assert mine.extra == {k: v for k, v in from_file.extra.items() if k != "scene_file"}
    assert mine.scene.substep == nc.cases.DEFAULTS.substep  # the cases' multirate recipe
    assert len(mine.scene.pins) == 2  # rigid motion removed: 3 pinned components in 2D
    assert (mine.line, mine.instants, mine.t_R, mine.probe) == (
        from_file.line, from_file.instants, from_file.t_R, from_file.probe)
    run = _run(mine)
    assert run == _run(from_file)
    assert run[0] >= 3 and run[1][-1] > 0.0


def _square():
    return square_mesh(L_R, n=2)


def test_front_increment_is_the_step_controls_phi_target():
    """``front_increment`` is the step control's target change of phi, everything else of
    the cases' step control kept; left out, the cases' 0.2 (``DEFAULTS.front_increment``)."""
    plain = nc.freezing_scene(_square(), end_time=1.0).scene.time_step
    assert plain.target_change["phi"] == nc.cases.DEFAULTS.front_increment == 0.2
    fine = nc.freezing_scene(_square(), end_time=1.0, front_increment=0.05).scene.time_step
    assert fine == dataclasses.replace(plain, target_change={**plain.target_change,
                                                             "phi": 0.05})


#: keyword arguments with one bad entry, and what the one-line message must contain
BAD = [
    ({"mesh": "organ.msh"}, ["mesh = 'organ.msh'", "ngsolve.Mesh"]),
    ({"material": {"G_c": 1.0}}, ["material = {'G_c': 1.0}", "Material"]),
    ({"end_time": -1.0}, ["end_time = -1.0", "> 0"]),
    ({"dt": 5.0}, ["dt = 5.0", "(0, end_time = 1]"]),
    ({"recipe": "fast"}, ["recipe = 'fast'", "'cases', 'default'"]),
    ({"recipe": "default", "substep": 0.01}, ["substep = 0.01", "recipe = 'cases'"]),
    ({"front_increment": 1.5}, ["front_increment = 1.5", "(0, 1] (a change of phi)"]),
    ({"recipe": "default", "front_increment": 0.1},
     ["front_increment = 0.1", "recipe = 'cases'"]),
    ({"seed": {"boundaries": "tpo", "thickness": 2e-4}},
     ["seed['boundaries'] = 'tpo'", "matches no boundary", "'top'"]),
    ({"seed": {"thickness": -1e-4}}, ["seed['thickness'] = -0.0001", "> 0"]),
    ({"seed": {"thikness": 2e-4}}, ["seed['thikness'] = 0.0002", "did you mean 'thickness'"]),
    ({"seed": {"thickness": 2e-4}, "initial": {"phi": 0.5}}, ["seed = ", "not both"]),
    ({"seed": {"thickness": 2e-4}, "physics": ["thermal"]}, ["seed = ", "'freezing'"]),
    ({"output_times": [0.0, 2.0]}, ["output_times = [0.0, 2.0]", "end_time = 1"]),
    ({"probe": (0.02, 0.005)}, ["probe = [0.02, 0.005]", "outside the mesh"]),
    ({"lines": {"a b": ((0.0, 0.0), (0.01, 0.01))}}, ["lines['a b'] = ", "names a file"]),
    ({"output_tau": [0.0, 1.0]}, ["output_tau = [0.0, 1.0]", "end_time / t_R"]),
    ({"temperature": {"tpo": 193.0}}, ["temperature['tpo'] = 'tpo'", "matches no boundary",
                                       "'top'"]),
    ({"convection": {"top": (1000.0, 193.0)}},
     ["convection['top'] = (1000.0, 193.0)", "Convection(h, T_bath)"]),
    ({"physics": ["thermal", "freezng"]}, ["physics = ['thermal', 'freezng']",
                                           "'freezing'"]),
]


@pytest.mark.parametrize("kw, needles", BAD, ids=[n[0] for _, n in BAD])
def test_bad_input_names_the_argument(monkeypatch, kw, needles):
    """One line: ``freezing_scene: <argument> = <value>: <allowed>``; no seed distance is
    computed and nothing is simulated."""
    import ngcryo.seed

    computed = []
    monkeypatch.setattr(ngcryo.seed, "boundary_distance",
                        lambda *a, **k: computed.append(a) or pytest.fail("computed"))
    args = {"mesh": _square(), "end_time": 1.0, **kw}
    with pytest.raises(ValueError) as err:
        nc.freezing_scene(args.pop("mesh"), **args)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("freezing_scene: "), msg
    for needle in needles:
        assert needle in msg, msg
    assert not computed
