"""Run a representative case end to end and write the paper's kinds of output.

Outputs in the case folder: line profiles at the paper's instants (``profiles.csv``,
``profiles.png``), contour plots at the end (``contours.png``) and at each output instant
(``evolution/contours_tau<tau>.png``, the paper's appendix panels), a ParaView series of all
fields at the output instants (``vtk/``; a scene file's ``vtk_times``), for Case III the
probe history (``probe.csv``), a scene file's named lines and probes
(``lines/<name>.csv`` and ``.png``, ``probes/<name>.csv``), the integral quantities of
every accepted step (``series.csv``, ``series.png``:
:class:`ngcryo.output.SeriesRecorder`), ``summary.json`` (extremes, the
series' end values and peaks, cost, ``status``), and the restart state (``checkpoint/``,
format in :mod:`ngcryo.checkpoint`). The run is one :class:`ngcryo.pipeline.RunLoop` with
an output object for each of these (``Profiles``, ``Series``, ``VTK``, ``Contours``,
``Probe``, the progress bar, ``Checkpoints``).

No run lost (docs/stability.md, "No run lost"):

* every file appears complete or not at all (``ngcryo.io.atomic_path``;
  VTK files are renamed into place from ``vtk/.partial/``);
* checkpoints are written at *restart points*: every output instant and every
  ``checkpoint_every`` (default ``RESTART_EVERY``) steps, counted from the start. At each
  restart point every block drops its kept factorization (``Simulation.refresh_tangents``)
  whether or not a checkpoint is written there, so that a run resumed from it repeats the
  uninterrupted run's steps, substeps and fields to round-off. A checkpoint is written at
  every output instant, at every restart point with ``checkpoint_every``, at the first
  restart point after ``checkpoint_wall`` seconds of wall time, at an interruption (there
  the resumed run agrees to the solver tolerance only) and at the end. It holds the
  simulation state and the recorders (profiles, probe, series rows, the list of VTK
  files, wall time), so ``resume=True`` continues a killed run and writes the same final
  files;
* SIGINT / SIGTERM (while ``run_case`` runs in the main thread) finish the current step,
  write a checkpoint and the outputs so far, and raise :class:`RunInterrupted` (the CLI
  exits with 128 + the signal number: 130, 143). A second signal aborts at once (the last
  checkpoint stays valid);
* a run that cannot go on (:class:`~ngcryo.errors.SimulationError`, e.g. the step cut
  below its minimum) writes its outputs up to the last accepted step, a checkpoint and
  ``summary.json`` with ``status = "failed: <diagnostic>"``, then re-raises (CLI exit 1);
* an existing non-empty folder is refused unless ``overwrite`` (the earlier run's files are
  removed first, so two runs never mix; other files are left alone) or ``resume``.
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
import signal
import sys
import time
import warnings
from pathlib import Path

from . import checkpoint
from . import pipeline as pl
from .cases import REGISTRY, Case, with_time_resolution
from .simulation import Simulation
from .io import TEMP_GLOB

__all__ = [
    "CHECKPOINT_FOLDER",
    "RUN_FILES",
    "RUN_FOLDERS",
    "BUILDER_ONLY",
    "RunInterrupted",
    "make_case",
    "run_case",
    "warn_without_pardiso",
]

log = logging.getLogger("ngcryo")

#: files written by :func:`run_case` (removed by ``overwrite``)
RUN_FILES = ("profiles.csv", "profiles.png", "contours.png", "probe.csv", "series.csv",
             "series.png", "summary.json")
#: folders written by :func:`run_case` (removed by ``overwrite``)
RUN_FOLDERS = ("vtk", "checkpoint", "evolution", "lines", "probes")
CHECKPOINT_FOLDER = "checkpoint"
#: default wall-time interval between checkpoints [s]
CHECKPOINT_WALL = 300.0
#: steps between restart points when ``checkpoint_every`` is not given
RESTART_EVERY = 10


class RunInterrupted(RuntimeError):
    """A run stopped by SIGINT or SIGTERM after writing a checkpoint and its outputs.

    Attributes:
        signum: the signal number; ``exit_status`` = 128 + signum (130 SIGINT, 143 SIGTERM).
        out: the output folder; ``checkpoint`` the checkpoint folder in it.
        time, step: simulated time [s] and step count at the checkpoint.
    """

    def __init__(self, signum: int, out: Path, sim_time: float, step: int):
        self.signum = int(signum)
        self.signal_name = signal.Signals(signum).name
        self.exit_status = 128 + self.signum
        self.out = Path(out)
        self.checkpoint = self.out / CHECKPOINT_FOLDER
        self.time, self.step = float(sim_time), int(step)
        super().__init__(
            f"interrupted by {self.signal_name} at t = {self.time:.6g} s (step {self.step}); "
            f"checkpoint and outputs so far written to {str(self.out)!r}; resume with "
            f"run_case(case, {str(self.out)!r}, resume=True)")


#: builder options of a case that its shipped scene file cannot express: these cases are
#: built by their builder in ``ngcryo.cases`` (case1/case2's boundary_temperature, a number
#: or a callable of time; case3's freeze-thaw period and T_m, which set the protocol's
#: tables, in the file for P = 8.55 s and T_m = 273 K)
BUILDER_ONLY = {"case1": ("boundary_temperature",), "case2": ("boundary_temperature",),
                "case3": ("period", "T_m")}


def make_case(name: str, mesh_size=None, dt=None, end_time=None, overrides=None,
              substep=None, damage_increment=None, refine: int = 0,
              history_energy: str | None = None, grading: float | None = None,
              quarter: bool | None = None, front_increment=None) -> Case:
    """Build ``case1`` ... ``case4`` from its shipped scene file (``ngcryo/scenes/<name>.toml``,
    :func:`ngcryo.scene_file.load_scene`) with optional size, step, end time, parameters and
    time resolution (``substep``, ``damage_increment``, ``front_increment``:
    :func:`ngcryo.cases.with_time_resolution`). The Case is the one of its builder
    (:func:`ngcryo.cases.case1` ...) with the same options (``tests/test_scene_file.py``).

    ``mesh_size``: the builder's size, ``geometry.n`` (case1/case2: cells per side of the
    whole square) or ``geometry.maxh`` [m] (case3/case4). ``overrides``: material
    parameters (``--set``); the builder options the file cannot express
    (:data:`BUILDER_ONLY`, e.g. case3's ``period``) are passed to the builder, which then
    makes the case, as does a registered case without a shipped file.
    ``refine = K`` splits every cell K times (h / 2^K, grading kept: ``geometry.refine``)
    and halves the step controls K times with it: the largest (T, phi) substep and the
    damage and front increments per mechanics/damage step (the given ones, or the case's
    defaults), so that space and time are refined together (``ngcryo converge``). ``grading``: case1/case2's cells
    graded towards the edges (``geometry.grading``, ``ngcryo.geometry.edge_grading``; None
    keeps the file's). ``history_energy``: ``Scene.history_energy`` (None keeps the
    default, ``"pressure"``; ``"displacement"`` is the pointwise evaluation).
    ``quarter``: True runs case1, case2 or case3 on its symmetric quarter, False on the
    whole sample (the file's ``[whole]`` tables); None keeps the file's (the quarter)."""
    if name not in REGISTRY:
        raise ValueError(f"case {name!r}: allowed {sorted(REGISTRY)}")
    spec = REGISTRY[name]
    if not isinstance(refine, int) or isinstance(refine, bool) or not 0 <= refine <= 6:
        raise ValueError(f"refine = {refine!r}: must be an int in [0, 6] (cells split "
                         "2^refine times per direction)")
    if grading is not None and not spec.accepts("grading"):
        graded = [n for n, sp in REGISTRY.items() if sp.accepts("grading")]
        raise ValueError(f"grading = {grading!r}: only {' and '.join(graded)} have a "
                         f"graded mesh, not {name}")
    if quarter is not None and not spec.accepts("quarter"):
        if quarter:
            symmetric = [n for n, sp in REGISTRY.items() if sp.accepts("quarter")]
            raise ValueError(f"quarter = {quarter!r}: only {', '.join(symmetric)} have a "
                             f"symmetric quarter, not {name}")
        quarter = None  # the whole sample is the only one
    options = dict(mesh_size=mesh_size, dt=dt, end_time=end_time, overrides=overrides,
                   refine=refine or None, grading=grading, quarter=quarter)
    from .scene_file import material_parameters, shipped_scenes

    path = shipped_scenes().get(name)
    builder_only = set(overrides or {}) - set(material_parameters())
    if path is None or builder_only or set(overrides or {}) & set(BUILDER_ONLY.get(name, ())):
        case = _build_from_registry(name, **options)
        if history_energy is not None:
            case.scene = dataclasses.replace(case.scene, history_energy=history_energy)
            case.scene.validate()
    else:
        from .scene_file import load_scene

        case = load_scene(path, history_energy=history_energy, **options)
    case = with_time_resolution(case, substep, damage_increment, front_increment)
    if refine:
        scale = 0.5 ** refine
        scene = case.scene
        targets = scene.time_step.target_change
        with_time_resolution(case, substep=scene.substep * scale,
                             damage_increment=targets["d"] * scale,
                             front_increment=targets["phi"] * scale if "phi" in targets
                             else None)
    return case


def _build_from_registry(name: str, mesh_size=None, dt=None, end_time=None, overrides=None,
                         refine: int = 0, grading=None, quarter=None) -> Case:
    """The case of its builder (``REGISTRY[name].build``) with :func:`make_case`'s mesh,
    time and builder options (checked there), before the time resolution."""
    spec = REGISTRY[name]
    kw = dict(overrides or {})
    if refine:
        kw["refine"] = refine
    if grading is not None:
        kw["grading"] = grading
    if quarter is not None:
        kw["quarter"] = bool(quarter)
    if mesh_size is not None:
        kw[spec.size_parameter] = mesh_size
    if dt is not None:
        kw["dt"] = dt
    if end_time is not None:
        kw["end_time"] = end_time
    return spec.build(**kw)


#: version of the ``provenance`` entry of summary.json
PROVENANCE_SCHEMA = 1


def provenance(sim, options: dict | None = None) -> dict:
    """Every input that decided a run, for its summary.json: the run options (case, mesh
    size, dt, end time, ``--set`` values, ...), the resolved scene (material, solver,
    staggered and step-control options, mesh size: ``ngcryo.checkpoint.fingerprint``), the
    versions of ngcryo, NGSolve and numpy, and the git commit of the source tree when it
    is a git checkout."""
    import subprocess

    commit = None
    here = Path(__file__).resolve().parent
    try:
        done = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"],
                              capture_output=True, text=True, timeout=5)
        if done.returncode == 0:
            commit = done.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        pass
    return {"schema": PROVENANCE_SCHEMA, "options": dict(options or {}),
            "scene": checkpoint.fingerprint(sim), "versions": checkpoint.versions(),
            "git_commit": commit}


_PARDISO_CHECKED = False


def warn_without_pardiso() -> bool:
    """Warn once per process (logger ``ngcryo``) when NGSolve cannot load MKL's pardiso:
    the blocks then factorize with umfpack and sparsecholesky, which give the same results
    more slowly (``pip install 'ngcryo[mkl]'``; the measured ratio is in the README).
    Returns whether pardiso is available."""
    global _PARDISO_CHECKED
    from .solvers.block import available_inverse

    ok = available_inverse(False) == "pardiso"
    if not ok and not _PARDISO_CHECKED:
        log.warning("MKL's pardiso is not available: the direct solves use umfpack and "
                    "sparsecholesky (same results, slower); install it with pip install "
                    "'ngcryo[mkl]'")
    _PARDISO_CHECKED = True
    return ok


# -- helpers ---------------------------------------------------------------------------------
def _remove_temp_files(out: Path) -> None:
    """Hidden temporary files a killed writer left (never a complete output)."""
    for tmp in list(out.rglob(TEMP_GLOB)):
        if tmp.is_file():
            tmp.unlink()


def _clear_run(out: Path) -> None:
    """Remove an earlier run's outputs (only the names run_case writes)."""
    for name in RUN_FILES:
        (out / name).unlink(missing_ok=True)
    for name in RUN_FOLDERS:
        if (out / name).is_dir():
            shutil.rmtree(out / name)
    _remove_temp_files(out)


class _Signals:
    """SIGINT/SIGTERM set ``signum``; the run stops after the current step. A second signal
    gets the previous handler (Ctrl-C: KeyboardInterrupt at once)."""

    def __init__(self, enabled: bool, notify):
        self.signum = None
        self._old = {}
        self._notify = notify
        import threading

        if enabled and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)

    def _handle(self, signum, frame):
        if self.signum is None:
            self.signum = signum
            signal.signal(signum, self._old.get(signum, signal.SIG_DFL))
            self._notify(f"ngcryo: {signal.Signals(signum).name} received: finishing the "
                         "current step, then checkpoint, outputs and exit (send it again to "
                         "abort at once)")

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


class _Progress(pl.Output):
    """tqdm bar of simulated time / end time; postfix: step size, step, Newton iterations
    and staggered passes of the last step, retries so far. Refreshed at most every second
    on a terminal and every 30 s otherwise (log files stay readable)."""

    def __init__(self, enabled, name: str, end_time: float, start: float):
        if enabled is None:  # auto: a terminal or a Jupyter kernel
            enabled = sys.stderr.isatty() or "ipykernel" in sys.modules
        self.bar = None
        self.retries = 0
        if not enabled:
            return
        with warnings.catch_warnings():  # tqdm.auto warns when ipywidgets is missing
            warnings.simplefilter("ignore")
            from tqdm.auto import tqdm

            self.bar = tqdm(total=end_time, initial=start, desc=name, file=sys.stderr,
                            mininterval=1.0 if sys.stderr.isatty() else 30.0,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| t = {n:.4g}/"
                                       "{total:.4g} s [{elapsed}<{remaining}{postfix}]")

    def step(self, loop, info) -> None:
        self.update(info)

    def close(self, loop=None) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def update(self, info) -> None:
        self.retries += info.retries
        if self.bar is None:
            return
        newton = sum(int(v) for v in info.report.newton_iterations.values())
        self.bar.set_postfix_str(f"dt {info.dt:.3g} s, step {info.step}, Newton {newton}, "
                                 f"passes {info.report.passes}, retries {self.retries}",
                                 refresh=False)
        self.bar.update(info.time - self.bar.n)

    def write(self, message: str) -> None:
        if self.bar is not None:
            self.bar.write(message, file=sys.stderr)
        else:
            print(message, file=sys.stderr, flush=True)


# -- the run ---------------------------------------------------------------------------------
def run_case(case: Case, out: str | Path, overwrite: bool = False, progress: bool | None = None,
             resume: bool = False, checkpoint_every: int | None = None,
             checkpoint_wall: float | None = CHECKPOINT_WALL, options: dict | None = None,
             handle_signals: bool = True) -> dict:
    """Run ``case`` and write its outputs to ``out``; returns the summary.

    Parameters
    ----------
    case : Case
    out : path-like
        Output folder; an existing non-empty one is refused unless ``overwrite`` or
        ``resume``.
    overwrite : bool
        Remove an earlier run's outputs in ``out`` first (other files are kept).
    progress : bool or None
        Progress bar on stderr; None (default): only on a terminal or in Jupyter.
    resume : bool
        Continue from ``out/checkpoint`` (ValueError if there is none, or if it is from
        another scene: see :func:`ngcryo.checkpoint.fingerprint`). A complete run only
        rewrites its outputs.
    checkpoint_every : int, optional
        Restart points every so many steps (default ``RESTART_EVERY``), and a checkpoint at
        each (besides every output instant, at an interruption and at the end).
    checkpoint_wall : float or None
        Wall time [s] after which the next restart point writes a checkpoint; None or 0:
        no time-based checkpoints.
    options : dict, optional
        How the case was made (e.g. the CLI's case name, mesh size, dt, end time, --set);
        stored in the checkpoint's metadata (``extra.run``) for ``ngcryo run --resume``.
    handle_signals : bool
        Catch SIGINT/SIGTERM (main thread only) as described in the module notes.

    Raises
    ------
    RunInterrupted
        After SIGINT/SIGTERM, with the checkpoint and the outputs so far written.
    """
    from . import output

    out = Path(out)
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other")
    if checkpoint_every is not None and (isinstance(checkpoint_every, bool) or not isinstance(
            checkpoint_every, int) or checkpoint_every < 1):
        raise ValueError(f"checkpoint_every = {checkpoint_every!r}: must be an int >= 1 or None")
    if checkpoint_wall is not None and not checkpoint_wall >= 0:
        raise ValueError(f"checkpoint_wall = {checkpoint_wall!r}: must be >= 0 or None")
    ck_dir = out / CHECKPOINT_FOLDER
    from .parallel import barrier, collective, is_root, rank_folder
    if resume:  # (MPI: each rank its own checkpoint/rank<r>; refused on all if on any)
        collective(case.scene.mesh,
                   lambda: checkpoint.read_metadata(rank_folder(case.scene.mesh, ck_dir),
                                                   case.scene.mesh))
    elif out.exists() and any(out.iterdir()) and not overwrite:
        raise ValueError(f"output folder {str(out)!r} exists and is not empty: pass "
                         "overwrite=True (--overwrite), resume=True (--resume) or choose "
                         "another folder")
    t0 = time.perf_counter()
    sim = Simulation(case.scene)  # validates the scene before anything is written
    warn_without_pardiso()
    bar = _Progress(False, case.name, case.scene.end_time, 0.0)  # messages until the bar
    signals = _Signals(handle_signals, lambda message: bar.write(message))
    try:
        ck = None
        if resume:
            ck = checkpoint.load(sim, rank_folder(sim.mesh, ck_dir))  # ValueError before writes
            run_options = ck.extra.get("run", options or {})
        else:
            run_options = options or {}
            if overwrite and out.exists() and is_root(sim.mesh):
                _clear_run(out)
        if is_root(sim.mesh):  # MPI: rank 0 owns the folder; the others wait for it
            out.mkdir(parents=True, exist_ok=True)
            _remove_temp_files(out)
        barrier(sim.mesh)
        bar = _Progress(progress, case.name, case.scene.end_time,
                        sim.t if resume else 0.0)
        series = pl.Series(out / "series.csv", plot=out / "series.png",
                           title=f"{case.name}: integral quantities", t_ref=case.t_R)
        outputs = [pl.Profiles(case.line[0], case.line[1], case.instants, out, t_ref=case.t_R),
                   series, pl.VTK(out / "vtk", times=case.extra.get("vtk_times"))]
        outputs.append(pl.Contours(out, case.name, case.t_R,  # 3D: of slice planes
                                   slices=case.extra.get("slices")))
        if case.probe is not None:
            outputs.append(pl.Probe(case.probe, out / "probe.csv", header=(
                f"{case.name}: psi_el [J/m^3] and phi at X = {case.probe} m")))
        outputs += pl.named_outputs(case, out)  # a scene file's [outputs.lines], .probes
        if log.isEnabledFor(logging.DEBUG):
            outputs.append(pl.StepLog(case.name))
        outputs += [bar, pl.Checkpoints(ck_dir, every=checkpoint_every or RESTART_EVERY,
                                        write_every=bool(checkpoint_every),
                                        wall=checkpoint_wall,
                                        extra={"case": case.name, "run": run_options})]
        loop = pl.RunLoop(sim, outputs, instants=case.instants,
                          should_stop=lambda: signals.signum is not None)
        loop.t0 = t0
        loop.run(ck)
        complete, failure = loop.complete, loop.failure
        data = output.summary(sim, loop.wall, series=series.recorder)
        data["case"] = case.name
        data["provenance"] = provenance(sim, run_options)
        data["status"] = ("complete" if complete else "interrupted" if failure is None
                          else f"failed: {failure}")
        if is_root(sim.mesh):
            output.write_summary(out / "summary.json", data)
    finally:
        signals.restore()
    if failure is not None:
        raise failure
    if not complete:
        raise RunInterrupted(signals.signum, out, sim.t, sim.step_count)
    return data
