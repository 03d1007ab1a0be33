"""Command line: ``ngcryo run CASE``, ``converge CASE``, ``validate NAME``, ``study FILE``,
``list``, ``--version``.

Exit status 2 with a one-line message for bad input (argparse and ValueError), 1 for a run
that stopped (SimulationError), 128 + the signal number for a run stopped by SIGINT (130) or
SIGTERM (143) after writing its checkpoint -- the message says how to resume it. Messages
go through the ``ngcryo`` logger to stderr (``-q``: warnings only, ``-v``: every step);
stdout carries the result only: the short report, or the JSON summary with ``--json``.

Under ``mpirun -n N`` (N > 1, mpi4py installed: :func:`ngcryo.parallel.world`) ``run``
distributes the case's mesh over the ranks (:func:`ngcryo.parallel.distribute_case`);
every rank parses and checks the same input and returns the same exit status, and only
rank 0 prints (messages, errors, the report). ``converge``, ``validate`` and ``study``
refuse to run under MPI (exit 2).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import shlex
import sys
from pathlib import Path

__all__ = ["main"]

log = logging.getLogger("ngcryo")
#: ``run``'s time-resolution options, the same for a case and a scene file (``make_case``,
#: ``load_scene``); recorded in the checkpoint only when given
STEP_CONTROLS = ("substep", "damage_increment", "front_increment")

DESCRIPTION = ("Coupled freezing, finite-deformation mechanics and phase-field damage for "
               "cryopreservation: the representative cases, validations, convergence "
               "estimates and parameter studies of Saeedi, Devireddy & Kothari (2026).")

EPILOG = """examples:
  ngcryo run case1                          Case I at its defaults into results/case1
  ngcryo run case1 --json | jq .d_max       the summary as JSON on stdout
  ngcryo run case2 --mesh-size 64 --set G_c=1.0 --out results/case2-fine
  ngcryo run case1 --resume results/case1   continue an interrupted run
  ngcryo converge case1 --levels 3          discretization error of max d
  ngcryo validate all                       the paper's validations at CI size
  ngcryo study ramp.toml --workers 2        a parameter study (docs/studies.md)
  ngcryo list --params                      every material parameter with unit and range
"""


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults shown where there is one to show (not for None, False or empty lists:
    their help says what they mean); the epilog's layout kept."""

    def _get_help_string(self, action):
        if action.default in (None, False, [], argparse.SUPPRESS) or "%(default)" in (
                action.help or ""):
            return action.help
        return super()._get_help_string(action)


def _parser() -> argparse.ArgumentParser:
    from . import __version__
    from .cases import DEFAULTS, REGISTRY
    from .case_runner import CHECKPOINT_WALL, RESTART_EVERY

    cases = list(REGISTRY)
    graded = "/".join(n for n, spec in REGISTRY.items() if spec.accepts("grading"))
    sizes = ", ".join(f"{n}: {'cells per side' if spec.integer_size else 'maxh [m]'} "
                      f"(default {spec.defaults()['mesh_size']:g})"
                      for n, spec in REGISTRY.items())
    p = argparse.ArgumentParser(prog="ngcryo", description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=_Formatter)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    verbosity = p.add_mutually_exclusive_group()
    verbosity.add_argument("-q", "--quiet", action="store_true",
                           help="warnings and errors only (no progress bar or messages)")
    verbosity.add_argument("-v", "--verbose", action="store_true",
                           help="also one line per accepted step")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND",
                           title="commands")

    def command(name, help):
        cmd = sub.add_parser(name, help=help, description=help[0].upper() + help[1:] + ".",
                             formatter_class=_Formatter)
        group = cmd.add_mutually_exclusive_group()  # also after the command: ngcryo run -q
        group.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                           help="warnings and errors only")
        group.add_argument("-v", "--verbose", action="store_true",
                           default=argparse.SUPPRESS, help="also one line per accepted step")
        return cmd

    ls = command("list", "list the cases and validations (--params: the material parameters)")
    ls.add_argument("--params", action="store_true",
                    help="every material parameter with its unit, the representative cases' "
                         "value and the allowed range")
    r = command("run", "run one of the paper's representative cases (paper section 5)")
    r.add_argument("case", type=_case_or_scene_file(cases), metavar="CASE",
                   help="the case (ngcryo list), a shipped scene (e.g. cryovial) or a scene "
                        "file ending in .toml (docs/scene-files.md)")
    r.add_argument("--out", default=None, help="output folder (default: results/CASE)")
    r.add_argument("--mesh-size", type=float, default=None,
                   help=f"mesh size; {sizes}")
    r.add_argument("--dt", type=float, default=None,
                   help="largest time step [s] (default: the case's)")
    r.add_argument("--end-time", type=float, default=None,
                   help="end time [s] (default: the case's)")
    r.add_argument("--substep", type=float, default=None, metavar="H",
                   help=f"largest (T, phi) substep [s] (default {DEFAULTS.substep:g}, at most "
                        "dt); smaller for a time-converged max d at fine meshes "
                        "(docs/cases.md); of a scene file, replaces its solver.substep")
    r.add_argument("--damage-increment", type=float, default=None, metavar="X",
                   help="wanted largest change of d per step (default "
                        f"{DEFAULTS.damage_increment:g}); of a scene file, replaces its "
                        "solver.damage_increment")
    r.add_argument("--front-increment", type=float, default=None, metavar="X",
                   help="wanted largest change of phi per mechanics/damage step, the "
                        f"control of the time error (default {DEFAULTS.front_increment:g}; "
                        "docs/accuracy.md); of a scene file, replaces its "
                        "solver.front_increment")
    r.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                   help="material parameter override, e.g. --set G_c=1.0 (repeatable; "
                        "ngcryo list --params)")
    r.add_argument("--refine", type=int, default=0, metavar="K",
                   help="split every cell K times (h / 2^K) and halve the substep cap and "
                        "the damage increment K times with it")
    r.add_argument("--grading", type=float, default=None, metavar="BETA",
                   help=f"{graded}: cells graded towards the edges (default 1.5; 0: uniform; see "
                        "ngcryo.geometry.edge_grading)")
    r.add_argument("--quarter", action=argparse.BooleanOptionalAction, default=None,
                   help="case1-case3: --quarter runs one symmetric quarter with symmetry "
                        "conditions on the cuts, --no-quarter the whole sample (default: the "
                        "case's: the quarter); the quarter gives the whole sample's answer at "
                        "a quarter of the cost; --mesh-size counts the whole square's cells "
                        "(even)")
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
                   help=f"restart points every N steps (default {RESTART_EVERY}), each with a "
                        "checkpoint (always: at each output instant, on SIGINT/SIGTERM, at "
                        "the end); a run resumed from a restart point repeats the "
                        "uninterrupted one")
    r.add_argument("--checkpoint-wall", type=float, default=CHECKPOINT_WALL, metavar="S",
                   help="checkpoint at the first restart point after S seconds of wall "
                        "time (0: never)")
    r.add_argument("--json", action="store_true",
                   help="print the run's summary.json to stdout instead of the short report "
                        "(e.g. for | jq)")
    r.add_argument("--no-progress", action="store_true",
                   help="no progress bar (default: a bar on a terminal only)")
    c = command("converge", "run a case at refine = 0 .. LEVELS-1 and estimate the "
                "discretization error of max d and Gamma (docs/accuracy.md)")
    c.add_argument("case", choices=cases, help="the case (ngcryo list)")
    c.add_argument("--levels", type=int, default=3, help="refinement levels")
    c.add_argument("--end-time", type=float, default=None,
                   help="end time [s] (default: the case's)")
    c.add_argument("--mesh-size", type=float, default=None,
                   help="level-0 mesh size (as for run)")
    c.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                   help="material parameter override (repeatable)")
    c.add_argument("--grading", type=float, default=None, metavar="BETA",
                   help=f"{graded}: cells graded towards the edges (as for run)")
    c.add_argument("--quarter", action=argparse.BooleanOptionalAction, default=None,
                   help="case1-case3: the symmetric quarter or the whole sample (as for run)")
    c.add_argument("--history-energy", choices=("pressure", "displacement"), default=None,
                   help="psi_0 evaluation (as for run; default pressure)")
    c.add_argument("--out", default=None, help="folder (default: results/CASE-converge)")
    c.add_argument("--resume", action="store_true",
                   help="keep the levels already complete in --out; resume a killed one")
    v = command("validate", "run one of the paper's validations (paper section 4)")
    v.add_argument("name", choices=["stefan", "uniaxial", "sent", "all"],
                   help="the validation, or all three")
    v.add_argument("--full", action="store_true", help="full size (see docs/validation.md)")
    v.add_argument("--out", default="results/validation", help="output folder")
    v.add_argument("--json", action="store_true",
                   help="print the summaries as one JSON object on stdout")
    st = command("study", "run a parameter study from a TOML file (docs/studies.md)")
    st.add_argument("file", help="study file (TOML: case, [fixed], [axes], [metrics], [search])")
    st.add_argument("--out", default=None, help="results folder (default: results/NAME)")
    st.add_argument("--workers", type=int, default=None,
                    help="local processes (default: the usable cores)")
    st.add_argument("--scheduler", default=None, metavar="ADDR",
                    help="run on the Dask cluster at ADDR (tcp://host:8786), or 'local' for a "
                         "Dask LocalCluster; needs ngcryo[study]")
    return p


_HANDLER = None
#: MPI.COMM_WORLD under mpirun with more than one rank, else None (set by :func:`main`)
_WORLD = None


def _root() -> bool:
    """Whether this process prints: always in serial, rank 0 under MPI."""
    return _WORLD is None or _WORLD.rank == 0


def _error(message: str) -> None:
    """``message`` on stderr (rank 0 only under MPI)."""
    if _root():
        print(message, file=sys.stderr)


def _configure_logging(args) -> None:
    """The ``ngcryo`` logger to stderr: INFO by default, WARNING with -q, DEBUG with -v;
    under MPI silent on every rank but 0."""
    global _HANDLER
    level = (logging.WARNING if getattr(args, "quiet", False) else
             logging.DEBUG if getattr(args, "verbose", False) else logging.INFO)
    if not _root():
        level = logging.CRITICAL + 1
    if _HANDLER is not None:
        log.removeHandler(_HANDLER)
    _HANDLER = logging.StreamHandler(sys.stderr)
    _HANDLER.setFormatter(logging.Formatter("ngcryo: %(message)s"))
    log.addHandler(_HANDLER)
    log.setLevel(level)


def main(argv=None) -> int:
    global _WORLD
    from .parallel import world

    _WORLD = world()
    if _root():
        args = _parser().parse_args(argv)
    else:  # the same parse, its usage, error or --help on rank 0 only
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()), \
                contextlib.redirect_stderr(io.StringIO()):
            args = _parser().parse_args(argv)
    _configure_logging(args)
    from .errors import SimulationError
    from .validation.runner import VALIDATIONS, run_validation

    if args.command == "list":
        return _list(args, VALIDATIONS) if _root() else 0
    try:
        if _WORLD is not None and args.command != "run":
            raise ValueError(f"ngcryo {args.command}: not parallel; run it without mpirun "
                             "(under mpirun only ngcryo run distributes its mesh)")
        if args.command == "run":
            return _run(args)
        if args.command == "study":
            return _study(args)
        if args.command == "converge":
            return _converge(args)
        names = list(VALIDATIONS) if args.name == "all" else [args.name]
        summaries = {}
        for name in names:
            summaries[name] = run_validation(name, args.out, args.full)
            log.info("wrote %s/%s.csv, .png, .json", args.out, name)
            if not args.json:
                print(f"{name}: {json.dumps(summaries[name], indent=2)}")
        if args.json:
            print(json.dumps(summaries, indent=2))
    except ValueError as err:  # bad input: one line naming the parameter, exit status 2
        _error("ngcryo: error: " + " ".join(str(err).split()))
        return 2
    except SimulationError as err:
        _error(f"ngcryo: the run stopped: {err}")
        return 1
    return 0


def _list(args, validations) -> int:
    """``ngcryo list [--params]``."""
    from .cases import REGISTRY

    if args.params:
        from .parameters import parameter_table

        rows = parameter_table()
        print(f"{'parameter':12s} {'unit':14s} {'value':>12s}  {'allowed':22s} description")
        for r in rows:
            value = r["value"] if isinstance(r["value"], str) else f"{r['value']:.6g}"
            print(f"{r['name']:12s} {r['unit']:14s} {value:>12s}  {r['allowed']:22s} "
                  f"{r['description']}")
        return 0
    print("cases:")
    for name, spec in REGISTRY.items():
        print(f"  {name:10s} {spec.description}")
    print("validations:", ", ".join(validations))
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
    folder = Path(args.resume) / CHECKPOINT_FOLDER
    if _WORLD is not None:  # MPI: per-rank checkpoints; all read rank 0's options
        folder = folder / "rank000"
    meta = checkpoint.read_metadata(folder)
    stored = dict(meta.get("extra", {}).get("run") or {})
    if stored.get("case") != args.case:
        raise ValueError(f"--resume {args.resume!r}: the checkpoint is of "
                         f"{stored.get('case')!r}, not {args.case!r}")
    for key, flag in (("mesh_size", "--mesh-size"), ("dt", "--dt"), ("end_time", "--end-time"),
                      ("substep", "--substep"), ("damage_increment", "--damage-increment"),
                      ("front_increment", "--front-increment"), ("refine", "--refine"),
                      ("history_energy", "--history-energy"), ("grading", "--grading"), ("quarter", "--quarter"), ("set", "--set")):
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
    """``--mesh-size``: cells per side (int) or maxh [m], as the case counts it; or None."""
    from .cases import REGISTRY

    size = args.mesh_size
    if size is None:
        return None
    if REGISTRY[args.case].integer_size:
        if not (math.isfinite(size) and size >= 1 and size == int(size)):
            raise ValueError(f"--mesh-size {size!r}: {args.case} needs a whole number of "
                             "cells per side >= 1")
        return int(size)
    if not (math.isfinite(size) and size > 0):
        raise ValueError(f"--mesh-size {size!r}: {args.case} needs the element size maxh "
                         "[m], a finite number > 0")
    return size


def _grading(args):
    """``--grading``: for the cases with a graded mesh only, a number in [0, 5]."""
    from .cases import REGISTRY

    if args.grading is None:
        return None
    if not REGISTRY[args.case].accepts("grading"):
        graded = [n for n, spec in REGISTRY.items() if spec.accepts("grading")]
        raise ValueError(f"--grading {args.grading!r}: only {' and '.join(graded)} have a "
                         f"graded mesh, not {args.case}")
    if not (math.isfinite(args.grading) and 0 <= args.grading <= 5):
        raise ValueError(f"--grading {args.grading!r}: must be a number in [0, 5] (0: uniform)")
    return float(args.grading)


def _converge(args) -> int:
    """``ngcryo converge CASE``: the table on stdout, convergence.json in --out."""
    from .convergence import converge, format_table

    result = converge(args.case, args.levels, args.end_time, args.out, _mesh_size(args),
                      _overrides(args.set), progress=False, resume=args.resume,
                      history_energy=args.history_energy, grading=_grading(args),
                      quarter=args.quarter)
    print(format_table(result))
    return 0


def _case_or_scene_file(cases):
    """argparse type of ``run``'s CASE: a registered case, a path ending in .toml, or the
    name of a scene file shipped with ngcryo (``ngcryo/scenes/``: its path)."""
    from .scene_file import shipped_scenes

    shipped = {n: str(p) for n, p in shipped_scenes().items() if n not in cases}

    def check(value: str) -> str:
        if value in cases or value.endswith(".toml"):
            return value
        if value in shipped:
            return shipped[value]
        raise argparse.ArgumentTypeError(
            f"invalid choice: {value!r} (choose from {', '.join(map(repr, cases))}, a "
            f"shipped scene {', '.join(map(repr, shipped))} or a scene file ending in .toml)")
    return check


def _refuse_case_options(args) -> None:
    """Options of the registered cases that a scene file sets itself."""
    for key, flag in (("mesh_size", "--mesh-size"), ("grading", "--grading"),
                      ("history_energy", "--history-energy")):
        if getattr(args, key) is not None:
            raise ValueError(f"{flag}: not for a scene file ({args.case}); set it in the file "
                             "(docs/scene-files.md)")
    if args.refine:
        raise ValueError(f"--refine: not for a scene file ({args.case}); set geometry.refine "
                         "in the file")
    if args.quarter is not None:
        raise ValueError(f"--{'' if args.quarter else 'no-'}quarter: not for a scene file "
                         f"({args.case}); set geometry.quarter in the file")


def _run(args) -> int:
    from .case_runner import RunInterrupted, make_case, run_case

    overrides = _overrides(args.set)
    scene_file = args.case.endswith(".toml")
    if scene_file:
        _refuse_case_options(args)
    size = _mesh_size(args)
    if args.checkpoint_every is not None and args.checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every {args.checkpoint_every}: must be >= 1")
    if args.checkpoint_wall is not None and not args.checkpoint_wall >= 0:
        raise ValueError(f"--checkpoint-wall {args.checkpoint_wall!r}: must be >= 0 seconds "
                         "(0: no time-based checkpoints)")
    options = {"case": args.case, "mesh_size": size, "dt": args.dt, "end_time": args.end_time,
               "set": overrides}
    for key in STEP_CONTROLS:  # only when given: older checkpoints agree
        if getattr(args, key) is not None:
            options[key] = getattr(args, key)
    if args.refine:
        options["refine"] = args.refine
    if args.history_energy is not None:
        options["history_energy"] = args.history_energy
    if args.grading is not None:
        options["grading"] = _grading(args)
    if args.quarter is not None:
        options["quarter"] = args.quarter
    if args.resume is not None:
        options = _resumed_options(args, options)
        out = args.resume
    else:
        out = args.out or f"results/{Path(args.case).stem if scene_file else args.case}"
    steps = {key: options.get(key) for key in STEP_CONTROLS}  # the given or stored ones
    if scene_file:
        from .scene_file import load_scene

        case = load_scene(args.case, end_time=options["end_time"], dt=options["dt"],
                          overrides=options["set"], **steps)
    else:
        case = make_case(args.case, options["mesh_size"], options["dt"], options["end_time"],
                         options["set"], refine=options.get("refine", 0),
                         history_energy=options.get("history_energy"),
                         grading=options.get("grading"), quarter=options.get("quarter"),
                         **steps)
    if _WORLD is not None:  # the scene was checked on the whole mesh by every rank
        from .parallel import distribute_case

        case = distribute_case(case, _WORLD)
    wall = args.checkpoint_wall
    quiet = args.no_progress or args.quiet or not _root()
    try:
        summary = run_case(case, out, overwrite=args.overwrite, resume=args.resume is not None,
                           progress=False if quiet else None,
                           checkpoint_every=args.checkpoint_every, checkpoint_wall=wall,
                           options=options)
    except RunInterrupted as stop:
        _error(f"ngcryo: {stop.signal_name}: stopped at t = {stop.time:.6g} s (step "
              f"{stop.step}); checkpoint in {str(stop.checkpoint)!r}, outputs so far in "
              f"{str(stop.out)!r}.\nngcryo: resume with: ngcryo run {args.case} --resume "
              f"{shlex.quote(str(out))}")
        return stop.exit_status
    if not _root():
        return 0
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
    log.info("wrote %s/: profiles.csv/.png, contours.png, series.csv/.png, vtk/, "
             "summary.json, checkpoint/", out)
    return 0


def _study(args) -> int:
    """``ngcryo study FILE``: 0 when every run is ok, 1 when some failed (recorded)."""
    from .study import Study

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers {args.workers}: must be >= 1")
    study = Study.from_toml(args.file)
    try:
        report = study.run(args.out, workers=args.workers, scheduler=args.scheduler,
                           progress=not args.quiet)
    except KeyboardInterrupt:
        print("ngcryo study: interrupted; every finished run is in the table, run the same "
              "command again to continue", file=sys.stderr)
        return 130
    print(report)
    return 1 if report.failed else 0


if __name__ == "__main__":
    sys.exit(main())
