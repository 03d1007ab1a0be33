"""Tests for ngcryo.geometry: areas, volumes, boundary names and lengths, slit, 3D solids,
Gmsh import."""

from pathlib import Path

import numpy as np
import pytest
from ngsolve import BND, Integrate

from ngcryo.geometry import (
    boundary_names,
    check_boundaries,
    cryovial_mesh,
    kidney_curve,
    kidney_face,
    kidney_mesh,
    kidney_solid_mesh,
    read_gmsh,
    sent_mesh,
    square_annulus_mesh,
    square_mesh,
)

GEOMETRIES = Path(__file__).resolve().parent.parent / "geometries"
LR = 10e-3  # the paper's L_R = 10 mm


def length(mesh, name):
    return Integrate(1, mesh, BND, definedon=mesh.Boundaries(name))


def contains(mesh, *point):
    """True if the point (x, y[, z]) lies in the mesh (NGSolve raises / gives nr -1
    outside)."""
    try:
        return mesh(*point).nr >= 0
    except Exception:
        return False


def vertices(mesh):
    return np.array([v.point for v in mesh.vertices])


def element_points(mesh):
    pts = vertices(mesh)
    return pts[np.array([[v.nr for v in el.vertices] for el in mesh.Elements()])]


# ------------------------------------------------------------------ square
@pytest.mark.parametrize("quads", [True, False])
def test_square_structured_area_names_lengths(quads):
    """Structured n x n square: area side^2, boundaries bottom/right/top/left of length side."""
    mesh = square_mesh(LR, n=8, quads=quads)
    assert mesh.ne == (64 if quads else 128)
    assert Integrate(1, mesh) == pytest.approx(LR**2, rel=1e-12)
    assert set(boundary_names(mesh)) == {"bottom", "right", "top", "left"}
    for name in ("bottom", "right", "top", "left"):
        assert length(mesh, name) == pytest.approx(LR, rel=1e-12)
    pts = vertices(mesh)
    assert pts.min() == pytest.approx(0) and pts.max() == pytest.approx(LR)


@pytest.mark.parametrize("quads", [True, False])
def test_square_occ_area_names_lengths(quads):
    """OCC square (maxh): same area, names and edge lengths as the structured one."""
    mesh = square_mesh(LR, maxh=LR / 6, quads=quads)
    nverts = {len(el.vertices) for el in mesh.Elements()}
    assert (4 in nverts) if quads else (nverts == {3})
    assert Integrate(1, mesh) == pytest.approx(LR**2, rel=1e-12)
    assert set(boundary_names(mesh)) == {"bottom", "right", "top", "left"}
    for name in ("bottom", "right", "top", "left"):
        assert length(mesh, name) == pytest.approx(LR, rel=1e-12)
    from ngsolve import x, y

    # the names are on the right edges: y = 0 on bottom, x = side on right, ...
    for name, cf in (("bottom", y), ("right", x - LR), ("top", y - LR), ("left", x)):
        assert Integrate(cf * cf, mesh, BND, definedon=mesh.Boundaries(name)) < 1e-20


def test_square_requires_exactly_one_of_n_maxh():
    """square_mesh raises ValueError naming n/maxh unless exactly one of them is given."""
    with pytest.raises(ValueError, match="n.*maxh"):
        square_mesh(LR)
    with pytest.raises(ValueError, match="n.*maxh"):
        square_mesh(LR, n=4, maxh=LR / 4)


# ------------------------------------------------------------------ SENT
H_FINE = 2e-5


@pytest.fixture(scope="module")
def sent():
    return sent_mesh(H_FINE)


def test_sent_area_and_names(sent):
    """SENT: area 1e-6 m^2 (within 1e-12), boundaries bottom/top/left/right/notch."""
    assert abs(Integrate(1, sent) - 1e-6) < 1e-12
    assert {"bottom", "top", "left", "right", "notch"} <= set(boundary_names(sent))
    for name in ("bottom", "top", "right"):
        assert length(sent, name) == pytest.approx(1e-3, rel=1e-12)
    # the left edge is cut at the mouth: two pieces of 0.5 mm
    assert length(sent, "left") == pytest.approx(1e-3, rel=1e-12)
    # interior interface along the expected crack path, tip to right edge
    assert length(sent, "ligament") == pytest.approx(0.5e-3, rel=1e-12)
    assert sent.GetMaterials() == ("solid", "solid")


def test_sent_slit_is_open(sent):
    """The notch has two crack faces (length 2a): no element touches both, mouth node doubled.

    The two faces are meshed independently, so their nodes need not sit at the
    same x; what matters is that no node behind the tip is shared by an element
    above and an element below the slit.
    """
    assert length(sent, "notch") == pytest.approx(2 * 0.5e-3, rel=1e-12)
    pts = vertices(sent)
    yc = 0.5e-3
    on_line = np.abs(pts[:, 1] - yc) < 1e-12
    behind_tip = np.where(on_line & (pts[:, 0] < 0.5e-3 - 1e-12))[0]
    assert len(behind_tip) >= 2 * 0.5e-3 / (2 * H_FINE)
    assert np.sum(pts[behind_tip, 0] == 0.0) == 2  # two mouth nodes at (0, 0.5 mm)
    side = {}  # node -> set of sides (+1 above, -1 below) of the elements using it
    for el in sent.Elements():
        vs = [v.nr for v in el.vertices]
        s = int(np.sign(pts[vs, 1].mean() - yc))
        for v in vs:
            side.setdefault(v, set()).add(s)
    assert all(len(side[v]) == 1 for v in behind_tip), "a notch node is shared across the slit"
    # the tip and the ligament nodes are shared by both sides (material is continuous)
    ahead = np.where(on_line & (pts[:, 0] >= 0.5e-3 - 1e-12))[0]
    assert all(side[v] == {-1, 1} for v in ahead)


def test_sent_refined_band(sent):
    """Elements in the band |y - 0.5 mm| <= bhw, x >= tip - bhw have longest edge <= 1.1 h_fine."""
    bhw = max(10 * H_FINE, 0.05e-3)
    P = element_points(sent)
    hmax = np.max(np.linalg.norm(P - np.roll(P, 1, axis=1), axis=2), axis=1)
    c = P.mean(axis=1)
    band = (np.abs(c[:, 1] - 0.5e-3) <= bhw) & (c[:, 0] >= 0.5e-3 - bhw)
    assert band.sum() > 100
    assert hmax[band].max() <= 1.1 * H_FINE
    assert hmax[~band].max() > 2 * H_FINE  # graded: coarser away from the band


def test_sent_crack_faces_separate(sent):
    """Linear elasticity with u_y = +-delta on top/bottom opens the crack: faces move apart."""
    from ngsolve import (CF, BilinearForm, GridFunction, IfPos, InnerProduct, Sym, Trace,
                         VectorH1, dx, grad, y)

    fes = VectorH1(sent, order=1, dirichlet="bottom|top")
    u, v = fes.TnT()
    eps = lambda w: Sym(grad(w))  # noqa: E731
    mu, lam = 1.0, 1.5
    a = BilinearForm(2 * mu * InnerProduct(eps(u), eps(v)) * dx
                     + lam * Trace(eps(u)) * Trace(eps(v)) * dx).Assemble()
    delta = 1e-6
    gfu = GridFunction(fes)
    gfu.Set(CF((0, IfPos(y - 0.5e-3, delta, -delta))), definedon=sent.Boundaries("top|bottom"))
    r = -(a.mat * gfu.vec)
    gfu.vec.data += a.mat.Inverse(fes.FreeDofs(), inverse="sparsecholesky") * r

    def uy(px, py):
        return gfu(sent(px, py))[1]

    eps_y = 1e-9
    assert uy(0.0, 0.5e-3 + eps_y) - uy(0.0, 0.5e-3 - eps_y) > 1.5 * delta  # mouth opens (~2.2)
    assert uy(0.25e-3, 0.5e-3 + eps_y) - uy(0.25e-3, 0.5e-3 - eps_y) > 0.2 * delta
    # ahead of the tip the material is continuous
    assert abs(uy(0.9e-3, 0.5e-3 + eps_y) - uy(0.9e-3, 0.5e-3 - eps_y)) < 1e-2 * delta


# ------------------------------------------------------------------ annulus
def test_annulus_area_lengths_probe():
    """Annulus: area side^2 - inner^2, perimeters 4 side / 4 inner, probe (-0.375, 0) side inside."""
    mesh = square_annulus_mesh(LR, maxh=LR / 20)
    inner = LR / 2
    assert Integrate(1, mesh) == pytest.approx(LR**2 - inner**2, rel=1e-12)
    assert set(boundary_names(mesh)) == {"outer", "inner"}
    assert length(mesh, "outer") == pytest.approx(4 * LR, rel=1e-12)
    assert length(mesh, "inner") == pytest.approx(4 * inner, rel=1e-12)
    assert contains(mesh, -0.375 * LR, 0)
    assert not contains(mesh, 0, 0)  # the hole
    # probe point is the mid-point of the wall
    assert (-inner / 2 + -LR / 2) / 2 == pytest.approx(-0.375 * LR)


def test_annulus_custom_inner_side():
    """A given inner_side is honoured; inner_side >= side is rejected."""
    mesh = square_annulus_mesh(1.0, inner_side=0.3, maxh=0.1)
    assert Integrate(1, mesh) == pytest.approx(1 - 0.09, rel=1e-12)
    assert length(mesh, "inner") == pytest.approx(1.2, rel=1e-12)
    with pytest.raises(ValueError, match="inner_side"):
        square_annulus_mesh(1.0, inner_side=1.0)


# ------------------------------------------------------------------ kidney
@pytest.fixture(scope="module")
def kidney():
    return kidney_mesh(LR, maxh=LR / 25)


def test_kidney_area_against_independent_values(kidney):
    """Kidney mesh area (P2-curved) matches the OCC face area and the parametric curve's area."""
    t = np.linspace(0, 2 * np.pi, 100001)[:-1]
    x, y = kidney_curve(LR, t)
    shoelace = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    area = Integrate(1, kidney)
    assert area == pytest.approx(kidney_face(LR).mass, rel=1e-5)
    assert area == pytest.approx(shoelace, rel=1e-5)
    perimeter = np.sum(np.hypot(np.diff(x, append=x[0]), np.diff(y, append=y[0])))
    assert length(kidney, "outer") == pytest.approx(perimeter, rel=1e-5)
    assert boundary_names(kidney) == ("outer",)


def test_kidney_dimensions_and_centre(kidney):
    """Kidney: length side, width side/1.8, hilum on the upper side, X2 = 0 line inside."""
    t = np.linspace(0, 2 * np.pi, 20001)
    x, y = kidney_curve(LR, t)
    assert x.max() - x.min() == pytest.approx(LR, rel=1e-9)
    assert (y.max() - y.min()) == pytest.approx(LR / 1.8, rel=1e-6)
    assert y.max() == pytest.approx(-y.min(), rel=1e-6)
    hilum = kidney_curve(LR, np.pi / 2)[1]
    assert 0.1 * LR < hilum < y.max() - 0.08 * LR  # concave, but centre keeps margin
    pts = vertices(kidney)
    assert np.all(np.abs(pts[:, 0]) <= LR / 2 * (1 + 1e-6))
    assert contains(kidney, 0, 0)
    xs = np.linspace(-0.49, 0.49, 99) * LR
    kidney(xs, np.zeros_like(xs))  # line profile along X2 = 0 does not raise
    assert all(contains(kidney, xi, 0) for xi in xs[::7])
    assert not contains(kidney, 0, 0.2 * LR)  # inside the hilum notch = outside the solid


# ------------------------------------------------------------------ 3D solids
def test_kidney_solid_dimensions():
    """The 3D kidney (maxh side/5, 2,000 tetrahedra): its volume is the OCC volume
    0.07653 side^3 (curved P2 boundary), its extents the documented ones, the hilum a
    notch in the top face at X = 0."""
    side = 10e-3
    mesh = kidney_solid_mesh(side, maxh=side / 5)
    assert mesh.dim == 3 and 1000 < mesh.ne < 3000
    assert set(boundary_names(mesh)) == {"outer"} and mesh.GetMaterials() == ("solid",)
    assert Integrate(1, mesh) == pytest.approx(0.076529 * side**3, rel=1e-4)
    pts = np.array([v.point for v in mesh.vertices]) / side
    np.testing.assert_allclose(pts.min(axis=0), [-0.5, -0.2778, -0.136], atol=3e-3)
    np.testing.assert_allclose(pts.max(axis=0), [0.5, 0.2625, 0.136], atol=3e-3)
    assert contains(mesh, 0.0, 0.17 * side, 0.0)
    assert not contains(mesh, 0.0, 0.19 * side, 0.0)  # in the hilum


def test_cryovial_dimensions():
    """1 mL in a 2 mL cryovial: radius 5 mm, fill 12.7 mm; volume and face areas within
    1e-3 of the cylinder's (curved P2 wall), the faces named bottom, top, wall."""
    mesh = cryovial_mesh()
    r, h = 5e-3, 12.7e-3
    assert mesh.dim == 3 and set(boundary_names(mesh)) == {"bottom", "top", "wall"}
    assert Integrate(1, mesh) == pytest.approx(np.pi * r * r * h, rel=1e-3)
    for name, area in (("bottom", np.pi * r * r), ("top", np.pi * r * r),
                       ("wall", 2 * np.pi * r * h)):
        assert Integrate(1, mesh, definedon=mesh.Boundaries(name)) == pytest.approx(
            area, rel=1e-3)
    pts = np.array([v.point for v in mesh.vertices])
    assert pts[:, 2].min() == pytest.approx(0.0, abs=1e-12)
    assert pts[:, 2].max() == pytest.approx(h, rel=1e-12)


# ------------------------------------------------------------------ gmsh
@pytest.mark.parametrize("fname", ["plate_hole_v22.msh", "plate_hole_v41.msh"])
def test_read_gmsh_plate_with_hole(fname):
    """Gmsh-written MSH 2.2 and 4.1 files read with physical names; area, lengths agree."""
    mesh = read_gmsh(GEOMETRIES / fname)
    assert mesh.dim == 2
    assert set(boundary_names(mesh)) == {"bottom", "right", "top", "left", "hole"}
    assert mesh.GetMaterials() == ("tissue",)
    exact = 2e-6 - np.pi * 0.25e-3**2
    assert Integrate(1, mesh) == pytest.approx(exact, rel=2e-2)  # straight-sided hole
    assert length(mesh, "bottom") == pytest.approx(2e-3, rel=1e-12)
    assert length(mesh, "left") == pytest.approx(1e-3, rel=1e-12)
    assert length(mesh, "hole") == pytest.approx(2 * np.pi * 0.25e-3, rel=3e-2)


def test_read_gmsh_versions_agree():
    """The 2.2 and 4.1 files (same Gmsh mesh) give identical meshes."""
    m22 = read_gmsh(GEOMETRIES / "plate_hole_v22.msh")
    m41 = read_gmsh(GEOMETRIES / "plate_hole_v41.msh")
    assert (m22.ne, m22.nv) == (m41.ne, m41.nv)
    assert Integrate(1, m22) == pytest.approx(Integrate(1, m41), rel=1e-14)


def test_read_gmsh_handmade_v22():
    """The hand-written 5-node MSH 2.2 square reads with its names."""
    mesh = read_gmsh(str(GEOMETRIES / "square_handmade_v22.msh"))
    assert mesh.ne == 4
    assert Integrate(1, mesh) == pytest.approx(1e-6, rel=1e-12)
    for name in ("bottom", "right", "top", "left"):
        assert length(mesh, name) == pytest.approx(1e-3, rel=1e-12)


def test_read_gmsh_round_trip(tmp_path):
    """Arrays written by meshio as MSH 2.2 ASCII and binary read back with names, area, lengths."""
    import meshio

    pts = np.array([[0, 0], [2, 0], [2, 1], [0, 1], [1, 0.5]], float) * 1e-3
    tri = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    lines = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    m = meshio.Mesh(
        np.c_[pts, np.zeros(5)], [("line", lines), ("triangle", tri)],
        cell_data={"gmsh:physical": [np.array([1, 2, 1, 2]), np.array([3] * 4)],
                   "gmsh:geometrical": [np.array([1, 2, 3, 4]), np.array([1] * 4)]},
        field_data={"horizontal": np.array([1, 1]), "vertical": np.array([2, 1]),
                    "gel": np.array([3, 2])})
    # (MSH 4.1 is covered by the Gmsh-written plate_hole_v41.msh; binary goes via meshio)
    for fmt, binary in (("gmsh22", False), ("gmsh22", True)):
        path = tmp_path / f"rt_{fmt}_{binary}.msh"
        meshio.write(path, m, file_format=fmt, binary=binary)
        mesh = read_gmsh(path)
        assert set(boundary_names(mesh)) == {"horizontal", "vertical"}
        assert mesh.GetMaterials() == ("gel",)
        assert Integrate(1, mesh) == pytest.approx(2e-6, rel=1e-12)
        assert length(mesh, "horizontal") == pytest.approx(4e-3, rel=1e-12)
        assert length(mesh, "vertical") == pytest.approx(2e-3, rel=1e-12)


@pytest.mark.parametrize("binary", [False, True])
def test_read_gmsh_3d_box_with_two_regions(binary, tmp_path):
    """A 3D MSH 2.2 file (56 tetrahedra of a 2 x 1 x 1 mm box, two volume groups, named
    faces), as shipped and rewritten by meshio as binary (read through the conversion
    path), reads as a 3D mesh with its physical names, volumes and face areas."""
    import meshio

    path = GEOMETRIES / "box_two_regions_v22.msh"
    if binary:
        meshio.write(tmp_path / "box_binary.msh", meshio.read(path), file_format="gmsh22",
                     binary=True)
        path = tmp_path / "box_binary.msh"
    mesh = read_gmsh(path)
    assert (mesh.dim, mesh.ne) == (3, 56)
    assert set(boundary_names(mesh)) == {"cold", "warm", "wall"}
    assert set(mesh.GetMaterials()) == {"tissue", "medium"}
    assert Integrate(1, mesh) == pytest.approx(2e-9, rel=1e-12)
    for region in ("tissue", "medium"):
        assert Integrate(1, mesh, definedon=mesh.Materials(region)) == pytest.approx(
            1e-9, rel=1e-12)
    for name, area in (("cold", 1e-6), ("warm", 1e-6), ("wall", 8e-6)):
        assert Integrate(1, mesh, definedon=mesh.Boundaries(name)) == pytest.approx(
            area, rel=1e-12)


def test_read_gmsh_3d_needs_named_surfaces(tmp_path):
    """A 3D file without its surface elements is refused, naming the file."""
    text = (GEOMETRIES / "box_two_regions_v22.msh").read_text()
    el = text.index("$Elements\n")
    body = text[el:].split("\n")
    keep = [ln for ln in body[2:] if ln.split()[1:2] == ["4"]]  # tetrahedra only
    no_faces = tmp_path / "nofaces.msh"
    no_faces.write_text(text[:el] + "$Elements\n" + f"{len(keep)}\n" + "\n".join(keep)
                        + "\n$EndElements\n")
    with pytest.raises(ValueError, match=r"nofaces.msh.*no boundary \(surface\) elements"):
        read_gmsh(no_faces)


def test_read_gmsh_errors(tmp_path):
    """read_gmsh raises ValueError naming the file for missing / unnamed / empty meshes."""
    with pytest.raises(ValueError, match="nope.msh.*does not exist"):
        read_gmsh(tmp_path / "nope.msh")
    text = (GEOMETRIES / "square_handmade_v22.msh").read_text()
    unnamed = tmp_path / "unnamed.msh"
    start, end = text.index("$PhysicalNames"), text.index("$EndPhysicalNames\n")
    unnamed.write_text(text[:start] + text[end + len("$EndPhysicalNames\n"):])
    with pytest.raises(ValueError, match="unnamed.msh.*no name"):
        read_gmsh(unnamed)
    no_lines = tmp_path / "nolines.msh"
    el = text.index("$Elements\n")
    body = text[el:].split("\n")
    keep = [ln for ln in body[2:] if ln.split()[1:2] == ["2"]]
    no_lines.write_text(text[:el] + "$Elements\n" + f"{len(keep)}\n" + "\n".join(keep)
                        + "\n$EndElements\n")
    with pytest.raises(ValueError, match="nolines.msh.*no boundary"):
        read_gmsh(no_lines)
    empty = tmp_path / "empty.msh"
    empty.write_text("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n0\n$EndNodes\n"
                     "$Elements\n0\n$EndElements\n")
    with pytest.raises(ValueError, match="empty.msh.*empty"):
        read_gmsh(empty)
    junk = tmp_path / "junk.msh"
    junk.write_text("hello\n")
    with pytest.raises(ValueError, match="junk.msh"):
        read_gmsh(junk)


# ------------------------------------------------------------------ names
def test_check_boundaries():
    """check_boundaries accepts names and regexes, and lists the mesh's names on a miss."""
    mesh = square_mesh(1.0, n=2)
    assert boundary_names(mesh) == ("bottom", "right", "top", "left")
    assert set(check_boundaries(mesh, "left|right")) == {"left", "right"}
    assert check_boundaries(mesh, ["top", "bottom"]) == ("top", "bottom")
    with pytest.raises(ValueError, match=r"'notch'.*\['bottom', 'right', 'top', 'left'\]"):
        check_boundaries(mesh, ["top", "notch"])
    with pytest.raises(ValueError, match="regex"):
        check_boundaries(mesh, "left(")
