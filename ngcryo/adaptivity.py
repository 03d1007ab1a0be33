"""Meshes that follow the freezing front: local refinement from a base mesh, re-built as
the front moves, with the whole restartable state moved to each new mesh.

The freezing front of the representative cases is 10-20 um wide (the undercooled
Allen-Cahn profile of paper §3.1, width ~ sqrt(beta T_m / (L dT))), far below any uniform
mesh that fits a run on a workstation, and it sweeps the whole sample. NGSolve refines
marked simplices by bisection but does not coarsen, so each adaptation starts again from
the *base* mesh and bisects the cells near the front (and, optionally, where the damage is
large) down to the wanted size. All meshes are refinements of the same base mesh, so a
cell of the new mesh is either inside a cell of the old one (the transfer is exact there)
or a union of old cells (where the mesh was coarsened behind the front).

What moves to the new mesh (:func:`transfer`): every unknown, its last accepted level and
the time integrator's carried levels (the arrays of ``ngcryo.checkpoint.state`` named after
an unknown), by nodal interpolation of the old fields (phi and d stay in [0, 1]); the
damage history H, stored at integration points, copied in the cells both meshes share
and elsewhere evaluated from the old cell's least-squares polynomial of the history's
order, never below zero; the step controller's and time integrator's state unchanged, so
the time steps continue as they were. :func:`history_transfer_error` measures what the H
transfer loses.

Usage::

    run = AdaptiveRun(scene, AdaptOptions(h_front=40e-6))
    for info in run.steps():     # like Simulation.steps(); run.sim is the current one
        ...
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from dataclasses import dataclass

import numpy as np
from ngsolve import (EDGE, L2, VERTEX, BilinearForm, CoefficientFunction, GridFunction,
                     LinearForm, Mesh, NodeId, dx, x, y, z)
from ngsolve.comp import IntegrationRuleSpace
from scipy.spatial import cKDTree

from . import checkpoint
from .simulation import Simulation

__all__ = ["Adaptation", "AdaptOptions", "AdaptiveRun", "adapted_mesh", "front_points", "transfer",
           "history_transfer_error"]

#: state arrays that are not moved (they describe the old mesh)
NOT_MOVED = ("mesh/points",)


@dataclass(frozen=True)
class AdaptOptions:
    """How the mesh follows the front.

    h_front : float
        Largest cell size [m] (longest edge) within ``band`` of the front.
    band : float
        Half-width [m] of the refined band around the front; the mesh is re-built when the
        front has moved by more than half of it since the last adaptation.
    phi_band : tuple
        phi values that mark the front (points with phi inside this open interval, and
        midpoints of cell edges across which phi crosses 0.5).
    growth : float
        Size growth away from the band: h(x) = h_front + growth * (distance - band).
    h_damage : float or None
        Largest cell size where d > ``d_threshold`` (None: no damage criterion).
    d_threshold : float
        See ``h_damage``.
    max_passes : int
        Bisection passes per adaptation at most.
    """

    h_front: float
    band: float = 150e-6
    phi_band: tuple = (0.02, 0.98)
    growth: float = 1.0
    h_damage: float | None = None
    d_threshold: float = 0.5
    max_passes: int = 20

    def __post_init__(self):
        for name in ("h_front", "band", "growth"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"AdaptOptions.{name} = {value!r}: must be a number > 0")
        lo, hi = self.phi_band
        if not 0.0 <= lo < 0.5 < hi <= 1.0:
            raise ValueError(f"AdaptOptions.phi_band = {self.phi_band!r}: must be (lo, hi) "
                             "with 0 <= lo < 0.5 < hi <= 1")
        if self.h_damage is not None and not (math.isfinite(self.h_damage)
                                              and self.h_damage > 0):
            raise ValueError(f"AdaptOptions.h_damage = {self.h_damage!r}: must be None or a "
                             "number > 0")
        if not (isinstance(self.max_passes, int) and self.max_passes >= 1):
            raise ValueError(f"AdaptOptions.max_passes = {self.max_passes!r}: must be an "
                             "int >= 1")


# --------------------------------------------------------------------- mesh geometry
def _cells(mesh) -> tuple[np.ndarray, np.ndarray]:
    """(vertex coordinates (nv, dim), cell vertex numbers (ne, nvert))."""
    points = np.array([v.point for v in mesh.vertices])
    cells = np.array([[v.nr for v in el.vertices] for el in mesh.Elements()])
    return points, cells


def _cell_sizes(points, cells) -> tuple[np.ndarray, np.ndarray]:
    """(centres, longest edge) of every cell."""
    corners = points[cells]
    centres = corners.mean(axis=1)
    k = cells.shape[1]
    longest = np.zeros(len(cells))
    for a in range(k):
        for b in range(a + 1, k):
            longest = np.maximum(longest, np.linalg.norm(corners[:, a] - corners[:, b],
                                                         axis=1))
    return centres, longest


def _evaluate(cf_or_gf, mesh, pts) -> np.ndarray:
    """Values of a field at points (n, dim) of ``mesh``: (n,) or (n, components)."""
    coords = [pts[:, i] for i in range(pts.shape[1])]
    values = np.asarray(cf_or_gf(mesh(*coords)))
    return values.reshape(len(pts)) if values.size == len(pts) else values.reshape(len(pts), -1)


def front_points(phi, mesh, phi_band=(0.02, 0.98)) -> np.ndarray:
    """Points of the freezing front: vertices with phi inside ``phi_band`` and midpoints of
    cell edges across which phi crosses 0.5 (so a front narrower than a cell is found)."""
    points, cells = _cells(mesh)
    values = _evaluate(phi, mesh, points)
    lo, hi = phi_band
    found = [points[(values > lo) & (values < hi)]]
    k = cells.shape[1]
    for a in range(k):
        for b in range(a + 1, k):
            va, vb = values[cells[:, a]], values[cells[:, b]]
            across = (va - 0.5) * (vb - 0.5) < 0
            found.append(0.5 * (points[cells[across, a]] + points[cells[across, b]]))
    return np.unique(np.concatenate(found), axis=0)


def _copy(base):
    """A new ngsolve.Mesh on a copy of the netgen mesh of ``base`` (bisection changes it)."""
    return Mesh(base.ngmesh.Copy())


def adapted_mesh(base, size, max_passes: int = 20):
    """Bisect cells of a copy of ``base`` until each is no longer than ``size(centres)``.

    ``size``: function of an (n, dim) array of cell centres returning the wanted longest
    edge per cell [m]. Returns the new ``ngsolve.Mesh`` (``base`` is not changed); a mesh
    that still has too large cells after ``max_passes`` passes is returned as it is."""
    mesh = _copy(base)
    for _ in range(max_passes):
        points, cells = _cells(mesh)
        centres, longest = _cell_sizes(points, cells)
        marked = longest > size(centres) * (1 + 1e-9)
        if not marked.any():
            break
        for el, flag in zip(mesh.Elements(), marked):
            mesh.SetRefinementFlag(el, bool(flag))
        mesh.Refine()
    return mesh


def _size_function(options: AdaptOptions, front, damaged=None):
    tree = cKDTree(front) if len(front) else None
    damaged_tree = cKDTree(damaged) if damaged is not None and len(damaged) else None

    def size(centres):
        h = np.full(len(centres), np.inf)
        if tree is not None:
            dist, _ = tree.query(centres)
            h = options.h_front + options.growth * np.maximum(dist - options.band, 0.0)
        if damaged_tree is not None:
            dist, _ = damaged_tree.query(centres)
            h = np.minimum(h, options.h_damage + options.growth * dist)
        return h

    return size


# ------------------------------------------------------------------------- transfer
def _history_interpolant(history, order: int):
    """Element-wise polynomial of degree ``order`` fitted to the values of an
    IntegrationRuleSpace field by least squares over the space's own points (its L2
    projection with that rule; an interpolation where the points are as many as the
    polynomial's coefficients), so that it can be evaluated anywhere in the cell."""
    irs = history.space
    mesh = irs.mesh
    rules = irs.GetIntegrationRules()
    npoints = irs.ndof // max(mesh.ne, 1)
    while order > 0 and L2(mesh, order=order).ndof // max(mesh.ne, 1) > npoints:
        order -= 1
    space = L2(mesh, order=order)
    u, v = space.TnT()
    mass = BilinearForm(u * v * dx(intrules=rules), symmetric=True).Assemble()
    rhs = LinearForm(history * v * dx(intrules=rules)).Assemble()
    out = GridFunction(space)
    out.vec.data = mass.mat.Inverse(inverse="sparsecholesky") * rhs.vec
    return out


def _cell_keys(mesh) -> list[bytes]:
    """One key per cell: its vertex coordinates in the cell's order (rounded)."""
    points, cells = _cells(mesh)
    scale = float(np.ptp(points)) or 1.0
    rounded = np.round(points[cells] / scale, 12)
    return [row.tobytes() for row in rounded.reshape(len(cells), -1)]


def _move_history(old, new, order: int) -> None:
    """H on the new mesh's integration points from the old mesh's, never below 0: copied
    in the cells both meshes share (same vertices in the same order, hence the same
    points), through the old cell's fitted polynomial (:func:`_history_interpolant`)
    elsewhere."""
    old_mesh, new_mesh = old.space.mesh, new.space.mesh
    where_points = GridFunction(new.space ** new_mesh.dim)  # the points' coordinates
    where_points.Interpolate(CoefficientFunction((x, y, z)[:new_mesh.dim]))
    pts = where_points.vec.FV().NumPy().reshape(new_mesh.dim, -1).T
    values = new.vec.FV().NumPy()
    values[:] = np.maximum(_evaluate(_history_interpolant(old, order), old_mesh, pts), 0.0)
    k_old = old.space.ndof // max(old_mesh.ne, 1)
    k_new = new.space.ndof // max(new_mesh.ne, 1)
    if k_old != k_new:
        return
    where = {key: i for i, key in enumerate(_cell_keys(old_mesh))}
    pairs = np.array([(j, where[key]) for j, key in enumerate(_cell_keys(new_mesh))
                      if key in where], dtype=int).reshape(-1, 2)
    if len(pairs):
        source = old.vec.FV().NumPy().reshape(-1, k_old)
        values.reshape(-1, k_new)[pairs[:, 0]] = source[pairs[:, 1]]


class _NodalInterpolation:
    """Nodal interpolation of fields of another mesh into an H1/VectorH1 space of order 1
    or 2, by vectorized point evaluation at the vertices and edge midpoints (NGSolve's
    ``Interpolate`` of a field of another mesh searches every point separately, 50x
    slower). H1's vertex dofs are the nodal values; an order-2 edge dof is the midpoint
    value less the mean of the end values, over the edge bubble's midpoint value."""

    def __init__(self, space):
        mesh = space.mesh
        self.space = space
        self.points = np.array([v.point for v in mesh.vertices])
        self.vertex_dofs = np.array([list(space.GetDofNrs(NodeId(VERTEX, i)))
                                     for i in range(mesh.nv)], dtype=int)
        edge_dofs = [list(space.GetDofNrs(NodeId(EDGE, i))) for i in range(mesh.nedge)]
        used = [i for i, dofs in enumerate(edge_dofs) if dofs]  # (a refined mesh keeps
        self.edge_dofs = None                                    # its parents' edges)
        if used:
            self.edge_dofs = np.array([edge_dofs[i] for i in used], dtype=int)
            edges = mesh.edges
            self.ends = np.array([[v.nr for v in edges[i].vertices] for i in used], dtype=int)
            self.midpoints = self.points[self.ends].mean(axis=1)
            bubble = GridFunction(space)
            bubble.vec.FV().NumPy()[self.edge_dofs.ravel()] = 1.0
            self.bubble = _evaluate(bubble, mesh, self.midpoints).reshape(
                self.edge_dofs.shape)

    @staticmethod
    def fits(space) -> bool:
        return (space.mesh.dim == 2 and type(space).__name__ in ("H1", "VectorH1")
                and space.globalorder <= 2)

    def __call__(self, source, source_mesh) -> np.ndarray:
        out = np.zeros(self.space.ndof)
        at_vertices = _evaluate(source, source_mesh, self.points).reshape(
            self.vertex_dofs.shape)
        out[self.vertex_dofs] = at_vertices
        if self.edge_dofs is not None:
            at_mid = _evaluate(source, source_mesh, self.midpoints).reshape(
                self.edge_dofs.shape)
            linear = at_vertices[self.ends].mean(axis=1)
            out[self.edge_dofs] = (at_mid - linear) / self.bubble
        return out


def transfer(sim: Simulation, mesh) -> Simulation:
    """A :class:`Simulation` of ``sim``'s scene on ``mesh`` in ``sim``'s state.

    Fields by nodal interpolation (the new mesh's points must lie in the old mesh), phi and
    d kept in [0, 1]; the damage history through :func:`_history_interpolant`; time, step
    count, step history and step-controller state unchanged. The new simulation's solvers
    start afresh (no factorization carries over)."""
    arrays, meta = checkpoint.state(sim)
    new = Simulation(dataclasses.replace(sim.scene, mesh=mesh))
    moved = {}
    interpolation = {}
    for key, values in arrays.items():
        sym = key.rsplit("/", 1)[-1]  # gf/T, gf_old/T, substepper/carry/T, ...
        if key in NOT_MOVED or key in ("H", "H_old"):
            continue
        if sym not in sim.store.gf or values.shape != (sim.store.gf[sym].space.ndof,):
            raise ValueError(f"transfer: the state array {key!r} is not a field of this "
                             "simulation; it cannot be moved to another mesh")
        source = GridFunction(sim.store.gf[sym].space)
        source.vec.FV().NumPy()[:] = values
        space = new.store.gf[sym].space
        if _NodalInterpolation.fits(space):
            if sym not in interpolation:
                interpolation[sym] = _NodalInterpolation(space)
            out = interpolation[sym](source, sim.mesh)
        else:
            target = GridFunction(space)
            target.Interpolate(source)
            out = target.vec.FV().NumPy().copy()
        if sym in ("phi", "d"):
            np.clip(out, 0.0, 1.0, out=out)
        moved[key] = out
    if "damage" in sim.fields:
        dmg, dmg_new = sim.fields["damage"], new.fields["damage"]
        _move_history(dmg.history, dmg_new.history, dmg.history_order)
        moved["H"] = dmg_new.history.vec.FV().NumPy().copy()
        if np.array_equal(dmg.history.vec.FV().NumPy(), dmg.history_old.vec.FV().NumPy()):
            moved["H_old"] = moved["H"].copy()  # (between steps they are equal)
        else:
            _move_history(dmg.history_old, dmg_new.history_old, dmg.history_order)
            moved["H_old"] = dmg_new.history_old.vec.FV().NumPy().copy()
    meta = dict(meta, blocks=[dict(b, inputs=None) for b in meta["blocks"]])
    checkpoint.restore(new, moved, meta)
    return new


def history_transfer_error(sim: Simulation, mesh) -> dict:
    """What moving H to ``mesh`` and back loses: the round trip's largest and mean
    pointwise change relative to max H, and the change of max H. (Exactly zero where the
    new mesh only refines the old one and back is the identity.)"""
    if "damage" not in sim.fields:
        raise ValueError("history_transfer_error: the scene has no damage field")
    H = sim.fields["damage"].history
    order = sim.fields["damage"].history_order
    there = GridFunction(IntegrationRuleSpace(mesh, order=order))
    _move_history(H, there, order)
    back = GridFunction(H.space)
    _move_history(there, back, order)
    a, b = H.vec.FV().NumPy(), back.vec.FV().NumPy()
    scale = float(np.max(np.abs(a))) or 1.0
    return {"max_relative_change": float(np.max(np.abs(b - a))) / scale,
            "mean_relative_change": float(np.mean(np.abs(b - a))) / scale,
            "max_H_change": (float(b.max()) - float(a.max())) / scale}


# ------------------------------------------------------------------------ the run
@dataclass(frozen=True)
class Adaptation:
    """One re-built mesh: at ``time`` [s], ``cells``, the ``wall`` seconds it took (mesh,
    new simulation, transfer) and the relative change of max H that the transfer made."""

    time: float
    cells: int
    wall: float
    max_history_change: float


class AdaptiveRun:
    """Run a scene on meshes that follow the front (see the module docstring).

    ``scene.mesh`` is the base mesh (simplices). The first mesh is adapted to the initial
    conditions (repeatedly, as the refined mesh resolves the initial front better); the
    mesh is re-built after an accepted step when the front has left the middle of its
    band. ``adaptations`` lists them (:class:`Adaptation`)."""

    def __init__(self, scene, options: AdaptOptions):
        if any(el.type.name not in ("TRIG", "TET") for el in scene.mesh.Elements()):
            raise ValueError("AdaptiveRun: the base mesh must be of triangles or tetrahedra "
                             "(NGSolve bisects marked simplices only)")
        if "freezing" not in scene.physics:
            raise ValueError("AdaptiveRun: the mesh follows the freezing front; the scene "
                             f"has no freezing field (physics {sorted(scene.physics)})")
        self.base = scene.mesh
        self.options = options
        self.adaptations = []
        self.sim = self._initial(scene)
        self._front = self._front_now()

    def _initial(self, scene):
        mesh = self.base
        for _ in range(self.options.max_passes):
            sim = Simulation(dataclasses.replace(scene, mesh=mesh))
            sim.initialise()
            front = front_points(sim.store.gf["phi"], mesh, self.options.phi_band)
            new = adapted_mesh(self.base, _size_function(self.options, front),
                               self.options.max_passes)
            if new.ne == mesh.ne:
                return sim
            mesh = new
        return sim

    def _front_now(self) -> np.ndarray:
        return front_points(self.sim.store.gf["phi"], self.sim.mesh, self.options.phi_band)

    def _moved(self, front) -> bool:
        """Whether ``front`` has left the middle of the band built around the last one."""
        if not len(front):
            return False
        if not len(self._front):
            return True
        dist, _ = cKDTree(self._front).query(front)
        return float(dist.max()) > 0.5 * self.options.band

    def adapt(self, front=None) -> None:
        """Re-build the mesh around the current front (``front``: its points, if already
        found) and move the state onto it."""
        wall = _time.perf_counter()
        sim = self.sim
        if front is None:
            front = self._front_now()
        damaged = None
        if self.options.h_damage is not None and "d" in sim.store.gf:
            pts, _ = _cells(sim.mesh)
            d = _evaluate(sim.store.gf["d"], sim.mesh, pts)
            damaged = pts[d > self.options.d_threshold]
        mesh = adapted_mesh(self.base, _size_function(self.options, front, damaged),
                            self.options.max_passes)
        self.sim = transfer(sim, mesh)
        self._front = front
        change = 0.0
        if "damage" in sim.fields:  # what the history's transfer did to its maximum
            before = float(np.max(sim.fields["damage"].history.vec.FV().NumPy(), initial=0))
            after = float(np.max(self.sim.fields["damage"].history.vec.FV().NumPy(),
                                 initial=0))
            change = (after - before) / before if before > 0 else 0.0
        self.adaptations.append(Adaptation(sim.t, mesh.ne, _time.perf_counter() - wall,
                                           change))

    def steps(self):
        """Generator of accepted steps (``StepInfo``) to the scene's end time."""
        while True:
            advanced = False
            for info in self.sim.steps():
                advanced = True
                yield info
                front = self._front_now()
                if self._moved(front):
                    break
            else:
                return
            if not advanced:
                return
            self.adapt(front)
