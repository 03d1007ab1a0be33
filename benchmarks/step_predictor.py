"""One case run with the mechanics step predictor on and off: solver counts and max d.

    python -m benchmarks.step_predictor CASE [--size S] [--steps N]

``CASE`` is case1 ... case4, or sent (the SENT validation at h = l/2 with load increments
5e-4 / 5e-5 mm, the cheap configuration of ``python -m benchmarks run sent --quick``;
its scene has the predictor off, this switches it on and off);
``--size`` the mesh size of ``ngcryo run`` (cells per edge for cases I-II, maxh [m] for
III-IV; default the case's); ``--steps`` stops after N steps
(default: the whole run); ``--label`` names the scene in the table (default from the
arguments). Each setting runs in this process, one after the other; prints one JSON line per
setting (Newton iterations and factorizations per block, passes, retries, substeps, block
walls, max d) and puts both as rows of the record ``benchmarks/results/step-predictor.json``
(kind ``step-predictor``; rows of the same command replaced), from which
``python -m benchmarks report`` renders benchmarks/RESULTS.md, "Step predictor on and off".
The counts are deterministic; the walls are one run each.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

from . import report

NAME = "step-predictor"


DESCRIPTION = ("The mechanics step predictor (`TimeStepOptions.step_predictor`) switched off "
               "and on in the same scene, one run each")


def _scene(case_name: str, size):
    if case_name == "sent":
        from ngcryo.validation.sent import load_program, sent_scene

        from .validations import MM, SENT_L

        program = load_program(5e-4 * MM, 5e-5 * MM, switch=5e-3 * MM, end=7e-3 * MM)
        return sent_scene(SENT_L, SENT_L / 2, program=program)
    from ngcryo.case_runner import make_case

    return make_case(case_name, mesh_size=size).scene


def run(case_name: str, size, steps: int | None, predictor: bool) -> dict:
    from ngcryo.output import summary
    from ngcryo.simulation import Simulation

    scene = _scene(case_name, size)
    scene = dataclasses.replace(scene, time_step=dataclasses.replace(
        scene.time_step, step_predictor=predictor))
    sim = Simulation(scene)
    t0 = time.perf_counter()
    for info in sim.steps():
        if steps is not None and info.step >= steps:
            break
    wall = time.perf_counter() - t0
    digest = summary(sim)  # the run's counters, summed over its steps
    return {"case": case_name, "size": size, "predictor": predictor,
            **{key: digest[key] for key in ("steps", "time", "newton_iterations",
                                            "block_factorizations", "passes", "retries",
                                            "substeps", "d_max")},
            "block_wall_s": {b.name: round(b.wall, 2) for b in sim.blocks},
            "wall_s": round(wall, 1)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.step_predictor",
                                description=__doc__.splitlines()[0])
    p.add_argument("case", choices=("case1", "case2", "case3", "case4", "sent"))
    p.add_argument("--size", type=float, default=None)
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--label", default="", help="the scene's name in the table")
    args = p.parse_args(argv)
    size = args.size
    if size is not None and args.case in ("case1", "case2"):
        size = int(size)
    command = " ".join(["python -m benchmarks.step_predictor", args.case]
                       + ([f"--size {size:g}"] if size is not None else [])
                       + ([f"--steps {args.steps}"] if args.steps else []))
    label = args.label or (f"{args.case}" + (f" size {size:g}" if size is not None else "")
                           + (f", {args.steps} steps" if args.steps else ", whole run"))
    rows = []
    for predictor in (False, True):
        rows.append({"label": label, "command": command,
                     **run(args.case, size, args.steps, predictor)})
        print(json.dumps(rows[-1]), flush=True)
    report.write_rows(NAME, rows, lambda r: r["command"] == command, {
        "kind": "step-predictor", "command": "python -m benchmarks.step_predictor CASE "
        "[--size S] [--steps N]", "description": DESCRIPTION}, report.context())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
