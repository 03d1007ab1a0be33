"""The coupled T--phi--u--p--d model in 3D (paper §3--§4 in three dimensions).

ngcryo shall run all four fields on a tetrahedral mesh with the representative cases'
recipe (``ngcryo.cases.DEFAULTS``): a 2 mm cube at T_m with the cases' frozen seed layer
(eq. ic_c, ``ngcryo.seed_layer``), 193 K on its faces and three pins, for 0.3 s. The mesh
is mirror-symmetric about X_1 = L/2 and so are the data (the pins lie in the mirror
plane), so every field must be mirror-symmetric to solver round-off; phi and d stay in
[0, 1], d never decreases, and T stays between the cold boundary and T_m. The same
recipe cools a small cryovial-like cylinder through a heat-transfer coefficient.
"""

from __future__ import annotations

import numpy as np
import pytest
from netgen import occ
from netgen.meshing import Element2D, Element3D, FaceDescriptor, MeshPoint, Pnt
from netgen.meshing import Mesh as NetgenMesh
from ngsolve import BND, VOL, Mesh

import ngcryo as nc
from ngcryo.cases import DEFAULTS, L_R, T_COLD
from ngcryo.geometry import cryovial_mesh

SIDE = 2e-3  #: cube edge [m]
END = 0.3  #: end time [s]


def mirrored_cube(side: float, maxh: float):
    """A tetrahedral mesh of [0, side]^3, mirror-symmetric about X_1 = side/2: the half
    [0, side/2] x [0, side]^2 meshed by Netgen and reflected (vertices on the plane
    shared, reflected tetrahedra reordered to keep their orientation); boundary "outer"."""
    half = occ.Box(occ.Pnt(0, 0, 0), occ.Pnt(side / 2, side, side))
    half.faces.name = "outer"
    half.faces.Max(occ.X).name = "mirror"
    m = Mesh(occ.OCCGeometry(half).GenerateMesh(maxh=maxh))
    pts = np.array([v.point for v in m.vertices])
    on_plane = np.abs(pts[:, 0] - side / 2) < 1e-9 * side
    ng = NetgenMesh(dim=3)
    ids = [ng.Add(MeshPoint(Pnt(*p))) for p in pts]
    mirror = [ids[i] if on_plane[i] else ng.Add(MeshPoint(Pnt(side - p[0], p[1], p[2])))
              for i, p in enumerate(pts)]
    fd = ng.Add(FaceDescriptor(surfnr=1, domin=1, domout=0, bc=1))
    ng.SetBCName(0, "outer")
    names = m.GetBoundaries()
    for el in m.Elements(BND):
        if names[el.index] == "mirror":  # inside the whole cube
            continue
        nrs = [v.nr for v in el.vertices]
        ng.Add(Element2D(fd, [ids[i] for i in nrs]))
        ng.Add(Element2D(fd, [mirror[i] for i in nrs[::-1]]))
    for el in m.Elements(VOL):
        nrs = [v.nr for v in el.vertices]
        ng.Add(Element3D(1, [ids[i] for i in nrs]))
        ng.Add(Element3D(1, [mirror[i] for i in [nrs[1], nrs[0]] + nrs[2:]]))
    ng.SetMaterial(1, "solid")
    return Mesh(ng)


def _run(mesh, cooled: str, pins, end: float, **thermal):
    """All four fields with the cases' recipe (``DEFAULTS``) and seed layer on ``cooled``;
    the simulation and the fields (T, phi, d) of every accepted step."""
    mat = nc.representative_cases()
    scene = nc.Scene(
        mesh=mesh, material=mat, physics=nc.PHYSICS, end_time=end, dt=min(0.25, end),
        initial={"T": mat.thermal.T_m,
                 "phi": nc.seed_layer(mesh, cooled, thickness=0.02 * L_R,
                                      steepness=80.0 / L_R)},
        pins=pins, groups=DEFAULTS.groups, substep=DEFAULTS.substep, newton=DEFAULTS.newton,
        newton_by_field={"mechanics": DEFAULTS.mechanics_newton},
        staggered=DEFAULTS.staggered, time_step=DEFAULTS.time_step(), **thermal)
    sim = nc.Simulation(scene)
    steps = []
    for _ in sim.steps():
        steps.append({s: sim.store.gf[s].vec.FV().NumPy().copy() for s in ("T", "phi", "d")})
    return sim, steps


@pytest.fixture(scope="module")
def run():
    """The cube (368 tetrahedra) at 193 K on its faces."""
    L = SIDE
    # three corners of the mirror plane: one fully, then X_1 and X_3, then X_1
    pins = [nc.Pin((L / 2, 0, 0), (0, 1, 2)), nc.Pin((L / 2, L, 0), (0, 2)),
            nc.Pin((L / 2, 0, L), (0,))]
    return _run(mirrored_cube(SIDE, 0.5e-3), "outer", pins, END,
                temperature={"outer": T_COLD})


def test_runs_to_the_end_with_damage(run):
    sim, steps = run
    assert sim.mesh.ne == 368
    assert sim.t == pytest.approx(END, rel=1e-12)
    assert len(steps) >= 5
    assert steps[-1]["d"].max() > steps[0]["d"].max() > 0.0  # damage grows


@pytest.mark.parametrize("symbol", ["T", "phi", "d", "p", "u"])
def test_fields_are_mirror_symmetric(run, symbol):
    """f(X) = f(X') at every vertex X and its mirror image X' (u_1 changes sign), relative to
    the field's largest value: below 1e-8 (measured: 4e-14 or less, round-off)."""
    sim, _ = run
    mesh = sim.mesh
    pts = np.array([v.point for v in mesh.vertices])
    mirrored = pts * [-1, 1, 1] + [SIDE, 0, 0]
    gf = sim.store.gf[symbol]
    here = np.array(gf(mesh(*pts.T)))
    there = np.array(gf(mesh(*mirrored.T)))
    if symbol == "u":
        there = there * [-1.0, 1.0, 1.0]
    scale = np.max(np.abs(here))
    assert scale > 0
    assert np.max(np.abs(here - there)) <= 1e-8 * scale


def _check_bounds(sim, steps):
    T_m = sim.scene.material.thermal.T_m
    previous = None
    for k, f in enumerate(steps):
        for s in ("phi", "d"):
            assert f[s].min() >= 0.0 and f[s].max() <= 1.0, (k, s, f[s].min(), f[s].max())
        assert f["T"].min() >= T_COLD - 1e-9 and f["T"].max() <= T_m + 1e-9, k
        if previous is not None:
            assert np.min(f["d"] - previous) >= -1e-12, k
        previous = f["d"]


def test_bounds(run):
    """phi and d in [0, 1] and T in [193 K, T_m] at every step; d non-decreasing."""
    _check_bounds(*run)


def test_cryovial_cooled_by_a_bath():
    """A 2 mm x 4 mm cylinder (199 tetrahedra) with the seed layer on its wall and bottom,
    cooled there by a 193 K bath through h = 1000 W/(m^2 K) (Bi = h r / K = 2; the top is
    insulated), for 0.5 s: it runs to the end, the bounds hold, and the coldest point has
    cooled by more than 40 K while staying above the bath."""
    r = 2e-3
    mesh = cryovial_mesh(radius=r, height=4e-3, maxh=1e-3)
    assert mesh.ne == 199
    pins = [nc.Pin((0, 0, 0), (0, 1, 2)), nc.Pin((r, 0, 0), (1, 2)), nc.Pin((0, r, 0), (2,))]
    sim, steps = _run(mesh, "wall|bottom", pins, 0.5,
                      convection={"wall|bottom": nc.Convection(h=1000.0, T_bath=T_COLD)})
    assert sim.t == pytest.approx(0.5, rel=1e-12)
    _check_bounds(sim, steps)
    T_m = sim.scene.material.thermal.T_m
    assert T_COLD < steps[-1]["T"].min() < T_m - 40.0
