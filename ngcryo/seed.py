"""A frozen seed layer on named boundaries, on any 2D or 3D mesh (paper eq. ic_c).

The paper starts freezing from a thin layer along the boundaries (§5, eq. ic_c):

    phi_i(X) = 1/2 [1 + tanh(gamma (d(X) - delta))],

with d(X) the distance to the boundary, delta the layer's thickness and gamma its
steepness (the representative cases: delta = 0.02 L_R, gamma = 80 / L_R). Without such a
layer a sample at T_m with phi = 1 everywhere never freezes: phi = 1 is a steady state of
the Allen--Cahn equation whatever the temperature.

:func:`boundary_distance` computes d at the mesh vertices, exactly, as the Euclidean
distance to the named boundaries' facets (segments in 2D, triangles in 3D: the mesh's own
boundary through its vertices) or to a given finer outline, and returns it as a P1 field;
:func:`seed_layer` turns it into phi_i. The distance is exact at the vertices and linear
in between, so the layer is resolved as well as the mesh resolves it.
"""

from __future__ import annotations

import re

import numpy as np
from ngsolve import H1, VERTEX, CoefficientFunction, GridFunction, IfPos, Mesh, NodeId, exp
from scipy.spatial import cKDTree

__all__ = ["SEED_STEEPNESS_THICKNESS", "boundary_distance", "seed_layer", "seed_phi"]

#: gamma * delta of the representative cases (80 / L_R * 0.02 L_R): phi_i = 0.039 on the
#: boundary itself, the default steepness of :func:`seed_layer` is this over the thickness
SEED_STEEPNESS_THICKNESS = 1.6
_PAIRS = 500_000  # (vertex, facet) pairs per block of the vectorized distance (memory)


def _tanh(z):
    """Overflow-safe tanh from exp (NGSolve has no tanh coefficient function)."""
    return IfPos(z, (1 - exp(-2 * z)) / (1 + exp(-2 * z)), (exp(2 * z) - 1) / (exp(2 * z) + 1))


def seed_phi(distance: CoefficientFunction, thickness: float,
             steepness: float) -> CoefficientFunction:
    """phi_i = 1/2 [1 + tanh(steepness (distance - thickness))] (paper eq. ic_c).

    Args:
        distance: coefficient function of the distance to the boundary [m].
        thickness: delta [m].
        steepness: gamma [1/m].
    """
    return 0.5 * (1.0 + _tanh(steepness * (distance - thickness)))


def _candidates(points, facets):
    """(vertex, facet) index pairs that can hold each vertex's nearest facet.

    Exact filter: a vertex's nearest facet is at most d0 away, d0 the distance to the
    nearest facet corner; a facet within d0 has its centroid within d0 + R of the vertex,
    R the largest centroid-to-corner distance of all facets (KD-trees on the corners and
    the centroids)."""
    corners = facets.reshape(-1, facets.shape[-1])
    d0, _ = cKDTree(corners).query(points)
    centroids = facets.mean(axis=1)
    reach = float(np.max(np.linalg.norm(facets - centroids[:, None, :], axis=2)))
    lists = cKDTree(centroids).query_ball_point(points, d0 * (1 + 1e-9) + reach * (1 + 1e-9)
                                                + 1e-300)
    counts = np.fromiter((len(c) for c in lists), dtype=np.intp, count=len(lists))
    vertex = np.repeat(np.arange(len(points)), counts)
    facet = np.fromiter((j for c in lists for j in c), dtype=np.intp, count=int(counts.sum()))
    return vertex, facet


def _pair_blocks(n: int):
    for start in range(0, n, _PAIRS):
        yield slice(start, min(start + _PAIRS, n))


def _segment_distance(points, a, b):
    """Distance from each point (n, k) to the nearest segment [a_j, b_j] (m, k)."""
    ab = b - a
    length2 = np.sum(ab * ab, axis=1)
    length2 = np.where(length2 > 0, length2, 1.0)
    vertex, seg = _candidates(points, np.stack([a, b], axis=1))
    out = np.full(len(points), np.inf)
    for blk in _pair_blocks(len(vertex)):
        p, j = points[vertex[blk]], seg[blk]
        s = np.clip(np.sum((p - a[j]) * ab[j], axis=1) / length2[j], 0.0, 1.0)
        d = np.linalg.norm(p - (a[j] + s[:, None] * ab[j]), axis=1)
        np.minimum.at(out, vertex[blk], d)
    return out


def _triangle_distance(points, tri):
    """Distance from each point (n, 3) to the nearest triangle of ``tri`` (m, 3, 3): the
    distance to the plane where the projection falls inside the triangle, else to the
    nearest of its edges."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    normal = np.cross(b - a, c - a)
    area2 = np.linalg.norm(normal, axis=1)
    unit = normal / np.where(area2 > 0, area2, 1.0)[:, None]
    vertex, j = _candidates(points, tri)
    out = np.full(len(points), np.inf)
    for blk in _pair_blocks(len(vertex)):
        p, t = points[vertex[blk]], j[blk]
        best = np.full(len(t), np.inf)
        for u, v in ((a, b), (b, c), (c, a)):  # the edges
            uv = v[t] - u[t]
            s = np.clip(np.sum((p - u[t]) * uv, axis=1)
                        / np.maximum(np.sum(uv * uv, axis=1), 1e-300), 0.0, 1.0)
            best = np.minimum(best, np.linalg.norm(p - (u[t] + s[:, None] * uv), axis=1))
        n = unit[t]
        height = np.sum((p - a[t]) * n, axis=1)
        q = p - height[:, None] * n  # projection onto the plane
        inside = area2[t] > 0
        for u, v in ((a, b), (b, c), (c, a)):  # same side of every edge as the normal
            inside &= np.sum(np.cross(v[t] - u[t], q - u[t]) * n, axis=1) >= 0
        best = np.where(inside, np.minimum(best, np.abs(height)), best)
        np.minimum.at(out, vertex[blk], best)
    return out


def _facets(mesh, boundaries: str):
    """Vertex coordinates of the boundary elements whose name matches ``boundaries``:
    (m, 2, dim) segments in 2D, (m, 3, 3) triangles in 3D (quads split in two)."""
    names = set(mesh.GetBoundaries()) - {""}
    try:
        matched = sorted(n for n in names if re.fullmatch(boundaries, n))
    except (re.error, TypeError) as err:
        raise ValueError(f"boundaries = {boundaries!r}: not a valid regex ({err}); the mesh "
                         f"has {sorted(names)}") from err
    if not matched:
        raise ValueError(f"boundaries = {boundaries!r} matches no boundary of the mesh; it "
                         f"has {sorted(names)}")
    from .parallel import vertex_points

    pts = vertex_points(mesh)[:, :mesh.dim]
    out = []
    for el in mesh.Boundaries(boundaries).Elements():
        nrs = [v.nr for v in el.vertices]
        if mesh.dim == 2:
            out.append(pts[nrs[:2]])
        else:
            out.append(pts[nrs[:3]])
            if len(nrs) == 4:  # a quadrilateral face
                out.append(pts[[nrs[0], nrs[2], nrs[3]]])
    return np.array(out)


def boundary_distance(mesh: Mesh, boundaries: str = ".*",
                      outline: np.ndarray | None = None) -> GridFunction:
    """Distance d(X) [m] from every mesh vertex to the named boundaries, as a P1 field.

    Args:
        mesh: a 2D or 3D ``ngsolve.Mesh``.
        boundaries: boundary name or regex (full match, as ``mesh.Boundaries``); default
            every boundary.
        outline: instead of the mesh's boundary facets, a finer description of the
            boundary: in 2D an (n, 2) array of points of a closed polygon (e.g. samples of a
            curved outline, which the mesh's straight facets cut as chords), in 3D an
            (m, 3, 3) array of triangles. ``boundaries`` is then not used.

    On a distributed mesh (MPI) the facets are gathered from every rank, so each rank's
    vertices get the distances of the serial mesh; every rank must call it (collective).

    Returns:
        An order-1 H1 GridFunction whose vertex values are the exact Euclidean distances to
        the facets (or the outline); linear in between. On a curved mesh (``mesh.Curve``)
        the facets are the chords of the boundary elements through their vertices, which
        lie on the true boundary: give ``outline`` where the chords' sagitta matters
        against the layer's thickness. The facets near each vertex are found with
        KD-trees; the distance is then computed exactly for those.

    Raises:
        ValueError: naming ``boundaries`` and the mesh's boundary names if it matches none.
    """
    from .parallel import is_parallel, vertex_points

    dim = mesh.dim
    pts = vertex_points(mesh)[:, :dim]
    if outline is not None:
        outline = np.asarray(outline, dtype=float)
        if dim == 2 and outline.ndim == 2 and outline.shape[1] == 2:
            dist = _segment_distance(pts, outline[:-1], outline[1:])
        elif dim == 3 and outline.ndim == 3 and outline.shape[1:] == (3, 3):
            dist = _triangle_distance(pts, outline)
        else:
            raise ValueError(f"outline of shape {outline.shape}: a {dim}D mesh needs "
                             + ("(n, 2) polygon points" if dim == 2 else "(m, 3, 3) triangles"))
    else:
        facets = _facets(mesh, boundaries)
        if is_parallel(mesh):  # MPI: every rank's part of the boundary (rank 0 has none)
            facets = np.concatenate(
                [f for f in mesh.comm.mpi4py.allgather(facets) if len(f)] or [facets])
        if dim == 2:
            dist = _segment_distance(pts, facets[:, 0], facets[:, 1])
        else:
            dist = _triangle_distance(pts, facets)
    V = H1(mesh, order=1)
    gf = GridFunction(V)
    dofs = [V.GetDofNrs(NodeId(VERTEX, vnr))[0] for vnr in range(len(dist))]
    gf.vec.FV().NumPy()[dofs] = dist  # P1 vertex dofs are nodal values (MPI: this rank's)
    return gf


def seed_layer(mesh: Mesh, boundaries: str = ".*", thickness: float = 2e-4,
               steepness: float | None = None,
               outline: np.ndarray | None = None) -> CoefficientFunction:
    """Initial phase field phi_i of a frozen seed layer on the named boundaries (eq. ic_c).

    ``phi_i = 1/2 [1 + tanh(steepness (d(X) - thickness))]`` with d from
    :func:`boundary_distance`: phi ~ 0 (frozen) on the boundaries, 1/2 at ``thickness``
    from them, 1 (unfrozen) inside.

    Args:
        mesh: a 2D or 3D ``ngsolve.Mesh``.
        boundaries: boundary name or regex; default every boundary.
        thickness: delta [m] (default 0.2 mm, the representative cases' 0.02 L_R).
        steepness: gamma [1/m]; default ``SEED_STEEPNESS_THICKNESS / thickness`` (the cases'
            gamma delta = 1.6, i.e. phi_i = 0.039 on the boundary).
        outline: a finer boundary description (see :func:`boundary_distance`).

    Returns:
        A CoefficientFunction, for ``Scene.initial["phi"]``.

    Raises:
        ValueError: for a thickness or steepness that is not a finite number > 0, or
            boundaries that match no boundary of the mesh.
    """
    for label, value in (("thickness", thickness), ("steepness", steepness)):
        if label == "steepness" and value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not (
                np.isfinite(value) and value > 0):
            raise ValueError(f"seed_layer: {label} = {value!r}: must be a finite number > 0 "
                             f"({'m' if label == 'thickness' else '1/m'})")
    gamma = SEED_STEEPNESS_THICKNESS / thickness if steepness is None else float(steepness)
    return seed_phi(boundary_distance(mesh, boundaries, outline), float(thickness), gamma)
