"""Parameter studies: a base case, fixed options and axes of values -> one results table.

A :class:`Study` is a representative case (``case1`` ... ``case4``, :mod:`ngcryo.cases`),
options that are the same for every run (``fixed``) and axes (``axes``, parameter -> list of
values); the runs are the grid (Cartesian product) of the axes. Parameters are the run
options of :data:`RUN_PARAMETERS` (mesh size, dt, end time, constant boundary temperature or
a linear cooling ramp, the case itself -- e.g. ``case = ["case1", "case2"]`` is the
unconstrained/constrained axis) and every material parameter of
:mod:`ngcryo.parameters` (``G_c``, ``mu``, ``eps0``, ...). A study is read from TOML::

    name = "ramp"
    case = "case1"
    [fixed]
    mesh_size = 16
    end_time = 2.0
    [axes]
    cooling_rate = [20.0, 80.0]    # K/s, boundary 273 K -> 193 K
    G_c = [1.0, 1.5]
    [metrics]
    damage_threshold = 0.5         # damaged_fraction = area {d > 0.5} / area

The base may instead be a scene file (docs/scene-files.md): ``scene = "my_scene.toml"``
(relative to the study file) or a shipped scene's name (``scene = "cryovial"``). Each run
then loads it (:func:`ngcryo.scene_file.load_scene`) with its values of
:data:`SCENE_PARAMETERS` (``mesh_size`` replaces the file's ``geometry.n`` or
``geometry.maxh``) and of the material parameters; the run hash covers the content of the
scene file and of every file it reads.

Everything is validated before any run: an unknown key, a wrong type, an empty axis, a
nonexistent case or scene file, a parameter the scene cannot vary or a material value out
of range raises :class:`StudyError` (a ``ValueError``) naming the entry, its value and what
is allowed (for a scene base, before any mesh is built). Whatever only a case's scene can
check (e.g. ``dt`` larger than ``end_time`` in one grid point) fails that run alone,
recorded with the scene's message; a scene base's file checks it for every point first.

Results: ``OUT/results.csv``, one row per run: ``hash`` (of the resolved inputs, see
:func:`run_hash`), ``status`` (ok/failed), ``error``, the inputs, and the metrics
(:data:`METRIC_COLUMNS`). The table is append-only: each finished run is one line written
with one ``write`` and ``fsync``-ed, so a killed study loses no finished row (a line torn by
a kill during its own write is dropped on the next start and that run is redone); a change of
columns rewrites it atomically. Re-running a study skips every hash already ``ok`` (failed
runs are retried unless ``retry_failed=False``).

Execution: by default a local pool of processes (``concurrent.futures.ProcessPoolExecutor``,
spawned, one NGSolve/BLAS thread each); with ``scheduler="tcp://host:8786"`` (or
``client=`` a ``dask.distributed.Client``, or ``scheduler="local"`` for a
``LocalCluster``) the runs are Dask tasks on that cluster. See docs/studies.md.

A ``[search]`` table adds a bracketing search after the grid: the largest value of one axis
(e.g. ``cooling_rate``) whose run keeps a metric (e.g. ``d_max``) below a threshold,
assuming the metric grows with the axis; each round runs ``points`` values in parallel.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import hashlib
import itertools
import json
import logging
import math
import os
import re
import socket
import time
import tomllib
import uuid
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from . import __version__
from .io import atomic_path
from .io import table as _table

__all__ = [
    "MATERIAL_PARAMETERS",
    "METRIC_COLUMNS",
    "RUN_PARAMETERS",
    "Run",
    "Study",
    "StudyError",
    "StudyReport",
    "build_case",
    "column_types",
    "cooling_ramp",
    "execute_run",
    "latest_results",
    "load_results",
    "run_hash",
]

from .cases import DEFAULTS, REGISTRY

#: every registered case (ngcryo.cases.REGISTRY)
ALL_CASES = tuple(REGISTRY)
#: the cases whose mesh size is a number of cells per side (an int)
SQUARE_CASES = tuple(n for n, spec in REGISTRY.items() if spec.integer_size)


def _taking(option: str) -> tuple[str, ...]:
    """The cases whose builder takes ``option``."""
    return tuple(n for n, spec in REGISTRY.items() if spec.accepts(option))


#: run options a study may set or sweep: name -> (kind, cases it applies to, meaning)
RUN_PARAMETERS: dict[str, tuple[str, tuple[str, ...], str]] = {
    "case": ("case", ALL_CASES, "representative case; case1 vs case2 is the constraint axis"),
    "mesh_size": ("size", ALL_CASES, "cells per side (case1/2, int >= 2) or maxh [m] (case3/4)"),
    "dt": ("positive", ALL_CASES, "largest time step [s]"),
    "end_time": ("positive", ALL_CASES, "simulated end time [s]"),
    "substep": ("positive", ALL_CASES, "largest (T, phi) substep [s] (default 0.04)"),
    "damage_increment": ("fraction", ALL_CASES,
                         "wanted largest change of d per step (default 0.005)"),
    "front_increment": ("fraction", ALL_CASES,
                        "wanted largest change of phi per mechanics/damage step (default 0.2)"),
    "period": ("positive", _taking("period"), "freeze-thaw period [s] of case3"),
    "boundary_temperature": ("positive", _taking("boundary_temperature"),
                             "constant boundary temperature [K] (default 193 K)"),
    "cooling_rate": ("positive", _taking("boundary_temperature"),
                     "linear ramp of the boundary from T_warm to T_cold [K/s]"),
    "T_warm": ("positive", _taking("boundary_temperature"), "start of the ramp [K] (default T_m)"),
    "T_cold": ("positive", _taking("boundary_temperature"), "end of the ramp [K] (default 193 K)"),
    "hold_time": ("nonnegative", _taking("boundary_temperature"),
                  "time at T_warm before the ramp [s] (default 0)"),
    "grading": ("nonnegative", _taking("grading"),
                "cells graded towards the edges, beta of ngcryo.geometry.edge_grading"),
}

#: options of the [metrics] table: name -> (default, meaning)
METRIC_OPTIONS: dict[str, tuple[Any, str]] = {
    "damage_threshold": (0.5, "damaged_fraction is the area fraction where d > this, in (0, 1)"),
    "freeze_threshold": (0.5, "freeze_time is the first time the phi measure is <= this, in (0, 1)"),
    "freeze_measure": ("mean", ("phi measure for freeze_time: 'mean' (area mean), 'max' "
                                "(frozen through), 'min'")),
}

#: metric columns of the results table (NaN-free: a missing value is an empty cell)
METRIC_COLUMNS = (
    "d_max",             # max of d at the end (d never decreases) [-]
    "damaged_fraction",  # area fraction with d > damage_threshold at the end [-]
    "phi_min", "phi_mean",  # at the end; phi_mean is the area mean
    "T_min", "T_max",    # at the end [K]
    "P11_abs_max", "P22_abs_max", "P12_abs_max",  # peak over all steps of max |P_ij| [Pa]
    "psi_el_max",        # peak over all steps of the stored energy density [J/m^3]
    "freeze_time",       # first time the phi measure <= freeze_threshold (interpolated) [s]
    "sim_time", "steps", "retries", "newton_iterations", "wall_time",
)

#: columns after the metrics: where and how a run executed
RUN_INFO_COLUMNS = ("threads", "host", "ngcryo_version", "finished")

log = logging.getLogger("ngcryo")

SEARCH_OPTIONS = ("axis", "metric", "below", "bracket", "scale", "rtol", "max_rounds", "points")
STUDY_KEYS = ("name", "description", "case", "scene", "fixed", "axes", "metrics", "search")
#: parameters a scene base takes besides the material ones (ngcryo.scene_file.RUN_OPTIONS)
SCENE_PARAMETERS = ("mesh_size", "dt", "end_time", "substep", "damage_increment",
                    "front_increment")


class StudyError(ValueError):
    """A study file or study description that cannot run; the message says why."""


def _material_parameters() -> dict[str, str]:
    from .parameters import (
        DamageParameters,
        ElasticParameters,
        FreezingParameters,
        ThermalParameters,
    )
    out = {}
    for cls in (ThermalParameters, FreezingParameters, ElasticParameters, DamageParameters):
        for f in dataclasses.fields(cls):
            if f.name != "model":
                out[f.name] = cls.__name__
    return out


#: material parameter -> the parameter group that holds it
MATERIAL_PARAMETERS: dict[str, str] = _material_parameters()


# -- hashing ---------------------------------------------------------------------------------
#: version of the hashed record of a run (:func:`run_hash`)
HASH_SCHEMA = 2


def resolved_inputs(inputs: dict, scene_path: str | Path | None = None) -> dict:
    """What decides a run besides its own inputs: the case's resolved material (the
    Table's values, the case's own settings and the inputs' material parameters) and the
    cases' time-integration and solver defaults (:data:`ngcryo.cases.DEFAULTS`). For a
    scene base (``inputs["scene"]``, read from ``scene_path``) the material the scene
    file resolves to with the inputs, and ``scene_files``: the SHA-256 of the scene file
    and of every file it reads (:func:`ngcryo.scene_file.check_scene`)."""
    material = {k: v for k, v in inputs.items() if k in MATERIAL_PARAMETERS}
    if "scene" in inputs:
        record = _check_scene(scene_path or inputs["scene"], inputs)
        return {"material": dataclasses.asdict(record["material"]),
                "scene_files": record["files"], "defaults": DEFAULTS.to_dict()}
    return {"material": dataclasses.asdict(REGISTRY[inputs["case"]].material(**material)),
            "defaults": DEFAULTS.to_dict()}


def _scene_options(inputs: dict) -> dict:
    """The :func:`ngcryo.scene_file.load_scene` keywords of a scene base's inputs."""
    out = {k: inputs[k] for k in SCENE_PARAMETERS if k in inputs}
    material = {k: v for k, v in inputs.items() if k in MATERIAL_PARAMETERS}
    if material:
        out["overrides"] = material
    return out


def _check_scene(path, inputs: dict) -> dict:
    from .scene_file import check_scene

    return check_scene(path, **_scene_options(inputs))


def run_hash(inputs: dict, metrics: dict, scene_path: str | Path | None = None) -> str:
    """Stable key of one run: SHA-256 (first 16 hex digits) of the sorted, compact JSON of
    ``{"inputs", "metrics", "resolved", "schema"}``.

    ``inputs`` are the run's inputs with the case function's defaults filled in (see
    :meth:`Study.runs`), ``metrics`` the metric options, ``resolved``
    :func:`resolved_inputs` (the material and the solver defaults they resolve to). A
    change of a default that decides a run therefore changes its hash (the run is done
    again), a new ngcryo version that changes none does not. Independent of key order, of
    the process and of the machine; ``16`` and ``16.0`` differ only where the parameter's
    type does not settle it (the study coerces every value to its type first). Not
    covered: a case's geometry and boundary data, which are code; a scene base's are its
    file's content, which is (``scene_path``: where the file is read).
    """
    payload = {"inputs": inputs, "metrics": metrics,
               "resolved": resolved_inputs(inputs, scene_path), "schema": HASH_SCHEMA}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# -- one run ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    """One point of a study: resolved inputs, metric options and their hash
    (``scene_path``: the scene file of a scene base)."""

    inputs: dict
    metrics: dict
    hash: str
    scene_path: str | None = None

    def payload(self, threads: int = 1) -> dict:
        """Plain dict sent to a worker (:func:`execute_run`)."""
        out = {"hash": self.hash, "inputs": dict(self.inputs), "metrics": dict(self.metrics),
               "threads": int(threads)}
        if self.scene_path is not None:
            out["scene_path"] = self.scene_path
        return out

    def failed_row(self, error: str, threads: int = 1) -> dict:
        return {**_base_row(self.payload(threads)), "error": _one_line(error)}


def cooling_ramp(T_warm: float, T_cold: float, rate: float, hold_time: float = 0.0):
    """Boundary temperature f(t): T_warm until ``hold_time``, then linear to T_cold at
    ``rate`` [K/s], then T_cold (a :class:`~ngcryo.cases.PiecewiseLinear`)."""
    from .cases import PiecewiseLinear

    ramp = abs(T_warm - T_cold) / rate
    return PiecewiseLinear((0.0, hold_time, hold_time + ramp), (T_warm, T_warm, T_cold))


def build_case(inputs: dict, scene_path: str | Path | None = None):
    """The :class:`~ngcryo.cases.Case` of resolved study inputs (via ``make_case``, or
    :func:`ngcryo.scene_file.load_scene` of ``scene_path`` for a scene base)."""
    from .case_runner import make_case

    if "scene" in inputs:
        from .scene_file import load_scene

        return load_scene(scene_path or inputs["scene"], **_scene_options(inputs))
    name = inputs["case"]
    kw = {k: v for k, v in inputs.items() if k in MATERIAL_PARAMETERS}
    if "period" in inputs:
        kw["period"] = inputs["period"]
    if "boundary_temperature" in inputs:
        kw["boundary_temperature"] = inputs["boundary_temperature"]
    if "cooling_rate" in inputs:
        kw["boundary_temperature"] = cooling_ramp(inputs["T_warm"], inputs["T_cold"],
                                                  inputs["cooling_rate"], inputs["hold_time"])
    return make_case(name, inputs.get("mesh_size"), inputs.get("dt"), inputs.get("end_time"), kw,
                     inputs.get("substep"), inputs.get("damage_increment"),
                     grading=inputs.get("grading"),
                     front_increment=inputs.get("front_increment"))


def _one_line(err) -> str:
    text = f"{type(err).__name__}: {err}" if isinstance(err, BaseException) else str(err)
    text = " | ".join(line.strip() for line in text.splitlines() if line.strip())
    return text[:1000]


def _base_row(payload: dict) -> dict:
    return {"hash": payload["hash"], "status": "failed", "error": "", **payload["inputs"],
            **payload["metrics"], "threads": payload.get("threads", 1),
            "host": socket.gethostname(), "ngcryo_version": __version__}


def execute_run(payload: dict) -> dict:
    """Run one study point in this process and return its results row (never raises for a
    failure of the run itself: the row then has ``status = "failed"`` and the error).

    ``payload`` is :meth:`Run.payload`: ``hash``, ``inputs``, ``metrics``, ``threads``.
    This is the function the local pool and Dask workers execute.
    """
    row = _base_row(payload)
    t0 = time.perf_counter()
    try:
        import ngsolve

        from .pipeline import RunLoop, StudyMetrics
        from .simulation import Simulation

        ngsolve.SetNumThreads(int(payload.get("threads", 1)))
        case = build_case(payload["inputs"], payload.get("scene_path"))
        sim = Simulation(case.scene)
        metrics = StudyMetrics(payload["metrics"])
        loop = RunLoop(sim, [metrics]).run()
        if loop.failure is not None:
            raise loop.failure
        row.update(metrics.row(time.perf_counter() - t0))
        row["status"] = "ok"
    except Exception as err:  # noqa: BLE001 - a failed run is a result, not a crash
        row["error"] = _one_line(err)
    row["wall_time"] = time.perf_counter() - t0
    row["finished"] = datetime.now(UTC).isoformat(timespec="seconds")
    return row


# -- the results table -----------------------------------------------------------------------
def column_types() -> dict:
    """Column -> type of the results table (``mesh_size`` has none: an int for the cases
    counted in cells, a float for the others)."""
    types = {c: str for c in ("hash", "status", "error", "case", "scene", "freeze_measure",
                              "host", "ngcryo_version", "finished")}
    types.update({c: float for c in METRIC_COLUMNS})
    types.update({c: int for c in ("steps", "retries", "newton_iterations", "threads")})
    types.update({c: float for c in METRIC_OPTIONS if c not in types})
    types.update({name: float for name, (kind, _, _) in RUN_PARAMETERS.items()
                  if kind in ("positive", "nonnegative", "fraction")})
    types.update({name: float for name in MATERIAL_PARAMETERS if name != "compression"})
    return types


class ResultsTable(_table.ResultsTable):
    """``results.csv``: append-only, one fsync-ed line per finished run, typed on reading,
    locked while a study writes it (a second study on the same folder is refused)."""

    def __init__(self, path: str | Path, columns: Iterable[str]):
        super().__init__(path, columns, column_types())

    def __enter__(self) -> ResultsTable:
        try:
            return super().__enter__()
        except _table.TableLocked as err:
            raise StudyError(str(err)) from None


def load_results(out: str | Path) -> list[dict]:
    """All rows of ``OUT/results.csv`` (or of the CSV path given), each cell with its
    column's type (:func:`column_types`)."""
    return _table.load_results(out, column_types())


def latest_results(rows_or_out) -> list[dict]:
    """One row per hash: its ok row if there is one, else the last one."""
    rows = load_results(rows_or_out) if isinstance(rows_or_out, (str, Path)) else rows_or_out
    return _table.latest_results(rows)


# -- execution backends ----------------------------------------------------------------------
@contextlib.contextmanager
def _thread_env(threads: int):
    """OMP/MKL/OpenBLAS thread counts for the processes spawned inside the block."""
    names = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
    saved = {n: os.environ.get(n) for n in names}
    os.environ.update({n: str(threads) for n in names})
    try:
        yield
    finally:
        for n, v in saved.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v


class LocalBackend:
    """A pool of spawned processes on this machine (``ProcessPoolExecutor``).

    A worker that dies (killed, out of memory, segfault) breaks the pool: the runs not yet
    returned are resubmitted to a new pool; after ``max_breaks`` breaks in a row without a
    finished run they are recorded as failed.
    """

    max_breaks = 3

    def __init__(self, workers: int | None = None, threads: int = 1):
        self.workers = max(1, int(workers or _cpu_count()))
        self.threads = threads
        self.parallelism = self.workers

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def describe(self) -> str:
        return f"{self.workers} local process(es) x {self.threads} thread(s)"

    def map(self, runs: list[Run]) -> Iterator[dict]:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool

        pending = list(runs)
        breaks = 0
        while pending:
            broken = False
            with _thread_env(self.threads), ProcessPoolExecutor(
                    max_workers=min(self.workers, len(pending)),
                    mp_context=multiprocessing.get_context("spawn")) as pool:
                futures = {pool.submit(execute_run, r.payload(self.threads)): r for r in pending}
                for fut in as_completed(futures):
                    run = futures[fut]
                    try:
                        row = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    except Exception as err:  # noqa: BLE001 - e.g. the payload did not pickle
                        row = run.failed_row(err, self.threads)
                    pending.remove(run)
                    breaks = 0
                    yield row
            if broken:
                breaks += 1
                if breaks >= self.max_breaks:
                    for run in pending:
                        yield run.failed_row(f"the worker process died {breaks} times in a row "
                                             "(killed, out of memory or crashed)", self.threads)
                    return
                log.warning("study: a worker process died; resubmitting %d unfinished "
                            "run(s)", len(pending))


class DaskBackend:
    """Runs as tasks of a Dask cluster: a given ``Client``, a scheduler address, or
    ``"local"`` (a ``LocalCluster`` of ``workers`` processes x 1 thread).

    Dask reschedules the task of a worker that dies; a run whose workers die
    ``distributed.scheduler.allowed-failures`` times (default 3) is recorded as failed.
    """

    def __init__(self, client=None, scheduler: str | None = None, workers: int | None = None,
                 threads: int = 1):
        try:
            import distributed
        except ImportError as err:
            raise StudyError("a Dask scheduler needs dask.distributed: pip install "
                             "'ngcryo[study]'") from err
        self.threads = threads
        self._own = []
        if client is None:
            if scheduler == "local":
                cluster = distributed.LocalCluster(n_workers=max(1, workers or _cpu_count()),
                                                   threads_per_worker=1, processes=True)
                client = distributed.Client(cluster)
                self._own = [client, cluster]
            else:
                try:
                    client = distributed.Client(scheduler, timeout="20s")
                except OSError as err:
                    raise StudyError(f"--scheduler {scheduler!r}: cannot connect ({err}); "
                                     "expected an address like tcp://host:8786") from err
                self._own = [client]
        self.client = client
        try:
            self.parallelism = max(1, sum(w.get("nthreads", 1) for w in
                                          client.scheduler_info()["workers"].values()))
        except Exception:  # noqa: BLE001 - e.g. an adaptive cluster without workers yet
            self.parallelism = max(1, workers or 1)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for obj in self._own:
            obj.close()
        return False

    def describe(self) -> str:
        try:
            n = len(self.client.scheduler_info().get("workers", {}))
        except Exception:  # noqa: BLE001
            n = "?"
        return f"Dask cluster {self.client.scheduler.address} ({n} worker(s))"

    def map(self, runs: list[Run]) -> Iterator[dict]:
        from distributed import as_completed

        token = uuid.uuid4().hex[:8]
        by_key = {}
        futures = []
        for run in runs:
            fut = self.client.submit(execute_run, run.payload(self.threads), pure=False,
                                     key=f"ngcryo-run-{run.hash}-{token}")
            by_key[fut.key] = run
            futures.append(fut)
        for fut in as_completed(futures):
            run = by_key[fut.key]
            try:
                row = fut.result()
            except Exception as err:  # noqa: BLE001 - KilledWorker after repeated deaths, ...
                row = run.failed_row(f"the Dask task failed: {_one_line(err)}", self.threads)
            fut.release()
            yield row


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def make_backend(workers=None, scheduler=None, client=None, threads: int = 1):
    """The local pool, or a Dask backend when ``client`` or ``scheduler`` is given."""
    if client is not None or scheduler:
        return DaskBackend(client, scheduler, workers, threads)
    return LocalBackend(workers, threads)


# -- validation ------------------------------------------------------------------------------
def _unknown(where: str, key: str, allowed: Iterable[str], what: str) -> StudyError:
    allowed = list(allowed)
    hint = difflib.get_close_matches(key, allowed, n=1)
    dym = f" (did you mean {hint[0]!r}?)" if hint else ""
    return StudyError(f"{where}: unknown {what} {key!r}{dym}; allowed: {what_list(allowed)}")


def what_list(items) -> str:
    return ", ".join(str(i) for i in items)


def _coerce(where: str, name: str, value, case: str | None):
    """Check one value's type and range; return it coerced (float or int or str)."""
    if name in MATERIAL_PARAMETERS:
        kind = "real"
    else:
        kind, cases, _ = RUN_PARAMETERS[name]
        if case is not None and case not in cases:
            raise StudyError(f"{where}: {name} applies to {what_list(cases)} only, not to "
                             f"{case}; {name}: {RUN_PARAMETERS[name][2]}")
    if kind == "case":
        if not isinstance(value, str) or value not in ALL_CASES:
            raise StudyError(f"{where} = {value!r}: not a case; allowed: {what_list(ALL_CASES)}")
        return value
    if kind == "size" and case in SQUARE_CASES:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                value != int(value) or value < 2:
            raise StudyError(f"{where} = {value!r}: must be an integer >= 2 (cells per side of "
                             f"{case})")
        return int(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise StudyError(f"{where} = {value!r} ({type(value).__name__}): must be a finite real "
                         "number")
    value = float(value)
    if kind in ("positive", "size") and value <= 0:
        raise StudyError(f"{where} = {value!r}: must be > 0 ({RUN_PARAMETERS[name][2]})")
    if kind == "nonnegative" and value < 0:
        raise StudyError(f"{where} = {value!r}: must be >= 0 ({RUN_PARAMETERS[name][2]})")
    if kind == "fraction" and not 0 < value <= 1:
        raise StudyError(f"{where} = {value!r}: must be in (0, 1] ({RUN_PARAMETERS[name][2]})")
    return value


def _case_defaults(case: str) -> dict:
    return REGISTRY[case].defaults()


# -- the study -------------------------------------------------------------------------------
@dataclass
class StudyReport:
    """What one :meth:`Study.run` did."""

    out: Path
    runs: int
    skipped: int
    executed: int
    ok: int
    failed: int
    wall_time: float
    backend: str = ""
    search: dict | None = None
    failures: list = field(default_factory=list)

    def __str__(self) -> str:
        grid = f"{self.runs} grid run(s), {self.skipped} already done"
        text = (f"{grid}; executed {self.executed}{' incl. the search' if self.search else ''} "
                f"({self.ok} ok, {self.failed} failed) on {self.backend} in "
                f"{self.wall_time:.1f} s; table {self.out / 'results.csv'}")
        if self.search is not None:
            s = self.search
            text += (f"\nsearch: largest {s['axis']} with {s['metric']} < {s['below']}: "
                     f"{s['answer']} (first failing {s['first_failing']}), "
                     f"{s['evaluations']} evaluation(s) in {len(s['rounds'])} round(s)")
        return text


@dataclass
class Study:
    """A base case, fixed options, axes (grid) and metric options; see the module notes.

    Parameters
    ----------
    case : str
        Base case (``case1`` ... ``case4``); may be None if ``case`` is an axis, and is
        left out with ``scene``.
    fixed : dict
        Parameter -> value for every run.
    axes : dict
        Parameter -> non-empty list of values; the runs are their Cartesian product.
    metrics : dict
        Options of :data:`METRIC_OPTIONS`.
    search : dict, optional
        Bracketing search after the grid: ``axis``, ``metric``, ``below``, ``bracket`` = [lo,
        hi], ``scale`` ("log" or "linear"), ``rtol`` (stop when (hi - lo) / hi < rtol;
        default 0.05), ``max_rounds`` (default 6), ``points`` per round (default: the workers).
    scene : str, optional
        A scene file as the base instead of a case: a path (relative to the study file,
        or to the working directory without one) or the name of a shipped scene
        (:func:`ngcryo.scene_file.shipped_scenes`). Every run loads it
        (:func:`ngcryo.scene_file.load_scene`) with the run's values of
        :data:`SCENE_PARAMETERS` and the material parameters.
    """

    case: str | None = "case1"
    fixed: dict = field(default_factory=dict)
    axes: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    search: dict | None = None
    name: str = "study"
    description: str = ""
    source: str = "study"
    scene: str | None = None

    def __post_init__(self):
        self._validate()

    # -- construction --------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path: str | Path) -> Study:
        """Read and validate a study file; StudyError for anything that cannot run."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise StudyError(f"study file {str(path)!r} does not exist") from None
        except tomllib.TOMLDecodeError as err:
            raise StudyError(f"{path}: not valid TOML: {err}") from None
        return cls.from_dict(data, source=str(path), default_name=path.stem)

    @classmethod
    def from_dict(cls, data: dict, source: str = "study", default_name: str = "study"):
        if not isinstance(data, dict):
            raise StudyError(f"{source}: must be a table of {what_list(STUDY_KEYS)}")
        for key in data:
            if key not in STUDY_KEYS:
                raise _unknown(source, key, STUDY_KEYS, "key")
        for key in ("fixed", "axes", "metrics", "search"):
            if key in data and not isinstance(data[key], dict):
                raise StudyError(f"{source}: {key} = {data[key]!r}: must be a table ([{key}])")
        for key in ("name", "description"):
            if key in data and not isinstance(data[key], str):
                raise StudyError(f"{source}: {key} = {data[key]!r}: must be a string")
        if "case" in data and "scene" in data:
            raise StudyError(f"{source}: case = {data['case']!r}, scene = {data['scene']!r}: "
                             "give one base, a case or a scene file")
        base_given = "case" in data.get("axes", {}) or "scene" in data
        case = data.get("case", None if base_given else "case1")
        return cls(case=case, fixed=dict(data.get("fixed", {})), axes=dict(data.get("axes", {})),
                   metrics=dict(data.get("metrics", {})), search=data.get("search"),
                   name=data.get("name", default_name), description=data.get("description", ""),
                   source=source, scene=data.get("scene"))

    def _validate(self) -> None:
        src = self.source
        if "case" in self.fixed:
            raise StudyError(f"{src}: fixed.case: give the base case as the top-level key "
                             "'case' (or sweep it as an axis)")
        if self.scene is not None:
            self._validate_scene()
        elif self.case is None and "case" not in self.axes:
            raise StudyError(f"{src}: case is missing; allowed: {what_list(ALL_CASES)}")
        elif self.case is not None and "case" not in self.axes:
            self.case = _coerce(f"{src}: case", "case", self.case, None)
        elif self.case is not None and "case" in self.axes:
            raise StudyError(f"{src}: case is given both as the top-level key and as an axis; "
                             "keep one")
        runs = SCENE_PARAMETERS if self.scene is not None else RUN_PARAMETERS
        allowed = list(runs) + list(MATERIAL_PARAMETERS)
        for table in ("fixed", "axes"):
            for key in getattr(self, table):
                if key in RUN_PARAMETERS and key not in allowed:
                    raise StudyError(f"{src}: {table}.{key}: not for a scene base ("
                                     f"{self.scene}), which sets it in its file; allowed: "
                                     f"{what_list(SCENE_PARAMETERS)} and the material "
                                     "parameters")
                if key not in allowed:
                    raise _unknown(f"{src}: {table}.{key}", key, allowed, "parameter")
        both = set(self.fixed) & set(self.axes)
        if both:
            raise StudyError(f"{src}: {sorted(both)} given both in fixed and in axes; keep one")
        for key, values in self.axes.items():
            if not isinstance(values, list):
                raise StudyError(f"{src}: axes.{key} = {values!r}: must be a list of values")
            if not values:
                raise StudyError(f"{src}: axes.{key} = []: an axis needs at least one value")
            if len(set(map(repr, values))) != len(values):
                raise StudyError(f"{src}: axes.{key} = {values!r}: repeats a value")
        # metrics
        for key in self.metrics:
            if key not in METRIC_OPTIONS:
                raise _unknown(f"{src}: metrics.{key}", key, METRIC_OPTIONS, "metric option")
        m = {k: v[0] for k, v in METRIC_OPTIONS.items()} | self.metrics
        for key in ("damage_threshold", "freeze_threshold"):
            v = m[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < 1:
                raise StudyError(f"{src}: metrics.{key} = {v!r}: must be a number in (0, 1)")
            m[key] = float(v)
        if m["freeze_measure"] not in ("mean", "max", "min"):
            raise StudyError(f"{src}: metrics.freeze_measure = {m['freeze_measure']!r}: "
                             "allowed: mean, max, min")
        self._metrics = m
        if self.search is not None:
            self._validate_search()
        self._runs = [self._make_run(c) for c in self._combinations()]

    def _validate_scene(self) -> None:
        """The scene base: its file found and checked (no mesh built)."""
        from .scene_file import check_scene, shipped_scenes

        src, value = self.source, self.scene
        shipped = shipped_scenes()
        allowed = ("a scene file (.toml, relative to the study file) or a shipped scene: "
                   f"{what_list(shipped)}")
        if not isinstance(value, str) or not value:
            raise StudyError(f"{src}: scene = {value!r}: must be {allowed}")
        if "case" in self.axes or self.case not in (None, "case1"):
            raise StudyError(f"{src}: scene = {value!r} with a case: give one base, a case "
                             "or a scene file")
        self.case = None
        base = Path(src).parent if Path(src).is_file() else Path.cwd()
        path = Path(value) if Path(value).is_absolute() else base / value
        if not path.is_file() and value in shipped:
            path = shipped[value]
        if not path.is_file():
            raise StudyError(f"{src}: scene = {value!r}: no such file (looked for "
                             f"{str(path)!r}); allowed: {allowed}")
        self._scene_path = str(path.resolve())
        try:
            self._scene_base = check_scene(self._scene_path)
        except ValueError as err:
            raise StudyError(f"{src}: scene = {value!r}: {err}") from None

    def _coerce(self, where: str, name: str, value, case: str | None):
        """:func:`_coerce`, with a scene base's mesh size: ``geometry.n`` (an integer) or
        ``geometry.maxh`` [m] of its file."""
        if self.scene is None:
            return _coerce(where, name, value, case)
        if name == "mesh_size":
            key = self._scene_base["size_key"]
            number = (not isinstance(value, bool) and isinstance(value, (int, float))
                      and math.isfinite(value))
            if key is None:
                raise StudyError(f"{where} = {value!r}: {self.scene} reads a Gmsh mesh as "
                                 "meshed: no mesh size to vary")
            if key == "n" and not (number and value == int(value) and value >= 1):
                raise StudyError(f"{where} = {value!r}: must be an integer >= 1 (geometry.n, "
                                 f"cells per side of the square of {self.scene})")
            if key == "maxh" and not (number and value > 0):
                raise StudyError(f"{where} = {value!r}: must be a number > 0 (geometry.maxh "
                                 f"[m] of {self.scene})")
            return int(value) if key == "n" else float(value)
        return _coerce(where, name, value, None)

    def _validate_search(self) -> None:
        src, s = self.source, dict(self.search)
        for key in s:
            if key not in SEARCH_OPTIONS:
                raise _unknown(f"{src}: search.{key}", key, SEARCH_OPTIONS, "search option")
        for key in ("axis", "metric", "below", "bracket"):
            if key not in s:
                raise StudyError(f"{src}: search.{key} is missing; a search needs axis, "
                                 "metric, below and bracket")
        axis = s["axis"]
        numeric = [p for p, (kind, _, _) in RUN_PARAMETERS.items()
                   if kind in ("positive", "nonnegative")] + list(MATERIAL_PARAMETERS)
        if axis not in numeric:
            raise StudyError(f"{src}: search.axis = {axis!r}: must be a real-valued parameter: "
                             f"{what_list(numeric)}")
        if axis in self.fixed:
            raise StudyError(f"{src}: search.axis = {axis!r} is also in fixed; remove it there")
        others = [a for a in self.axes if a != axis]
        if others:
            raise StudyError(f"{src}: a search allows no axis besides its own ({axis!r}); "
                             f"found {others} -- run one study per value of those")
        if s["metric"] not in METRIC_COLUMNS:
            raise StudyError(f"{src}: search.metric = {s['metric']!r}: allowed: "
                             f"{what_list(METRIC_COLUMNS)}")
        below = s["below"]
        if isinstance(below, bool) or not isinstance(below, (int, float)):
            raise StudyError(f"{src}: search.below = {below!r}: must be a number")
        scale = s.get("scale", "log")
        if scale not in ("log", "linear"):
            raise StudyError(f"{src}: search.scale = {scale!r}: allowed: log, linear")
        br = s["bracket"]
        case = self.case or self.axes.get("case", [None])[0]
        if not (isinstance(br, list) and len(br) == 2):
            raise StudyError(f"{src}: search.bracket = {br!r}: must be [low, high]")
        br = [self._coerce(f"{src}: search.bracket", axis, v, case) for v in br]
        if not br[0] < br[1] or (scale == "log" and br[0] <= 0):
            raise StudyError(f"{src}: search.bracket = {s['bracket']!r}: needs low < high "
                             "(and low > 0 on a log scale)")
        rtol = s.get("rtol", 0.05)
        if isinstance(rtol, bool) or not isinstance(rtol, (int, float)) or not 0 < rtol < 1:
            raise StudyError(f"{src}: search.rtol = {rtol!r}: must be a number in (0, 1)")
        for key, default, low in (("max_rounds", 6, 1), ("points", 0, 0)):
            v = s.get(key, default)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise StudyError(f"{src}: search.{key} = {v!r}: must be an integer >= {low}"
                                 + (" (0: one point per worker)" if key == "points" else ""))
        self.search = {"axis": axis, "metric": s["metric"], "below": float(below),
                       "bracket": br, "scale": scale, "rtol": float(rtol),
                       "max_rounds": s.get("max_rounds", 6), "points": s.get("points", 0)}

    def _combinations(self) -> list[dict]:
        """The grid: one run of ``fixed`` if there are no axes (none if a search has none)."""
        if self.search and not self.axes:
            return []
        keys = list(self.axes)
        combos = [dict(zip(keys, values))
                  for values in itertools.product(*(self.axes[k] for k in keys))]
        return [{**self.fixed, **c} for c in combos]

    def _make_run(self, raw: dict, where: str | None = None) -> Run:
        """Resolve one grid point: coerce values, fill the case's defaults, hash."""
        src = self.source
        if self.scene is not None:
            return self._make_scene_run(raw)
        case = raw.get("case", self.case)
        inputs: dict[str, Any] = {"case": _coerce(f"{src}: axes.case", "case", case, None)}
        for key, value in raw.items():
            if key == "case":
                continue
            table = "axes" if key in self.axes else "fixed"
            inputs[key] = _coerce(f"{src}: {table}.{key}", key, value, case)
        for key, default in _case_defaults(case).items():
            inputs.setdefault(key, default)
        if inputs["end_time"] is None:
            inputs.pop("end_time")
        material = {k: v for k, v in inputs.items() if k in MATERIAL_PARAMETERS}
        try:
            from .parameters import representative_cases
            mat = representative_cases(**material)
        except ValueError as err:
            point = {k: raw[k] for k in self.axes if k in raw}
            at = f" at {point}" if point else ""
            raise StudyError(f"{src}: material{at}: {err}") from None
        ramp = [k for k in ("T_warm", "T_cold", "hold_time") if k in inputs]
        if "cooling_rate" in inputs:
            if "boundary_temperature" in inputs:
                raise StudyError(f"{src}: boundary_temperature and cooling_rate exclude each "
                                 "other (a constant boundary or a ramp)")
            inputs.setdefault("T_warm", mat.thermal.T_m)
            inputs.setdefault("T_cold", 193.0)
            inputs.setdefault("hold_time", 0.0)
        elif ramp:
            raise StudyError(f"{src}: {ramp} need cooling_rate (they shape its ramp); for a "
                             "constant boundary use boundary_temperature")
        inputs = dict(sorted(inputs.items()))
        return Run(inputs, dict(self._metrics), run_hash(inputs, self._metrics))

    def _make_scene_run(self, raw: dict) -> Run:
        """One grid point of a scene base: its values coerced, the scene file checked
        with them (no mesh built), hashed with the file's content."""
        src = self.source
        inputs: dict[str, Any] = {"scene": self.scene}
        for key, value in raw.items():
            table = "axes" if key in self.axes else "fixed"
            inputs[key] = self._coerce(f"{src}: {table}.{key}", key, value, None)
        inputs = dict(sorted(inputs.items()))
        try:
            digest = run_hash(inputs, self._metrics, self._scene_path)
        except ValueError as err:
            key = next((k for k in raw if re.search(rf"\b{re.escape(k)}\b", str(err))), None)
            table = "axes" if key in self.axes else "fixed"
            entry = f"{table}.{key} = {inputs[key]!r}" if key else f"scene = {self.scene!r}"
            raise StudyError(f"{src}: {entry}: {' '.join(str(err).split())}") from None
        return Run(inputs, dict(self._metrics), digest, self._scene_path)

    # -- queries -------------------------------------------------------------------------
    def runs(self) -> list[Run]:
        """The grid points, resolved and hashed, in axis order."""
        return list(self._runs)

    def columns(self) -> list[str]:
        """Columns of the results table for this study."""
        runs = list(self._runs)
        if self.search:
            runs.append(self._search_run(self.search["bracket"][0]))
        inputs = []
        for r in runs:
            inputs += [k for k in r.inputs if k not in inputs]
        order = ["case", "scene", "mesh_size", "dt", "end_time"]
        inputs = [k for k in order if k in inputs] + sorted(k for k in inputs if k not in order)
        return (["hash", "status", "error"] + inputs + list(METRIC_OPTIONS) +
                list(METRIC_COLUMNS) + list(RUN_INFO_COLUMNS))

    def to_dict(self) -> dict:
        return {"name": self.name, "description": self.description, "case": self.case,
                "scene": self.scene, "fixed": self.fixed, "axes": self.axes, "metrics": self._metrics,
                "search": self.search}

    def _search_run(self, value: float) -> Run:
        return self._make_run({**self.fixed, self.search["axis"]: value})

    # -- running -------------------------------------------------------------------------
    def run(self, out: str | Path | None = None, *, workers: int | None = None,
            scheduler: str | None = None, client=None, threads: int = 1,
            retry_failed: bool = True, progress: bool = True, plots: bool = True) -> StudyReport:
        """Run every grid point not already done (then the search, if any).

        Parameters
        ----------
        out : folder of ``results.csv``, ``study.json``, ``search.json`` and plots
            (default ``results/<name>``).
        workers : local processes (default: the usable cores); with ``scheduler="local"``
            the LocalCluster's workers.
        scheduler : Dask scheduler address (``tcp://host:8786``) or ``"local"``.
        client : a ``dask.distributed.Client`` to run on (not closed here).
        threads : NGSolve/BLAS threads per run (1 is fastest per core, docs/studies.md).
        retry_failed : re-run points whose earlier runs failed.
        """
        from .case_runner import warn_without_pardiso

        t0 = time.perf_counter()
        warn_without_pardiso()
        out = Path(out) if out is not None else Path("results") / self.name
        out.mkdir(parents=True, exist_ok=True)
        with ResultsTable(out / "results.csv", self.columns()) as table:
            with atomic_path(out / "study.json") as tmp:
                tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
            status = table.status()
            todo = [r for r in self._runs if status.get(r.hash) != "ok" and
                    (retry_failed or status.get(r.hash) != "failed")]
            report = StudyReport(out, len(self._runs), len(self._runs) - len(todo), 0, 0, 0, 0.0)
            backend = None
            if todo or self.search:
                backend = make_backend(workers, scheduler, client, threads)
                report.backend = backend.describe()
            else:
                report.backend = "nothing to run"
            with backend if backend is not None else contextlib.nullcontext():
                if todo:
                    self._execute(backend, table, todo, report, progress)
                if self.search:
                    report.search = self._run_search(backend, table, report, progress)
                    with atomic_path(out / "search.json") as tmp:
                        tmp.write_text(json.dumps(report.search, indent=2) + "\n")
        report.wall_time = time.perf_counter() - t0
        if plots:
            self._plots(out, report)
        return report

    def _execute(self, backend, table: ResultsTable, runs: list[Run], report: StudyReport,
                 progress: bool) -> dict[str, dict]:
        rows = {}
        for k, row in enumerate(backend.map(runs), 1):
            table.append(row)
            rows[row["hash"]] = row
            report.executed += 1
            if row["status"] == "ok":
                report.ok += 1
            else:
                report.failed += 1
                report.failures.append({"hash": row["hash"], "error": row["error"]})
            if progress:
                point = " ".join(f"{a}={row.get(a)}" for a in
                                 (list(self.axes) or ([self.search["axis"]] if self.search
                                                      else [])))
                what = (f"d_max = {row.get('d_max'):.3g}" if row["status"] == "ok" and
                        row.get("d_max") is not None else row["error"][:120])
                log.info("[%d/%d] %-6s %s %s: %s (%.1f s)", k, len(runs), row["status"],
                         row["hash"], point, what, row["wall_time"])
        return rows

    def _run_search(self, backend, table: ResultsTable, report: StudyReport,
                    progress: bool) -> dict:
        s = self.search
        axis, metric, below = s["axis"], s["metric"], s["below"]
        t0 = time.perf_counter()
        points = s["points"] or backend.parallelism
        known: dict[float, dict] = {}

        def lookup(values: list[float]) -> None:
            runs = {v: self._search_run(v) for v in values}
            by_hash = {}
            for r in table.rows:
                if by_hash.get(r["hash"], {}).get("status") != "ok":
                    by_hash[r["hash"]] = r
            missing = []
            for v, run in runs.items():
                row = by_hash.get(run.hash)
                if row is not None and row["status"] == "ok":
                    known[v] = row
                else:
                    missing.append(run)
            if missing:
                rows = self._execute(backend, table, missing, report, progress)
                for v, run in runs.items():
                    if run.hash in rows:
                        known[v] = rows[run.hash]

        def passes(v):
            row = known.get(v)
            if row is None or row["status"] != "ok" or row.get(metric) is None:
                return None
            return row[metric] < below

        def rnd(v):
            return float(f"{v:.4g}")

        lo, hi = s["bracket"]
        sweep = sorted(self._coerced_axis(axis))
        lookup(sorted(set([lo, hi] + sweep)))
        history = []
        verdict = {v: passes(v) for v in known if lo <= v <= hi}  # the sweep inside the bracket
        failed_values = [v for v, p in verdict.items() if p is None]
        ok_fail = sorted(v for v, p in verdict.items() if p is False)
        hi = min([hi] + ok_fail) if ok_fail else hi
        ok_pass = sorted(v for v, p in verdict.items() if p is True and v < hi)
        lo = max([lo] + ok_pass) if ok_pass else lo
        note = ""
        if passes(s["bracket"][0]) is not True:
            note = (f"the low end of the bracket {s['bracket'][0]} does not keep {metric} < "
                    f"{below}: no answer in the bracket")
        elif passes(hi) is True:
            note = f"the high end {hi} passes too: widen the bracket"
        rounds = 0
        while not note and rounds < s["max_rounds"] and (hi - lo) / abs(hi) > s["rtol"]:
            if s["scale"] == "log":
                ratio = hi / lo
                cand = [lo * ratio ** ((k + 1) / (points + 1)) for k in range(points)]
            else:
                cand = [lo + (hi - lo) * (k + 1) / (points + 1) for k in range(points)]
            cand = sorted({rnd(v) for v in cand} - {lo, hi})
            cand = [v for v in cand if lo < v < hi]
            if not cand:
                note = "resolution of 4 significant digits reached"
                break
            lookup(cand)
            rounds += 1
            results = {v: passes(v) for v in cand}
            history.append({"round": rounds, "points": cand,
                            "values": [known.get(v, {}).get(metric) for v in cand],
                            "passes": [results[v] for v in cand]})
            if any(p is None for p in results.values()):
                failed_values += [v for v, p in results.items() if p is None]
                note = f"runs failed at {axis} = {[v for v, p in results.items() if p is None]}"
                break
            fails = [v for v in cand if not results[v]]
            new_hi = min(fails) if fails else hi
            new_lo = max([lo] + [v for v in cand if results[v] and v < new_hi])
            if any(results[v] for v in cand if v > new_hi):
                note = "non-monotone: a value above a failing one passes"
            lo, hi = new_lo, new_hi
        verdict = {v: passes(v) for v in known}
        mono = all(not (p and any(q is False and w < v for w, q in verdict.items()))
                   for v, p in verdict.items())
        return {"axis": axis, "metric": metric, "below": below,
                "answer": lo if passes(lo) else None, "first_failing": hi,
                "relative_width": (hi - lo) / abs(hi), "rounds": history,
                "evaluations": len(known), "monotone": mono, "note": note,
                "failed_values": sorted(failed_values),
                "points": sorted((v, known[v].get(metric)) for v in known
                                 if known[v].get("status") == "ok"),
                "wall_time": time.perf_counter() - t0}

    def _coerced_axis(self, name: str) -> list:
        if name not in self.axes:
            return []
        case = self.case or self.axes.get("case", [None if self.scene else "case1"])[0]
        return [self._coerce(f"{self.source}: axes.{name}", name, v, case)
                for v in self.axes[name]]

    def _plots(self, out: Path, report: StudyReport) -> None:
        try:
            from .study_plots import plot_metric, plot_search

            numeric = [a for a in self.axes if a != "case"]
            rows = latest_results(out)
            if report.search is not None:
                plot_search(out, out / "search.png")
            elif numeric and any(r["status"] == "ok" for r in rows):
                hue = next((a for a in self.axes if a != numeric[0]), None)
                plot_metric(rows, numeric[0], "d_max", hue=hue, path=out / "d_max.png")
        except Exception as err:  # noqa: BLE001 - a plot never fails a finished study
            log.warning("study: plots skipped: %s", _one_line(err))
