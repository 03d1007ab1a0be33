"""MPI helpers for a mesh distributed by NGSolve (``Mesh(ngmesh.Distribute(comm))``).

Serial meshes (``mesh.comm.size == 1``) take the fast local path everywhere: every helper
returns its argument unchanged. On a distributed mesh rank 0 holds no elements; every
reduction is collective, so every rank must call it (the control flow of a Newton solve or
a step must be the same on all ranks).
"""

from __future__ import annotations

import numpy as np

__all__ = ["is_parallel", "is_root", "gsum", "gmax", "gmin", "gany", "master_mask",
           "vertex_points", "rank_folder", "barrier", "ranks", "collective", "distribute",
           "distribute_case", "world"]


def _comm(mesh_or_comm):
    c = getattr(mesh_or_comm, "comm", mesh_or_comm)
    return c if c is not None and c.size > 1 else None


def is_parallel(mesh) -> bool:
    return _comm(mesh) is not None


def _mpi4py(mesh):
    return _comm(mesh).mpi4py


def gsum(mesh, x):
    """Sum over ranks of a float or a numpy array."""
    c = _comm(mesh)
    if c is None:
        return x
    if np.ndim(x):
        return _mpi4py(mesh).allreduce(np.asarray(x, dtype=float))
    return c.Sum(float(x))


def gmax(mesh, x: float) -> float:
    c = _comm(mesh)
    return x if c is None else c.Max(float(x))


def gmin(mesh, x: float) -> float:
    c = _comm(mesh)
    return x if c is None else c.Min(float(x))


def gany(mesh, flag: bool) -> bool:
    c = _comm(mesh)
    return bool(flag) if c is None else c.Max(1.0 if flag else 0.0) > 0.5


def master_mask(fes) -> np.ndarray | None:
    """0/1 float mask of the dofs this rank owns (NGSolve's master: the lowest rank sharing
    it), so that a sum of cumulated values over the ranks counts each shared dof once;
    None on a serial space."""
    if not is_parallel(fes.mesh):
        return None
    return np.array(list(fes.ParallelDofs().MasterDofs()), dtype=float)


def vertex_points(mesh) -> np.ndarray:
    """Coordinates of this rank's vertices, shape (nv, k) (k = len(point), 0 rows on a rank
    without vertices)."""
    pts = np.array([v.point for v in mesh.vertices], dtype=float)
    return pts if pts.size else np.zeros((0, mesh.dim))


def is_root(mesh) -> bool:
    """Whether this process writes the shared files: always in serial, rank 0 under MPI."""
    c = _comm(mesh)
    return c is None or c.rank == 0


def rank_folder(mesh, folder):
    """``folder`` in serial; ``folder/rank<r>`` under MPI (a per-rank checkpoint)."""
    from pathlib import Path

    c = _comm(mesh)
    return Path(folder) if c is None else Path(folder) / f"rank{c.rank:03d}"


def barrier(mesh) -> None:
    c = _comm(mesh)
    if c is not None:
        c.Barrier()


def ranks(mesh) -> int:
    """The number of MPI ranks sharing ``mesh`` (1 in serial)."""
    c = _comm(mesh)
    return 1 if c is None else c.size


def collective(mesh, call):
    """``call()``, with its exception raised on every rank: under MPI, if ``call`` raises on
    some ranks, those raise their own exception and the others a ValueError naming the
    first failing rank and its message (a one-rank exception would leave the other ranks
    waiting in their next collective operation). Serial: just ``call()``."""
    c = _comm(mesh)
    if c is None:
        return call()
    try:
        out, err = call(), None
    except Exception as exc:  # noqa: BLE001 - re-raised below, on every rank
        out, err = None, exc
    messages = c.mpi4py.allgather(None if err is None else f"{type(err).__name__}: {err}")
    if err is not None:
        raise err
    failed = [(r, m) for r, m in enumerate(messages) if m is not None]
    if failed:
        raise ValueError(f"MPI rank {failed[0][0]} failed: {failed[0][1]}")
    return out


def distribute(scene, comm=None):
    """``scene`` on a mesh distributed over the ranks of ``comm`` (default
    ``MPI.COMM_WORLD``): rank 0 sends its ``scene.mesh`` (Netgen's ``Distribute``; it
    keeps no elements), the others receive their parts. Every rank calls it with the same
    scene, built the same way; its coefficient functions must be defined by coordinates
    (true of the shipped cases). A curved mesh (``mesh.Curve(order)``) is curved again to
    the same order on every part. With one rank, ``scene`` unchanged."""
    import dataclasses

    from mpi4py import MPI
    from netgen.meshing import Mesh as NetgenMesh
    from ngsolve import Mesh

    comm = MPI.COMM_WORLD if comm is None else comm
    if comm.size == 1:
        return scene
    curve = scene.mesh.GetCurveOrder()  # the same on every rank (the same serial mesh)
    if comm.rank == 0:
        mesh = Mesh(scene.mesh.ngmesh.Distribute(comm))
    else:
        mesh = Mesh(NetgenMesh.Receive(comm))
    if curve > 1:  # a curved boundary, curved again on each part from the serial geometry
        mesh.ngmesh.SetGeometry(scene.mesh.ngmesh.GetGeometry())
        mesh.Curve(curve)
    return dataclasses.replace(scene, mesh=mesh)


#: environment variables that a launcher sets in every MPI process (Open MPI, PMIx, PMI,
#: MPICH's Hydra); without one of them :func:`world` does not import mpi4py
_LAUNCHED = ("OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE", "MPI_LOCALNRANKS")


def world():
    """``MPI.COMM_WORLD`` of a run started by mpirun (srun, ...) on more than one rank;
    None otherwise: not started by an MPI launcher, mpi4py not installed, or one rank.
    Outside a launcher mpi4py is not imported, so a serial run does not initialize MPI."""
    import importlib.util
    import os

    if not any(key in os.environ for key in _LAUNCHED):
        return None
    if importlib.util.find_spec("mpi4py") is None:
        return None
    from mpi4py import MPI

    return MPI.COMM_WORLD if MPI.COMM_WORLD.size > 1 else None


def distribute_case(case, comm=None):
    """``case`` with its scene on the distributed mesh (:func:`distribute`). A seed layer
    computed at the serial mesh's vertices (``case.extra["seed"]``: a scene file's or
    :func:`ngcryo.freezing_scene`'s ``seed`` without a ``distance``, Case IV's outline) is
    computed again on this rank's part, from the boundary facets of every rank
    (:func:`ngcryo.seed.boundary_distance`): the same vertex values as the serial mesh's.
    Every rank calls it with the same case. With one rank, ``case`` unchanged."""
    import dataclasses

    scene = distribute(case.scene, comm)
    if scene is case.scene:
        return case
    seed = case.extra.get("seed")
    if seed is not None:
        from .seed import seed_layer

        initial = dict(scene.initial)
        initial["phi"] = seed_layer(scene.mesh, seed["boundaries"], seed["thickness"],
                                    seed["steepness"], outline=seed["outline"])
        scene = dataclasses.replace(scene, initial=initial)
    return dataclasses.replace(case, scene=scene)
