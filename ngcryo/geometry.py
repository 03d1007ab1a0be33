"""Geometries and meshes for ngcryo (SI metres).

Every function returns an :class:`ngsolve.Mesh` whose boundaries carry names;
all domain (material) regions are named ``"solid"`` unless read from a Gmsh
file, whose physical-group names are kept.

Public API
----------
square_mesh          L_R x L_R square [0, side]^2 (Cases I/II), structured or OCC.
sent_mesh            Single-edge-notched tension specimen (Miehe et al. 2010) with a
                     true zero-width slit and a refined band along the crack path.
square_annulus_mesh  Square annulus of Case III, centred at the origin.
kidney_mesh          Smooth bean (kidney-like) shape of Case IV, centred at the origin.
kidney_solid_mesh    3D kidney-like solid (ellipsoid with a hilum), centred at the origin.
cryovial_mesh        3D liquid column of a cryovial (a cylinder with named faces).
read_gmsh            Import a 2D or 3D Gmsh .msh (2.2 or 4.x, ASCII or binary) with names.
boundary_names       Names of the boundary regions of a mesh.
check_boundaries     Raise a ValueError when a requested name / regex matches nothing.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import re
import tempfile

import numpy as np
from netgen import occ
from netgen.meshing import MeshingParameters
from netgen.meshing import Pnt as _MPnt
from ngsolve import Mesh

__all__ = [
    "square_mesh",
    "sent_mesh",
    "square_annulus_mesh",
    "kidney_mesh",
    "kidney_solid_mesh",
    "cryovial_mesh",
    "read_gmsh",
    "boundary_names",
    "check_boundaries",
    "kidney_curve",
    "kidney_face",
    "KIDNEY_ASPECT",
    "KIDNEY_HILUM_DEPTH",
]

MATERIAL = "solid"

#: Length / width of the kidney's bounding box (human kidney ~ 11 x 6 cm).
KIDNEY_ASPECT = 1.8
#: Hilum depth as a fraction of the semi-minor axis of the underlying ellipse.
KIDNEY_HILUM_DEPTH = 0.5
#: Angular half-width (radians, in the ellipse parameter) of the Gaussian hilum.
KIDNEY_HILUM_SIGMA = 0.3
_KIDNEY_NPTS = 128

# Netgen's maxh is a target edge length; single edges reach ~1.5-1.9 maxh.  The
# SENT band is meshed with this fraction of h_fine so that the *longest* edge of
# every element in the band stays <= h_fine (measured: <= 1.05 h_fine).
_SENT_H_FACTOR = 0.6


def _positive(name, value):
    if value is None or not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def _occ_mesh(shape, maxh, quads=False, mp=None, grading=0.3):
    geo = occ.OCCGeometry(shape, dim=2)
    if mp is None:
        ngmesh = geo.GenerateMesh(maxh=maxh, quad_dominated=quads, grading=grading)
    else:
        ngmesh = geo.GenerateMesh(mp, maxh=maxh, quad_dominated=quads, grading=grading)
    return Mesh(ngmesh)


# --------------------------------------------------------------------------- square
def edge_grading(beta: float):
    """Map of [0, 1] onto itself that clusters points at both ends:
    f(s) = (1 + tanh(beta (2 s - 1)) / tanh(beta)) / 2. Its slope at the ends,
    beta / (sinh(beta) cosh(beta)), is the edge cell size over the uniform one (0.30 for
    beta = 1.5), at the centre beta / tanh(beta) (1.66); beta = 0 is the identity."""
    beta = float(beta)
    if not (math.isfinite(beta) and 0.0 <= beta <= 5.0):
        raise ValueError(f"grading = {beta!r}: must be a number in [0, 5] (0: uniform)")
    if beta == 0.0:
        return lambda s: s
    t = math.tanh(beta)
    return lambda s: 0.5 * (1.0 + math.tanh(beta * (2.0 * s - 1.0)) / t)


def square_mesh(side, n=None, maxh=None, quads=True, grading: float = 0.0,
                quarter: bool = False):
    """Mesh of the square [0, side]^2.

    Parameters
    ----------
    side : float
        Edge length L_R in metres.
    n : int, optional
        Number of cells per edge: structured n x n mesh from
        ``ngsolve.meshes.MakeStructured2DMesh`` (quads, or each quad cut in two
        triangles when ``quads=False``).
    maxh : float, optional
        Target element size for an unstructured OCC mesh instead of ``n``.
    quads : bool
        Quadrilaterals (structured) / quad-dominated (OCC) if True, triangles if False.
    grading : float
        Structured meshes only: cells graded towards all four edges by
        :func:`edge_grading` with this beta (edge cells 0.30 of the uniform size for
        1.5); 0 (default) is uniform.
    quarter : bool
        Structured meshes only: the lower-left quarter [0, side/2]^2 of the n x n mesh (n
        even; its cells are those of the full mesh there), for a problem symmetric about
        both mid-lines.

    Returns
    -------
    ngsolve.Mesh
        Boundaries ``"bottom"`` (y=0), ``"right"`` (x=side), ``"top"`` (y=side),
        ``"left"`` (x=0) -- the names MakeStructured2DMesh uses; material ``"solid"``.

    Raises
    ------
    ValueError
        Unless exactly one of ``n`` / ``maxh`` is given, or for non-positive values.
    """
    side = _positive("side", side)
    if (n is None) == (maxh is None):
        raise ValueError("square_mesh: give exactly one of n (structured) or maxh (OCC), "
                         f"got n={n!r}, maxh={maxh!r}")
    if n is not None:
        if int(n) != n or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        from ngsolve.meshes import MakeStructured2DMesh

        f = edge_grading(grading)
        if quarter and int(n) % 2:
            raise ValueError(f"square_mesh: quarter=True needs an even n, got n={n!r}")
        m = int(n) // 2 if quarter else int(n)
        s = 0.5 if quarter else 1.0  # the share of the reference square's map
        mesh = MakeStructured2DMesh(quads=quads, nx=m, ny=m,
                                    mapping=lambda x, y: (side * f(s * x), side * f(s * y)))
        ngmesh = mesh.ngmesh
        ngmesh.SetMaterial(1, MATERIAL)
        return Mesh(ngmesh)
    if grading or quarter:
        raise ValueError(f"square_mesh: grading = {grading!r}, quarter = {quarter!r} need a "
                         "structured mesh (n)")
    maxh = _positive("maxh", maxh)
    face = occ.WorkPlane().Rectangle(side, side).Face()
    face.edges.Min(occ.Y).name = "bottom"
    face.edges.Max(occ.X).name = "right"
    face.edges.Max(occ.Y).name = "top"
    face.edges.Min(occ.X).name = "left"
    face.name = MATERIAL
    return _occ_mesh(face, maxh, quads=quads)


# --------------------------------------------------------------------------- SENT
def sent_mesh(h_fine, h_coarse=None, band_half_width=None, width=1e-3, notch_length=0.5e-3,
              grading=0.3):
    """Single-edge-notched tension specimen (Miehe, Hofacker & Welschinger 2010).

    The square [0, width]^2 with a zero-width horizontal slit from the left edge
    (0, width/2) to the tip (notch_length, width/2).  The slit is a true crack:
    the domain is two OCC faces (lower and upper half) that share only the
    ligament edge from the tip to (width, width/2) and the tip vertex; the two
    crack faces are distinct edges with distinct nodes, including the mouth node
    at x = 0 (only the tip node is shared).

    Parameters
    ----------
    h_fine : float
        Upper bound on the longest element edge in the band around the crack path
        (internally meshed with ``0.6 * h_fine``; median edge there ~0.7 h_fine).
    h_coarse : float, optional
        Element size away from the band; default ``max(0.05 * width, h_fine)``
        (0.05 mm for the 1 mm specimen).  Sizes grade smoothly (Netgen ``grading``).
    band_half_width : float, optional
        Half-height of the refined band ``|y - width/2| <= band_half_width``,
        ``x >= notch_length - band_half_width``; default ``max(10 h_fine, 0.05 width)``.
    width : float
        Specimen edge length b = 2h (1 mm in the paper, Table 3).
    notch_length : float
        Crack length a (0.5 mm).
    grading : float
        Netgen grading (0.3 default; smaller = smoother, more elements).

    Returns
    -------
    ngsolve.Mesh
        Boundaries ``"bottom"``, ``"right"``, ``"top"``, ``"left"``, ``"notch"``
        (both crack faces, total length 2 * notch_length) and the *interior*
        interface ``"ligament"`` (tip to right edge along the crack path: not a
        physical boundary, do not apply boundary conditions on it; handy for
        line integrals along the expected crack path).  Material ``"solid"``.
    """
    h_fine = _positive("h_fine", h_fine)
    width = _positive("width", width)
    notch_length = _positive("notch_length", notch_length)
    if notch_length >= width:
        raise ValueError(f"notch_length ({notch_length}) must be < width ({width})")
    h_coarse = max(0.05 * width, h_fine) if h_coarse is None else _positive("h_coarse", h_coarse)
    if band_half_width is None:
        band_half_width = max(10 * h_fine, 0.05 * width)
    band_half_width = _positive("band_half_width", band_half_width)
    if band_half_width >= width / 2:
        raise ValueError(f"band_half_width ({band_half_width}) must be < width/2")
    L, a, yc = width, notch_length, width / 2

    def V(x, y):
        return occ.Vertex(occ.Pnt(x, y, 0))

    def E(p, q, name):
        e = occ.Edge(p, q)
        e.name = name
        return e

    v00, v10, v11, v01 = V(0, 0), V(L, 0), V(L, L), V(0, L)
    mouth_lo, mouth_up = V(0, yc), V(0, yc)  # two distinct vertices at the same point
    tip, v_r = V(a, yc), V(L, yc)
    ligament = E(tip, v_r, "ligament")  # the one edge shared by both faces
    lower = occ.Face(occ.Wire([E(v00, v10, "bottom"), E(v10, v_r, "right"), ligament,
                               E(tip, mouth_lo, "notch"), E(mouth_lo, v00, "left")]))
    upper = occ.Face(occ.Wire([E(mouth_up, tip, "notch"), ligament, E(v_r, v11, "right"),
                               E(v11, v01, "top"), E(v01, mouth_up, "left")]))
    lower.name = upper.name = MATERIAL
    shape = occ.Compound([lower, upper])  # no Glue: it would merge the crack faces

    # Refined band: a grid of RestrictHLine lines, one h_fine beyond the band so
    # that elements straddling the band edge are fine as well.
    hr = _SENT_H_FACTOR * h_fine
    x0 = max(a - band_half_width - h_fine, 0.0)
    y0, y1 = yc - band_half_width - h_fine, yc + band_half_width + h_fine
    mp = MeshingParameters(maxh=h_coarse)
    for y in np.linspace(y0, y1, int(np.ceil((y1 - y0) / (0.5 * hr))) + 1):
        mp.RestrictHLine(_MPnt(x0, y, 0), _MPnt(L, y, 0), hr)
    for x in np.linspace(x0, L, int(np.ceil((L - x0) / (0.5 * hr))) + 1):
        mp.RestrictHLine(_MPnt(x, y0, 0), _MPnt(x, y1, 0), hr)
    return _occ_mesh(shape, h_coarse, mp=mp, grading=grading)


# --------------------------------------------------------------------------- annulus
def square_annulus_mesh(side, inner_side=None, maxh=None, quarter: bool = False):
    """Square annulus of Case III, centred at the origin.

    Parameters
    ----------
    side : float
        Outer edge length L_R; outer square [-side/2, side/2]^2.
    inner_side : float, optional
        Edge length of the centred square hole; default ``side / 2`` (hole
        [-side/4, side/4]^2, wall thickness side/4), so the paper's probe point
        (-0.375, 0) * side is the mid-point of the wall.
    maxh : float, optional
        Element size; default ``side / 100`` (~17k triangles, as the paper's
        17,694-element Gmsh mesh).
    quarter : bool
        Only the part in the first quadrant (x, y >= 0), with the cuts named
        ``"cut_x"`` (on x = 0) and ``"cut_y"`` (on y = 0).

    Returns
    -------
    ngsolve.Mesh
        Boundaries ``"outer"`` (length 4 side) and ``"inner"`` (4 inner_side), or a
        quarter of each and the cuts; material ``"solid"``.
    """
    side = _positive("side", side)
    inner_side = side / 2 if inner_side is None else _positive("inner_side", inner_side)
    if inner_side >= side:
        raise ValueError(f"inner_side ({inner_side}) must be < side ({side})")
    maxh = side / 100 if maxh is None else _positive("maxh", maxh)
    outer = occ.WorkPlane().RectangleC(side, side).Face()
    outer.edges.name = "outer"
    inner = occ.WorkPlane().RectangleC(inner_side, inner_side).Face()
    inner.edges.name = "inner"
    face = outer - inner
    if quarter:  # a box reaching beyond the annulus: only its edges on the axes cut it
        box = occ.WorkPlane().Rectangle(side, side).Face()
        box.edges.Min(occ.X).name = "cut_x"
        box.edges.Min(occ.Y).name = "cut_y"
        face = face * box
    face.name = MATERIAL
    return _occ_mesh(face, maxh)


# --------------------------------------------------------------------------- kidney
def _kidney_profile(t):
    """Unit-ellipse bean: (cos t, sin t - D exp(-(w(t - pi/2)/sigma)^2))."""
    dt = np.angle(np.exp(1j * (np.asarray(t, dtype=float) - np.pi / 2)))
    return np.cos(t), np.sin(t) - KIDNEY_HILUM_DEPTH * np.exp(-((dt / KIDNEY_HILUM_SIGMA) ** 2))


def kidney_curve(side, t):
    """Parametric kidney outline (the curve the spline of :func:`kidney_mesh` interpolates).

    ``x = A cos t``, ``y = B (sin t - D exp(-(w(t - pi/2) / sigma)^2)) + y0`` with
    ``A = side/2``, ``D = KIDNEY_HILUM_DEPTH``, ``sigma = KIDNEY_HILUM_SIGMA``, w
    wrapping the angle to (-pi, pi], and B, y0 chosen so that the bounding box is
    exactly [-side/2, side/2] x [-side/3.6, side/3.6] (length : width = 1.8).

    Parameters
    ----------
    side : float
        Length of the kidney (x extent).
    t : array_like
        Curve parameter in [0, 2 pi).

    Returns
    -------
    x, y : numpy.ndarray
    """
    c = _kidney_profile(np.linspace(0, np.pi, 20001))[1].max()  # top of the lobes
    B = side / KIDNEY_ASPECT / (1 + c)
    x, y = _kidney_profile(t)
    return side / 2 * x, B * y + B * (1 - c) / 2


def kidney_face(side):
    """The OCC face of :func:`kidney_mesh` (closed periodic interpolating spline)."""
    side = _positive("side", side)
    t = np.linspace(0, 2 * np.pi, _KIDNEY_NPTS, endpoint=False)
    xs, ys = kidney_curve(side, t)
    curve = occ.SplineInterpolation([occ.gp_Pnt2d(x, y) for x, y in zip(xs, ys)],
                                    periodic=True, tol=1e-12 * side)
    face = occ.Face(occ.Wire(curve.Edge()))
    face.edges.name = "outer"
    face.name = MATERIAL
    return face


def kidney_mesh(side, maxh=None, curve_order=2):
    """Smooth kidney-like (bean) domain of Case IV, centred at the origin.

    A closed periodic OCC spline through 128 points of :func:`kidney_curve`: an
    ellipse-like outline with a Gaussian hilum indentation (depth 0.5 of the
    semi-minor axis, angular half-width 0.3 rad) centred on the upper long side.
    The bounding box is centred at the origin with the 11 x 6 cm main-plane
    aspect of a human kidney, length : width = 1.8.

    Dimensions (spline vs. parametric curve: < 2e-6 side):

    * length (x extent) = side, x in [-side/2, side/2];
    * width (y extent) = side/1.8 = 0.5556 side, y in [-0.2778, 0.2778] side;
      the two lobe tops are at (+-0.226, 0.2778) side;
    * hilum: bottom of the indentation at (0, 0.1730) side, i.e. 0.1048 side
      below the lobe tops (1.05 mm for L_R = 10 mm);
    * the centre (0, 0) is in the solid with margin 0.173 side (1.73 mm for
      L_R = 10 mm) and the whole line X2 = 0, |X1| < side/2 lies in the solid;
    * area 0.43300 side^2, perimeter 2.5966 side, area centroid (0, 0.0011 side).

    For L_R = 10 mm: 10.0 x 5.56 mm, hilum depth 1.05 mm.

    Parameters
    ----------
    side : float
        Kidney length L_R in metres.
    maxh : float, optional
        Element size; default ``side / 100`` (~10k triangles).  The paper's
        316,782-element mesh corresponds to ``maxh ~ side / 585``
        (side/560: 290k triangles, 26 s).
    curve_order : int
        Order of the curved boundary (``mesh.Curve``); 1 keeps straight edges.

    Returns
    -------
    ngsolve.Mesh
        Boundary ``"outer"``; material ``"solid"``.
    """
    side = _positive("side", side)
    maxh = side / 100 if maxh is None else _positive("maxh", maxh)
    mesh = _occ_mesh(kidney_face(side), maxh)
    if curve_order and curve_order > 1:
        mesh.Curve(int(curve_order))
    return mesh


# --------------------------------------------------------------------------- 3D solids
#: semi-axes of the 3D kidney's ellipsoid over its length (a human kidney ~ 11 x 6 x 3 cm)
KIDNEY_SOLID_SEMI_AXES = (0.5, 0.5 / KIDNEY_ASPECT, 0.136)
#: the hilum: a sphere of this radius (over the length) reaching this deep into the top
KIDNEY_SOLID_HILUM = (0.2, 0.1)


def _solid_mesh(shape, maxh, curve_order):
    mesh = Mesh(occ.OCCGeometry(shape).GenerateMesh(maxh=maxh))
    if curve_order and curve_order > 1:
        mesh.Curve(int(curve_order))
    return mesh


def kidney_solid_mesh(side, maxh=None, curve_order=2):
    """3D kidney-like solid centred at the origin: an ellipsoid with a spherical hilum.

    The ellipsoid has semi-axes (0.5, 0.2778, 0.136) side along (X, Y, Z)
    (``KIDNEY_SOLID_SEMI_AXES``: length : width : thickness = 11 : 6.1 : 3, a human
    kidney's 11 x 6 x 3 cm, with the 2D kidney's aspect 1.8 in the main plane). The hilum
    is the part inside a sphere of radius 0.2 side centred on the Y axis, placed so that
    it cuts 0.1 side into the ellipsoid's top (``KIDNEY_SOLID_HILUM``):

    * length (X extent) = side, thickness (Z) = 0.272 side, Y from -0.2778 side to
      0.2625 side (the tops of the two lobes beside the hilum);
    * the hilum's bottom at (0, 0.178 side, 0) (the 2D kidney's: 0.173 side);
    * volume 0.07653 side^3 (OCC, exact geometry; the ellipsoid alone 0.07912 side^3).

    For side = 10 mm: 10 x 5.6 x 2.7 mm. Netgen refines by curvature: about 2,000
    tetrahedra at maxh up to side/5 (meshing ~3 s).

    Parameters
    ----------
    side : float
        Kidney length [m].
    maxh : float, optional
        Element size; default ``side / 10``.
    curve_order : int
        Order of the curved boundary (``mesh.Curve``); 1 keeps straight edges.

    Returns
    -------
    ngsolve.Mesh
        3D, boundary ``"outer"``; material ``"solid"``.
    """
    side = _positive("side", side)
    maxh = side / 10 if maxh is None else _positive("maxh", maxh)
    a, b, c = (side * f for f in KIDNEY_SOLID_SEMI_AXES)
    radius, depth = (side * f for f in KIDNEY_SOLID_HILUM)
    body = occ.Ellipsoid(occ.Axes(occ.Pnt(0, 0, 0), n=occ.X, h=occ.Y), a, b, c)
    shape = body - occ.Sphere(occ.Pnt(0, b - depth + radius, 0), radius)
    shape.faces.name = "outer"
    shape.solids.name = MATERIAL
    return _solid_mesh(shape, maxh, curve_order)


def cryovial_mesh(radius=5e-3, height=12.7e-3, maxh=None, curve_order=2):
    """3D liquid column in a cryovial: a cylinder on the X_3 axis, X_3 in [0, height].

    The defaults are 1 mL in a 2 mL cryovial of 10 mm inner diameter (radius 5 mm, fill
    height 1e-6 m^3 / (pi (5 mm)^2) = 12.7 mm). A sample in a bath or freezer is cooled
    through its ``wall`` and ``bottom`` by a heat-transfer coefficient
    (``ngcryo.scene.Convection``); ``top`` is the free surface.

    Parameters
    ----------
    radius, height : float
        Inner radius and fill height [m].
    maxh : float, optional
        Element size; default ``radius / 2``.
    curve_order : int
        Order of the curved boundary (``mesh.Curve``); 1 keeps straight edges.

    Returns
    -------
    ngsolve.Mesh
        3D, boundaries ``"bottom"`` (X_3 = 0), ``"top"`` (X_3 = height) and ``"wall"``;
        material ``"solid"``.
    """
    radius, height = _positive("radius", radius), _positive("height", height)
    maxh = radius / 2 if maxh is None else _positive("maxh", maxh)
    shape = occ.Cylinder(occ.Pnt(0, 0, 0), occ.Z, r=radius, h=height)
    shape.faces.name = "wall"
    shape.faces.Min(occ.Z).name = "bottom"
    shape.faces.Max(occ.Z).name = "top"
    shape.solids.name = MATERIAL
    return _solid_mesh(shape, maxh, curve_order)


def refine_uniformly(mesh, times: int, curve_order: int | None = None):
    """Split every cell of ``mesh`` ``times`` times, in place (NGSolve ``Mesh.Refine``):
    h / 2^times, the grading and the boundary names kept; new boundary points lie on the
    geometry where the mesh has one. ``curve_order`` re-curves the boundary afterwards
    (a curved mesh loses its curvature in the split). Returns ``mesh``."""
    if not isinstance(times, (int, np.integer)) or isinstance(times, bool) or times < 0:
        raise ValueError(f"refine = {times!r}: must be an int >= 0 (cells split 2^refine "
                         "times per direction)")
    for _ in range(int(times)):
        mesh.Refine()
    if times and curve_order and curve_order > 1:
        mesh.Curve(int(curve_order))
    return mesh


# --------------------------------------------------------------------------- gmsh
_CELLS_2D = ("triangle", "quad", "triangle6", "quad8", "quad9")
_CELLS_1D = ("line", "line3")
_CELLS_3D = ("tetra", "hexahedron", "wedge", "pyramid", "tetra10", "hexahedron20")


def _msh_format(path):
    """(version string, is_binary) from the $MeshFormat header, or (None, None)."""
    with open(path, "rb") as f:
        head = f.read(256).split(b"\n")
    if len(head) < 2 or head[0].strip() != b"$MeshFormat":
        return None, None
    fields = head[1].split()
    return fields[0].decode(errors="replace"), len(fields) > 1 and fields[1] == b"1"


def _ascii_node_count(path, version):
    """Number of nodes announced after $Nodes in an ASCII file (None if not found)."""
    with open(path, "rb") as f:
        for line in f:
            if line.strip() == b"$Nodes":
                fields = f.readline().split()
                try:
                    return int(fields[0] if version.startswith("2") else fields[1])
                except (IndexError, ValueError):
                    return None
    return None


def read_gmsh(path):
    """Read a 2D or 3D Gmsh mesh, with physical-group names as boundary and material names.

    A file with volume elements (tetrahedra, hexahedra, prisms, pyramids) is a 3D mesh whose
    boundaries are its named surface elements (triangles, quads); otherwise a planar 2D
    mesh whose boundaries are its named lines.  MSH 2.2 ASCII files go straight to
    ``netgen.read_gmsh.ReadGmsh``; other versions (4.x) and binary files are first
    converted with meshio to a temporary MSH 2.2 ASCII file.  Elements are straight-sided
    (no geometry to curve); second-order Gmsh elements are accepted by ReadGmsh.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.msh`` file.

    Returns
    -------
    ngsolve.Mesh
        ``mesh.dim`` 2 or 3.

    Raises
    ------
    ValueError
        Naming the file, if it is missing or unreadable, has no 2D (or 3D) elements, is a
        non-planar surface mesh, or its boundary elements (lines in 2D, surfaces in 3D) or
        elements lack named physical groups.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"read_gmsh: file {path!r} does not exist")
    version, binary = _msh_format(path)
    if version is None:
        raise ValueError(f"read_gmsh: {path!r} is not a Gmsh .msh file (no $MeshFormat header)")
    import meshio

    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            m = meshio.read(path, file_format="gmsh")
    except Exception as exc:  # meshio raises assorted errors
        if not binary and _ascii_node_count(path, version) == 0:
            raise ValueError(f"read_gmsh: {path!r} is an empty mesh (no nodes)") from exc
        raise ValueError(f"read_gmsh: cannot read {path!r} (MSH {version}): {exc}") from exc

    types = [blk.type for blk in m.cells]
    n2d = sum(len(blk.data) for blk in m.cells if blk.type in _CELLS_2D)
    n3d = sum(len(blk.data) for blk in m.cells if blk.type in _CELLS_3D)
    mesh_dim = 3 if n3d else 2
    if len(m.points) == 0 or n2d + n3d == 0:
        raise ValueError(f"read_gmsh: {path!r} is an empty mesh (no triangles, quads or "
                         f"volume elements; cell types found: {types})")
    if mesh_dim == 2 and m.points.shape[1] > 2 and np.any(np.abs(m.points[:, 2]) > 0):
        raise ValueError(f"read_gmsh: {path!r} is not planar (z != 0) and has no volume "
                         "elements")
    names = {(int(v[1]), int(v[0])): k for k, v in m.field_data.items()}  # (dim, tag) -> name
    phys = m.cell_data.get("gmsh:physical")
    if phys is None:
        raise ValueError(f"read_gmsh: {path!r} has no physical groups")
    boundary_tags = set()
    for blk, tags in zip(m.cells, phys):
        dim = (1 if blk.type in _CELLS_1D else 2 if blk.type in _CELLS_2D
               else 3 if blk.type in _CELLS_3D else None)
        if dim is None or dim < mesh_dim - 1:  # points; edges of a 3D mesh
            continue
        missing = sorted({int(t) for t in tags} - {t for d, t in names if d == dim})
        if missing:
            raise ValueError(f"read_gmsh: {path!r}: {blk.type} elements in physical groups "
                             f"{missing} that have no name ($PhysicalNames)")
        if dim == mesh_dim - 1:
            boundary_tags.update(int(t) for t in tags)
    if not boundary_tags:
        what, groups = ("line", "curves") if mesh_dim == 2 else ("surface", "surfaces")
        raise ValueError(f"read_gmsh: {path!r} has no boundary ({what}) elements in named "
                         f"physical groups; add physical {groups} with names in Gmsh")

    from netgen.read_gmsh import ReadGmsh

    quiet = contextlib.redirect_stdout(io.StringIO())
    if version.startswith("2") and not binary and path.endswith(".msh"):
        with quiet:
            ngmesh = ReadGmsh(path)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            tmpfile = os.path.join(tmp, "converted.msh")
            meshio.write(tmpfile, m, file_format="gmsh22", binary=False)
            with quiet:
                ngmesh = ReadGmsh(tmpfile)
    return Mesh(ngmesh)


# --------------------------------------------------------------------------- names
def boundary_names(mesh):
    """Distinct boundary names of ``mesh`` in order of first appearance.

    Parameters
    ----------
    mesh : ngsolve.Mesh

    Returns
    -------
    tuple of str
    """
    return tuple(dict.fromkeys(mesh.GetBoundaries()))


def check_boundaries(mesh, names):
    """Check that each requested boundary name or regex matches a boundary of ``mesh``.

    Parameters
    ----------
    mesh : ngsolve.Mesh
    names : str or iterable of str
        Names or regular expressions (full match, as ``mesh.Boundaries``), e.g.
        ``"left|right"``.

    Returns
    -------
    tuple of str
        The boundary names matched by any of ``names``.

    Raises
    ------
    ValueError
        Listing the mesh's boundary names, if a pattern matches none of them or
        is not a valid regular expression.
    """
    have = boundary_names(mesh)
    patterns = [names] if isinstance(names, str) else list(names)
    matched = []
    for pat in patterns:
        try:
            hits = [b for b in have if re.fullmatch(pat, b)]
        except re.error as exc:
            raise ValueError(f"boundary pattern {pat!r} is not a valid regex: {exc}") from exc
        if not hits:
            raise ValueError(f"boundary {pat!r} matches none of the mesh's boundaries "
                             f"{list(have)}")
        matched += hits
    return tuple(dict.fromkeys(matched))
