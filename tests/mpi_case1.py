"""Case I (``case1(n=16, end_time=0.2)``) on a distributed mesh, for tests/test_mpi.py.

    mpirun -n 3 python tests/mpi_case1.py run OUT.json [CHECKPOINT]
    mpirun -n 2 python tests/mpi_case1.py resume OUT.json CHECKPOINT

``run``: steps the case (serially with one process) and writes on rank 0 the step table,
the Newton iterations per block, max d and the fields at :data:`POINTS` to ``OUT.json``;
with ``CHECKPOINT``, each rank saves its checkpoint at the end (``CHECKPOINT/rank<r>``).
``resume``: loads that checkpoint and writes, on rank 0, what each rank raised.
"""

from __future__ import annotations

import json
import sys

import numpy as np


def points(side: float) -> tuple[np.ndarray, np.ndarray]:
    """A 9 x 9 grid over the quarter square of side ``side``, off its edges."""
    g = np.linspace(0.013, 0.987, 9) * side
    x, y = np.meshgrid(g, g)
    return x.ravel(), y.ravel()


def sample(mesh, gf, x, y, comm=None) -> np.ndarray:
    """``gf`` at the points (x, y), shape (npoints, gf.dim), from the ranks holding them
    (averaged over the ranks that found a point on their subdomain interface)."""
    pts = mesh(x, y)
    found = pts["nr"] >= 0
    values = np.zeros((x.size, gf.dim))
    if found.any():
        values[found] = np.asarray(gf(pts[found])).reshape(int(found.sum()), gf.dim)
    if comm is not None and comm.size > 1:
        count = comm.allreduce(found.astype(float))
        values = comm.allreduce(values) / np.maximum(count, 1.0)[:, None]
    return values


def run_case1(comm=None, checkpoint_folder=None) -> dict:
    """The run's record: steps, Newton iterations per block, max d and point samples."""
    from ngcryo import Simulation, checkpoint
    from ngcryo.cases import L_R, case1
    from ngcryo.parallel import distribute, gmax, rank_folder

    scene = case1(n=16, end_time=0.2).scene
    if comm is not None:
        scene = distribute(scene, comm)
    sim = Simulation(scene)
    steps = []
    for info in sim.steps():
        d = sim.store.gf["d"].vec.FV().NumPy()
        steps.append({"t": info.time, "dt": info.dt, "retries": info.retries,
                      "passes": info.report.passes, "substeps": info.report.substeps,
                      "newton": {str(k): v for k, v in info.report.newton_iterations.items()},
                      "max_d": gmax(sim.mesh, float(np.max(d, initial=-np.inf)))})
    x, y = points(L_R / 2)
    fields = {s: sample(sim.mesh, gf, x, y, comm).tolist() for s, gf in sim.store.gf.items()}
    if checkpoint_folder is not None:
        checkpoint.save(sim, rank_folder(sim.mesh, checkpoint_folder))
    return {"steps": steps, "fields": fields}


def resume_case1(comm, checkpoint_folder) -> str | None:
    """The ValueError message of loading the checkpoint on this rank (None: loaded)."""
    from ngcryo import Simulation, checkpoint
    from ngcryo.cases import case1
    from ngcryo.parallel import distribute, rank_folder

    sim = Simulation(distribute(case1(n=16, end_time=0.2).scene, comm))
    try:
        checkpoint.load(sim, rank_folder(sim.mesh, checkpoint_folder))
    except ValueError as err:
        return str(err)
    return None


def main(argv) -> None:
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    mode, out = argv[0], argv[1]
    folder = argv[2] if len(argv) > 2 else None
    if mode == "run":
        result = run_case1(comm if comm.size > 1 else None, folder)
    else:
        result = {"messages": comm.gather(resume_case1(comm, folder), root=0)}
    result["ranks"] = comm.size
    if comm.rank == 0:
        with open(out, "w", encoding="utf-8") as fh:
            json.dump(result, fh)


if __name__ == "__main__":
    main(sys.argv[1:])
