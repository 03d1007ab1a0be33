"""The frozen seed layer of eq. (ic_c) on any mesh (``ngcryo.seed``).

ngcryo shall compute the distance to named boundaries exactly at the mesh vertices, in 2D
and 3D, and give the paper's initial phase field of a layer of given thickness (§5,
eq. ic_c) on those boundaries only.
"""

from __future__ import annotations

import numpy as np
import pytest
from netgen import occ
from ngsolve import Mesh
from ngsolve.meshes import MakeStructured3DMesh

from ngcryo.geometry import square_mesh
from ngcryo.seed import boundary_distance, seed_layer

A, B, C = 2e-3, 1.5e-3, 1e-3  # box edges [m]


@pytest.fixture(scope="module")
def box():
    """An unstructured tetrahedral box [0, A] x [0, B] x [0, C] with named faces."""
    shape = occ.Box(occ.Pnt(0, 0, 0), occ.Pnt(A, B, C))
    for name, face in (("xmin", shape.faces.Min(occ.X)), ("xmax", shape.faces.Max(occ.X)),
                       ("ymin", shape.faces.Min(occ.Y)), ("ymax", shape.faces.Max(occ.Y)),
                       ("zmin", shape.faces.Min(occ.Z)), ("zmax", shape.faces.Max(occ.Z))):
        face.name = name
    return Mesh(occ.OCCGeometry(shape).GenerateMesh(maxh=0.4e-3))


def _vertex_values(mesh, gf):
    pts = np.array([v.point for v in mesh.vertices])
    return pts, gf.vec.FV().NumPy()[:len(pts)]


def test_distance_to_all_faces_of_a_box_is_exact(box):
    """d = min(x, A - x, y, B - y, z, C - z) at every vertex, to round-off."""
    pts, d = _vertex_values(box, boundary_distance(box))
    exact = np.min(np.column_stack([pts, [A, B, C] - pts]), axis=1)
    assert np.max(np.abs(d - exact)) < 1e-12 * A


def test_distance_to_named_faces_only(box):
    """Only the named faces count: to xmin|zmax, d = min(x, C - z) (a box face is a plane
    and the box convex, so the nearest point of the face is the projection or its edge)."""
    pts, d = _vertex_values(box, boundary_distance(box, "xmin|zmax"))
    exact = np.minimum(pts[:, 0], C - pts[:, 2])
    assert np.max(np.abs(d - exact)) < 1e-12 * A


def test_distance_outside_a_face_reaches_its_edge():
    """Point-to-triangle distance to one triangle of the plane x = 0: the height where the
    projection falls inside it, the distance to its nearest edge where it does not."""
    mesh = MakeStructured3DMesh(hexes=False, nx=2, ny=2, nz=2)
    tri = np.array([[[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]])
    pts, d = _vertex_values(mesh, boundary_distance(mesh, outline=tri))
    # where the projection (0, y, z) falls in the triangle, d is the height x
    inside = pts[:, 1] + pts[:, 2] <= 1
    assert np.max(np.abs(d[inside] - pts[inside, 0])) < 1e-14
    corner = np.argmin(np.linalg.norm(pts - [1.0, 1.0, 1.0], axis=1))
    # (1, 1, 1): nearest point (0, 0.5, 0.5) on the hypotenuse
    assert d[corner] == pytest.approx(np.sqrt(1 + 2 * 0.25), rel=1e-14)


def test_layer_thickness(box):
    """phi_i = 1/2 at the given thickness from the named boundaries, ~0 on them and 1 deep
    inside; the default steepness gives the cases' boundary value 1/2 (1 + tanh(-1.6))."""
    thickness = 0.25e-3
    phi = seed_layer(box, "xmin", thickness=thickness)
    at = lambda x: float(phi(box(x, B / 2, C / 2)))
    assert at(thickness) == pytest.approx(0.5, abs=1e-12)  # d linear in x: exact in P1
    assert at(0.0) == pytest.approx(0.5 * (1 + np.tanh(-1.6)), abs=1e-12)
    assert at(A) == pytest.approx(1.0, abs=1e-6)


def test_square_layer_equals_the_cases_initial_phi():
    """On the cases' square, the layer's vertex values are the cases' phi_i of the distance min(x, L - x, y, L - y) (eq. ic_c with gamma = 80/L_R, delta = 0.02 L_R)."""
    L = 10e-3
    mesh = square_mesh(L, n=16)
    phi = seed_layer(mesh, thickness=0.02 * L, steepness=80.0 / L)
    pts = np.array([v.point for v in mesh.vertices])
    d = np.min(np.column_stack([pts, L - pts]), axis=1)
    want = 0.5 * (1 + np.tanh(80.0 / L * (d - 0.02 * L)))
    got = np.array([float(phi(mesh(*p))) for p in pts])
    assert np.max(np.abs(got - want)) < 1e-12


def test_bad_input_names_the_parameter(box):
    with pytest.raises(ValueError, match="matches no boundary.*xmax"):
        seed_layer(box, "outer")
    with pytest.raises(ValueError, match="thickness = -1"):
        seed_layer(box, thickness=-1)
