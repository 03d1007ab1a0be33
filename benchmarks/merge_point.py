"""Case II's damage where two freezing fronts meet: one run per call, one JSON line.

    python -m benchmarks.merge_point [--n 32] [--substep H] [--dt DT]
                                     [--damage-increment X] [--samples-per-substep M]

The cases' step control (``ngcryo.cases``) with another largest (T, phi) substep, largest
quasi-static step, damage increment or number of history samples per substep
(``TimeStepOptions.samples_per_substep``). Prints d at (-0.375, -0.375) L_R from the centre
(where the fronts of the left and bottom edges meet), the global max d (nodal), d on the
paper's line at X1 = -0.375 L_R, the step, substep and Newton counts, and the wall time per
block. The table "What the cap costs" of docs/modelling-choices.md was made with these
runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time


def main(argv=None) -> dict:
    import numpy as np

    from ngcryo import Simulation, output
    from ngcryo.cases import WHOLE_SQUARE, L_R, case2, with_time_resolution

    p = argparse.ArgumentParser(prog="python -m benchmarks.merge_point")
    p.add_argument("--n", type=int, default=32, help="quadrilaterals per side (default 32)")
    p.add_argument("--substep", type=float, default=None, help="largest (T, phi) substep [s]")
    p.add_argument("--dt", type=float, default=None, help="largest quasi-static step [s]")
    p.add_argument("--damage-increment", type=float, default=None)
    p.add_argument("--samples-per-substep", type=int, default=1)
    args = p.parse_args(argv)
    case = with_time_resolution(case2(**WHOLE_SQUARE, n=args.n, dt=args.dt),
                                substep=args.substep, damage_increment=args.damage_increment)
    scene = case.scene
    scene = dataclasses.replace(scene, time_step=dataclasses.replace(
        scene.time_step, samples_per_substep=args.samples_per_substep))
    sim = Simulation(scene)
    start = time.perf_counter()
    for _ in sim.steps():
        pass
    wall = time.perf_counter() - start
    d, mesh, s = sim.store.gf["d"], sim.mesh, output.summary(sim)
    result = dict(vars(args), steps=s["steps"], substeps=s["substeps"],
                  d_meet=float(d(mesh(0.125 * L_R, 0.125 * L_R))),
                  max_d=float(np.max(d.vec.FV().NumPy())),
                  d_line=float(d(mesh(0.125 * L_R, 0.5 * L_R))), wall=wall,
                  newton_iterations=s["newton_iterations"], block_wall=s["block_wall"])
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
