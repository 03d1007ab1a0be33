"""Time-step error of max d in Case I: one run per call, printed as one JSON line.

    python -m benchmarks.time_convergence fixed N END DT SUBSTEP [--rtol R] [--scheme S]
    python -m benchmarks.time_convergence adaptive N END [--substep H] [--d-target X]
                                          [--phi-target Y] [--rtol R] [--scheme S]

``fixed``: mechanics/damage steps of DT and (T, phi) substeps of at most SUBSTEP, no
step or substep control (``target_change = {}``, ``adapt_substeps=False``, no
``substep_tolerance``), so that runs with other solver tolerances take the same steps.
``adaptive``: the cases' step control with another largest substep, damage target or an
added front target (``target_change["phi"]``). ``--rtol`` sets rtol = xtol of the (T, phi)
block (and, with ``fixed``, of mechanics). The numbers of docs/modelling-choices.md, "Time-
step error of max d at fine meshes", and of benchmarks/RESULTS.md, "Case I: max d against
mesh and time resolution", were made with these runs. ``--scheme``: the (T, phi) substeps'
time discretization (``TimeStepOptions.substep_scheme``: backward-euler or bdf2);
``--[no-]sample-history``: ``TimeStepOptions.sample_history``; both default to the case's
(bdf2, on; ``--scheme backward-euler --no-sample-history`` is backward Euler with the
history sampled at the step ends only). ``--record LABEL`` also puts the run as the row
``LABEL`` of the record ``benchmarks/results/case1-time-resolution.json`` (kind
``time-resolution``: max d at 0.5, 1 and 3 s, interpolated linearly in the history), which
``python -m benchmarks report`` renders into "Case I: max d against mesh and time resolution".
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

from . import report
from .solver_options import fixed_steps

NAME = "case1-time-resolution"
#: the instants [s] of the record's max d columns
INSTANTS = (0.5, 1.0, 3.0)


def d_at(history, t: float):
    """max d at ``t``, interpolated linearly between the history's steps (None past its end)."""
    for (t0, d0), (t1, d1) in zip([(0.0, 0.0)] + history[:-1], history):
        if t0 <= t <= t1:
            return d0 + (d1 - d0) * (t - t0) / (t1 - t0)
    return None


def record(label: str, out: dict, argv: list[str]) -> None:
    """Put the run ``out`` as the row ``label`` of the record NAME and render the page."""
    row = {"label": label, "command": " ".join(["python -m benchmarks.time_convergence",
                                                 *argv]),
           "n": out["n"], "substep": out["substep"], "d_target": out["d_target"],
           "steps": out["steps"], "substeps": out["substeps"], "wall": out["wall"],
           "d_at": {f"{t:g}": d_at(out["history"], t) for t in INSTANTS},
           "history": out["history"]}
    report.write_rows(NAME, [row], lambda r: r["label"] == label, {
        "kind": "time-resolution", "command": "python -m benchmarks.time_convergence adaptive "
        "N END [--substep H] [--d-target X] --record LABEL",
        "description": "Max d of Case I, one run each; max d between steps interpolated "
                       "linearly in the run's history"}, report.context())


def _scene(args):
    scene = _resolution(args)
    given = {k: v for k, v in (("substep_scheme", args.scheme),
                               ("sample_history", args.sample_history)) if v is not None}
    return dataclasses.replace(scene, time_step=dataclasses.replace(scene.time_step, **given))


def _resolution(args):
    import ngcryo.cases as C

    if args.mode == "fixed":
        case = C.case1(**C.WHOLE_SQUARE, n=args.n, dt=args.dt, end_time=args.end)
        return fixed_steps(case.scene, args.substep, args.rtol)
    scene = C.case1(**C.WHOLE_SQUARE, n=args.n, end_time=args.end).scene
    thermal = dataclasses.replace(C.CASE_NEWTON, rtol=args.rtol, xtol=args.rtol)
    targets = {"d": args.d_target, **({"phi": args.phi_target} if args.phi_target else {})}
    steps = dataclasses.replace(scene.time_step, target_change=targets)
    return dataclasses.replace(scene, newton=thermal,
                               newton_by_field={**scene.newton_by_field, "damage": C.CASE_NEWTON},
                               substep=args.substep, time_step=steps)


def main(argv=None) -> dict:
    import ngcryo.cases as C
    from ngcryo.simulation import Simulation

    p = argparse.ArgumentParser(prog="python -m benchmarks.time_convergence")
    p.add_argument("mode", choices=("fixed", "adaptive"))
    p.add_argument("n", type=int)
    p.add_argument("end", type=float)
    p.add_argument("dt", type=float, nargs="?", default=None)
    p.add_argument("substep_fixed", type=float, nargs="?", default=None)
    p.add_argument("--substep", type=float, default=C.THERMAL_SUBSTEP)
    p.add_argument("--d-target", type=float, default=C.DAMAGE_INCREMENT)
    p.add_argument("--phi-target", type=float, default=None)
    p.add_argument("--rtol", type=float, default=C.CASE_NEWTON.rtol)
    p.add_argument("--scheme", choices=("backward-euler", "bdf2"), default=None,
                   help="(T, phi) substep scheme (default: the case's, bdf2)")
    p.add_argument("--sample-history", action=argparse.BooleanOptionalAction, default=None,
                   help="H also at the substep ends (default: the case's, on)")
    p.add_argument("--record", default="", metavar="LABEL",
                   help=f"also store the run as the row LABEL of results/{NAME}.json")
    argv = sys.argv[1:] if argv is None else argv
    args = p.parse_args(argv)
    if args.mode == "fixed":
        if args.dt is None or args.substep_fixed is None:
            p.error("fixed needs DT and SUBSTEP")
        args.substep = args.substep_fixed
    elif args.dt is not None:
        p.error(f"adaptive takes no DT ({args.dt:g}); use --substep / --d-target / --phi-target")
    sim = Simulation(_scene(args))
    start = time.perf_counter()
    history = []
    for _ in sim.steps():
        history.append((round(sim.t, 6), float(sim.store.gf["d"].vec.FV().NumPy().max())))
    out = dict(vars(args), substep_fixed=None, steps=len(history), max_d=history[-1][1],
               substeps=sum(i.report.substeps for i in sim.history),
               wall=time.perf_counter() - start, history=history)
    print(json.dumps(out))
    if args.record:  # the command without --record LABEL
        rest = [a for a in argv if not a.startswith("--record=")]
        if "--record" in rest:
            i = rest.index("--record")
            rest = rest[:i] + rest[i + 2:]
        record(args.record, out, rest)
    return out


if __name__ == "__main__":
    main()
