"""Command line: ``ngcryo run CASE``, ``validate NAME``, ``study FILE``, ``list``, ``--version``.

Exit status 2 with a one-line message for bad input (argparse and ValueError), 1 for a run
that stopped (SimulationError), 128 + the signal number for a run stopped by SIGINT (130) or
SIGTERM (143) after writing its checkpoint -- the message says how to resume it.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    from . import __version__

    p = argparse.ArgumentParser(prog="ngcryo", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    ls = sub.add_parser("list", help="list the validations and cases (--params: the material "
                        "parameters)")
    ls.add_argument("--params", action="store_true",
                    help="every material parameter with its unit, the representative cases' "
                         "value and the allowed range")
    r = sub.add_parser("run", help="run one of the paper's representative cases (§5)")
    r.add_argument("case", choices=["case1", "case2", "case3", "case4"])
    r.add_argument("--out", default=None, help="output folder (default results/CASE)")
    r.add_argument("--mesh-size", type=float, default=None,
                   help="cells per side (case1/2) or maxh [m] (case3/4)")
    r.add_argument("--dt", type=float, default=None, help="largest time step [s]")
    r.add_argument("--end-time", type=float, default=None, help="end time [s]")
    r.add_argument("--substep", type=float, default=None, metavar="H",
                   help="largest (T, phi) substep [s] (default 0.04; smaller for a "
                        "time-converged max d at fine meshes, docs/cases.md)")
    r.add_argument("--damage-increment", type=float, default=None, metavar="X",
                   help="wanted largest change of d per step (default 0.005)")
    r.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                   help="material parameter override, e.g. --set G_c=1.0 (repeatable)")
    r.add_argument("--refine", type=int, default=0, metavar="K",
                   help="split every cell K times (h / 2^K) and halve the substep cap and "
                        "the damage increment K times with it (default 0)")
    r.add_argument("--grading", type=float, default=None, metavar="BETA",
                   help="case1/2: cells graded towards the edges (0: uniform; see "
                        "ngcryo.geometry.edge_grading)")
    r.add_argument("--history-energy", choices=("pressure", "displacement"), default=None,
                   help="how the damage-driving psi_0 is evaluated: from the mixed pressure "
                        "(default) or pointwise from the displacement (mesh-dependent, "
                        "docs/accuracy.md)")
    r.add_argument("--overwrite", action="store_true",
                   help="remove an earlier run's outputs in --out first")
    r.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the interrupted run in DIR from its last checkpoint, with "
                        "the options stored there (options given again must agree)")
    r.add_argument("--checkpoint-every", type=int, default=None, metavar="N",
                   help="restart points every N steps (default 10), each with a checkpoint "
                        "(always: at each output instant, on SIGINT/SIGTERM, at the end); a "
                        "run resumed from a restart point repeats the uninterrupted one")
    r.add_argument("--checkpoint-wall", type=float, default=None, metavar="S",
                   help="checkpoint at the first restart point after S seconds of wall "
                        "time (default 300; 0: never)")
    r.add_argument("--json", action="store_true",
                   help="print the run's summary.json to stdout instead of the short report "
                        "(e.g. for | jq)")
    r.add_argument("--no-progress", action="store_true",
                   help="no progress bar (default: a bar on a terminal only)")
    c = sub.add_parser("converge", help="run a case at refine = 0 .. LEVELS-1 and estimate "
                       "the discretization error of max d and Gamma (docs/accuracy.md)")
    c.add_argument("case", choices=["case1", "case2", "case3", "case4"])
    c.add_argument("--levels", type=int, default=3, help="refinement levels (default 3)")
    c.add_argument("--end-time", type=float, default=None, help="end time [s]")
    c.add_argument("--mesh-size", type=float, default=None,
                   help="level-0 cells per side (case1/2) or maxh [m] (case3/4)")
    c.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                   help="material parameter override (repeatable)")
    c.add_argument("--grading", type=float, default=None, metavar="BETA",
                   help="case1/2: cells graded towards the edges (as for run)")
    c.add_argument("--history-energy", choices=("pressure", "displacement"), default=None,
                   help="psi_0 evaluation (as for run)")
    c.add_argument("--out", default=None, help="folder (default results/CASE-converge)")
    c.add_argument("--resume", action="store_true",
                   help="keep the levels already complete in --out; resume a killed one")
    v = sub.add_parser("validate", help="run one of the paper's validations (§4)")
    v.add_argument("name", choices=["stefan", "uniaxial", "sent", "all"])
    v.add_argument("--full", action="store_true", help="full size (see docs/validation.md)")
    v.add_argument("--out", default="results/validation", help="output folder")
    st = sub.add_parser("study", help="run a parameter study from a TOML file "
                        "(docs/studies.md)")
    st.add_argument("file", help="study file (TOML: case, [fixed], [axes], [metrics], [search])")
    st.add_argument("--out", default=None, help="results folder (default results/NAME)")
    st.add_argument("--workers", type=int, default=None,
                    help="local processes (default: the usable cores)")
    st.add_argument("--scheduler", default=None, metavar="ADDR",
                    help="run on the Dask cluster at ADDR (tcp://host:8786), or 'local' for a "
                         "Dask LocalCluster; needs ngcryo[study]")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from .errors import SimulationError
    from .validation.runner import VALIDATIONS, run_validation

    if args.command == "list":
        from .cases import CASES

        if args.params:
            from .parameters import parameter_table

            rows = parameter_table()
            print(f"{'parameter':12s} {'unit':14s} {'value':>12s}  {'allowed':22s} description")
            for r in rows:
                value = r["value"] if isinstance(r["value"], str) else f"{r['value']:.6g}"
                print(f"{r['name']:12s} {r['unit']:14s} {value:>12s}  {r['allowed']:22s} "
                      f"{r['description']}")
            return 0
        print("cases:", ", ".join(CASES))
        print("validations:", ", ".join(VALIDATIONS))
        return 0
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "study":
            return _study(args)
        if args.command == "converge":
            return _converge(args)
        names = list(VALIDATIONS) if args.name == "all" else [args.name]
        for name in names:
            summary = run_validation(name, args.out, args.full)
            print(f"{name}: {json.dumps(summary, indent=2)}")
            print(f"wrote {args.out}/{name}.csv, .png, .json")
    except ValueError as err:  # bad input: one line naming the parameter, exit status 2
        print("ngcryo: error: " + " ".join(str(err).split()), file=sys.stderr)
        return 2
    except SimulationError as err:
        print(f"ngcryo: the run stopped: {err}", file=sys.stderr)
        return 1
    return 0


def _resumed_options(args, given: dict) -> dict:
    """The run options stored in ``--resume DIR``'s checkpoint; options given on the command
    line must agree with them (ValueError naming the first that does not)."""
    from . import checkpoint
    from .case_runner import CHECKPOINT_FOLDER

    if args.overwrite:
        raise ValueError("--resume and --overwrite exclude each other")
    if args.out is not None and Path(args.out).resolve() != Path(args.resume).resolve():
        raise ValueError(f"--out {args.out!r} differs from --resume {args.resume!r}: a run "
                         "resumes in its own folder (omit --out)")
    meta = checkpoint.read_metadata(Path(args.resume) / CHECKPOINT_FOLDER)
    stored = dict(meta.get("extra", {}).get("run") or {})
    if stored.get("case") != args.case:
        raise ValueError(f"--resume {args.resume!r}: the checkpoint is of "
                         f"{stored.get('case')!r}, not {args.case!r}")
    for key, flag in (("mesh_size", "--mesh-size"), ("dt", "--dt"), ("end_time", "--end-time"),
                      ("substep", "--substep"), ("damage_increment", "--damage-increment"),
                      ("refine", "--refine"), ("history_energy", "--history-energy"),
                      ("grading", "--grading"), ("set", "--set")):
        value = given.get(key)
        if value not in (None, {}) and value != stored.get(key):
            was = "the default" if stored.get(key) is None else repr(stored.get(key))
            raise ValueError(f"{flag} {value!r} differs from the interrupted run's {was}: a "
                             f"resumed run keeps its options (omit {flag})")
    return stored


def _overrides(items) -> dict:
    """``--set PARAM=VALUE`` items as a dict (numbers as float)."""
    overrides = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected PARAM=VALUE, e.g. G_c=1.0")
        if key in overrides:
            raise ValueError(f"--set {key}: given more than once")
        try:
            overrides[key] = float(value)
        except ValueError:  # e.g. model=linear; a number parameter refuses it by name
            overrides[key] = value.strip()
    return overrides


def _mesh_size(args):
    """``--mesh-size``: cells per side (int) for case1/2, maxh [m] for case3/4, or None."""
    size = args.mesh_size
    if size is None:
        return None
    if args.case in ("case1", "case2"):
        if not (math.isfinite(size) and size >= 1 and size == int(size)):
            raise ValueError(f"--mesh-size {size!r}: {args.case} needs a whole number of "
                             "cells per side >= 1")
        return int(size)
    if not (math.isfinite(size) and size > 0):
        raise ValueError(f"--mesh-size {size!r}: {args.case} needs the element size maxh "
                         "[m], a finite number > 0")
    return size


def _grading(args):
    """``--grading``: for case1/2 only, a number in [0, 5]."""
    if args.grading is None:
        return None
    if args.case not in ("case1", "case2"):
        raise ValueError(f"--grading {args.grading!r}: only case1 and case2 have a graded "
                         f"mesh, not {args.case}")
    if not (math.isfinite(args.grading) and 0 <= args.grading <= 5):
        raise ValueError(f"--grading {args.grading!r}: must be a number in [0, 5] (0: uniform)")
    return float(args.grading)


def _converge(args) -> int:
    """``ngcryo converge CASE``: the table on stdout, convergence.json in --out."""
    from .convergence import converge, format_table

    result = converge(args.case, args.levels, args.end_time, args.out, _mesh_size(args),
                      _overrides(args.set), progress=False, resume=args.resume,
                      history_energy=args.history_energy, grading=_grading(args))
    print(format_table(result))
    return 0


def _run(args) -> int:
    from .case_runner import RunInterrupted, make_case, run_case

    overrides = _overrides(args.set)
    size = _mesh_size(args)
    if args.checkpoint_every is not None and args.checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every {args.checkpoint_every}: must be >= 1")
    if args.checkpoint_wall is not None and not args.checkpoint_wall >= 0:
        raise ValueError(f"--checkpoint-wall {args.checkpoint_wall!r}: must be >= 0 seconds "
                         "(0: no time-based checkpoints)")
    options = {"case": args.case, "mesh_size": size, "dt": args.dt, "end_time": args.end_time,
               "set": overrides}
    for key in ("substep", "damage_increment"):  # only when given: older checkpoints agree
        if getattr(args, key) is not None:
            options[key] = getattr(args, key)
    if args.refine:
        options["refine"] = args.refine
    if args.history_energy is not None:
        options["history_energy"] = args.history_energy
    if args.grading is not None:
        options["grading"] = _grading(args)
    if args.resume is not None:
        options = _resumed_options(args, options)
        out = args.resume
    else:
        out = args.out or f"results/{args.case}"
    case = make_case(args.case, options["mesh_size"], options["dt"], options["end_time"],
                     options["set"], options.get("substep"), options.get("damage_increment"),
                     options.get("refine", 0), options.get("history_energy"),
                     options.get("grading"))
    wall = 300.0 if args.checkpoint_wall is None else args.checkpoint_wall
    try:
        summary = run_case(case, out, overwrite=args.overwrite, resume=args.resume is not None,
                           progress=False if args.no_progress else None,
                           checkpoint_every=args.checkpoint_every, checkpoint_wall=wall,
                           options=options)
    except RunInterrupted as stop:
        print(f"ngcryo: {stop.signal_name}: stopped at t = {stop.time:.6g} s (step "
              f"{stop.step}); checkpoint in {str(stop.checkpoint)!r}, outputs so far in "
              f"{str(stop.out)!r}.\nngcryo: resume with: ngcryo run {args.case} --resume "
              f"{shlex.quote(str(out))}", file=sys.stderr)
        return stop.exit_status
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    crack = summary.get("crack_energy") or {}
    print(f"{args.case}: {summary['status']} at t = {summary['time']:.6g} s in "
          f"{summary['steps']} steps ({summary.get('substeps', 0)} substeps), "
          f"{summary['wall_time']:.1f} s")
    if summary.get("d_max") is not None:
        gamma = f", crack energy {crack['end']:.4g} J/m" if crack.get("end") is not None else ""
        print(f"max d {summary['d_max']:.6g}{gamma} (their discretization error: ngcryo "
              f"converge {args.case}, docs/accuracy.md)")
    print(f"wrote {out}/: profiles.csv/.png, contours.png, series.csv/.png, vtk/, "
          "summary.json, checkpoint/")
    return 0


def _study(args) -> int:
    """``ngcryo study FILE``: 0 when every run is ok, 1 when some failed (recorded)."""
    from .study import Study

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers {args.workers}: must be >= 1")
    study = Study.from_toml(args.file)
    try:
        report = study.run(args.out, workers=args.workers, scheduler=args.scheduler)
    except KeyboardInterrupt:
        print("ngcryo study: interrupted; every finished run is in the table, run the same "
              "command again to continue", file=sys.stderr)
        return 130
    print(report)
    return 1 if report.failed else 0


if __name__ == "__main__":
    sys.exit(main())
