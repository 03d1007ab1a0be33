"""Checkpoints: the complete restartable state of a :class:`~ngcryo.simulation.Simulation`.

A checkpoint is a folder (``OUT/checkpoint/`` for ``ngcryo run``) with two files:

``state-NNNNNNN.npz`` (``N`` = the step count), the arrays (``numpy.savez``, uncompressed):
    ``gf/<sym>``, ``gf_old/<sym>``   every unknown's current and last accepted vector
    ``H``, ``H_old``                 the fields' own arrays (``Field.state_dict()``): the
                                     damage history (IntegrationRuleSpace vectors), if active
    ``<object>/<key>``               the arrays of the time-integration objects'
                                     ``state_dict()`` (:data:`STATE_OBJECTS`), e.g.
                                     ``substepper/carry/T``, ``step_predictor/carry/u``
    ``mesh/points``                  mesh vertex coordinates (fingerprint check)
    ``extra/<name>``                 arrays of the caller (recorders of ``ngcryo run``)
``checkpoint.json``, the metadata and the commit record (UTF-8 JSON as Python's ``json``
    writes it: floats with ``repr``, so they read back exactly; a non-finite number in a
    solver counter as ``NaN``/``Infinity``):
    ``format`` = ``"ngcryo-checkpoint"``, ``version`` = :data:`FORMAT_VERSION`,
    ``arrays`` (the npz file name) and ``arrays_sha256``, ``t``, ``step_count``,
    ``dt`` (last step), ``time_integration`` (per object of :data:`STATE_OBJECTS` the
    entries of its ``state_dict()`` that are not arrays, e.g. the controller's ``dt_next``),
    ``blocks`` (name, ``reference_norms``), ``fields`` (per field the entries of its
    ``state_dict()`` that are not arrays, e.g. damage's ``last_projection``),
    ``history`` (one entry per accepted step: the counters of ``StepInfo``/``StepReport``),
    ``fingerprint`` (see :func:`fingerprint`), ``extra`` (JSON data of the caller),
    ``versions`` (ngcryo, ngsolve, numpy) and ``created`` (UTC, ISO 8601).

Writing is atomic and ordered: the npz is written under a new name (temp file + rename),
then ``checkpoint.json`` is replaced (temp file + rename) -- that rename is the commit --
and only then older npz files are removed. A kill at any moment leaves the previous
complete checkpoint or the new one, never a mix; :func:`load` checks the npz's SHA-256.

Not saved: solver caches (factorizations, timings of the modified-Newton heuristic). After
a load every block refactorizes on its first solve; with ``NewtonOptions.reuse_factorization``
(the default) the uninterrupted run may instead take a chord step with an older
factorization there, so the two runs agree to the Newton tolerance, not bit for bit (with
``reuse_factorization=False`` they agree bit for bit; tests/test_checkpoint.py measures both).

Usage::

    checkpoint.save(sim, "run/checkpoint")
    sim2 = Simulation(same_scene)
    checkpoint.load(sim2, "run/checkpoint")   # ValueError if the scene differs
    for info in sim2.steps(): ...             # continues at the saved time and step size
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import json
import math
from pathlib import Path

import numpy as np

from .io import atomic_path

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "METADATA",
    "Checkpoint",
    "exists",
    "fingerprint",
    "load",
    "read_metadata",
    "versions",
    "restore",
    "save",
    "state",
]

FORMAT = "ngcryo-checkpoint"
FORMAT_VERSION = 2
METADATA = "checkpoint.json"
#: the Simulation's time-integration objects whose ``state_dict()`` a checkpoint stores
#: (an attribute that is None, such as the substepper of a scene without substeps, is skipped)
STATE_OBJECTS = ("controller", "substepper", "step_predictor")


@dataclasses.dataclass
class Checkpoint:
    """What :func:`load` read: the metadata and the caller's extra arrays and data."""

    folder: Path
    metadata: dict
    extra_arrays: dict
    extra: dict


# -- fingerprint -----------------------------------------------------------------------------
def _plain(value):
    """JSON-safe form of options (dataclasses, tuples, numbers); callables become 'callable'."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (bool, str)) or value is None:
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    return "callable" if callable(value) else type(value).__name__


def fingerprint(sim) -> dict:
    """What a checkpoint must share with the scene it is loaded into.

    The mesh (dimension, vertex and element counts; the vertex coordinates are compared
    separately from the npz), the number of dofs of every space (and of the history
    space), the active fields and their grouping, the mechanics formulation and order, the
    material parameters, end time, largest step, output times, and the solver, staggered
    and step-control options. Boundary data that are callables are not compared.
    """
    s = sim.scene
    fp = {
        "name": str(getattr(s, "name", "")),
        "dim": int(sim.mesh.dim), "vertices": int(sim.mesh.nv), "elements": int(sim.mesh.ne),
        "ndof": {sym: int(gf.space.ndof) for sym, gf in sim.store.gf.items()},
        "physics": list(sim.fields),
        "groups": [list(g) for g in s.resolved_groups()],
        "mechanics_formulation": s.mechanics_formulation,
        "history_energy": s.history_energy,
        "displacement_order": int(s.displacement_order),
        "material": _plain(s.material),
        "end_time": float(s.end_time), "dt": float(s.dt),
        "output_times": sorted(float(t) for t in s.output_times),
        "temperature": sorted(s.temperature),
        "convection": [[r, float(c.h)] for r, c in sorted(s.convection.items())],
        "heat_flux": sorted(s.heat_flux),
        "displacement": [[bc.region, int(bc.component), _plain(bc.value)]
                         for bc in s.displacement],
        "pins": _plain(list(s.pins)),
        "bounds_tol": float(s.bounds_tol),
        "newton": _plain(s.newton), "staggered": _plain(s.staggered),
        "time_step": _plain(s.time_step),
        "substep": _plain(s.substep),
        "newton_by_field": _plain(dict(s.newton_by_field)),
    }
    for f in sim.fields.values():  # the fields' own arrays (damage: H on its quadrature points)
        for key, value in f.state_dict().items():
            if isinstance(value, np.ndarray):
                fp["ndof"][key] = int(value.size)
    return fp


def _mesh_points(sim) -> np.ndarray:
    return np.array([v.point for v in sim.mesh.vertices], dtype=float)


def _differences(saved, current, prefix="") -> list[str]:
    """Human-readable list of the entries where two fingerprints differ."""
    out = []
    if isinstance(saved, dict) and isinstance(current, dict):
        for key in sorted(set(saved) | set(current)):
            name = f"{prefix}.{key}" if prefix else str(key)
            if key not in saved:
                out.append(f"{name}: not in the checkpoint, {current[key]!r} in this scene")
            elif key not in current:
                out.append(f"{name}: {saved[key]!r} in the checkpoint, not in this scene")
            else:
                out += _differences(saved[key], current[key], name)
        return out
    if isinstance(saved, list) and isinstance(current, list) and len(saved) == len(current):
        for i, (a, b) in enumerate(zip(saved, current)):
            out += _differences(a, b, f"{prefix}[{i}]")
        return out
    if isinstance(saved, float) or isinstance(current, float):
        try:
            a, b = float(saved), float(current)
            if a == b or (math.isfinite(a) and abs(a - b) <= 1e-12 * max(abs(a), abs(b))):
                return out
        except (TypeError, ValueError):
            pass
    if saved != current:
        out.append(f"{prefix}: {saved!r} in the checkpoint, {current!r} in this scene")
    return out


# -- state -----------------------------------------------------------------------------------
def _history_entry(info) -> dict:
    """One accepted step: StepInfo's numbers and every attribute of its StepReport."""
    return {"step": int(info.step), "time": float(info.time), "dt": float(info.dt),
            "retries": int(info.retries), "failures": [str(f) for f in info.failures],
            "wall": float(info.wall), "report": _plain(vars(info.report))}


def _step_info(entry: dict):
    from .simulation import StepInfo
    from .solvers.staggered import StepReport

    report = StepReport()
    for key, value in entry["report"].items():
        setattr(report, key, value)
    return StepInfo(entry["step"], entry["time"], entry["dt"], report, entry["retries"],
                    list(entry["failures"]), entry["wall"])


def state(sim) -> tuple[dict, dict]:
    """(arrays, metadata) of the simulation's restartable state.

    ``arrays``: name -> numpy array: ``gf/<sym>`` and ``gf_old/<sym>`` of every unknown,
    ``H`` and ``H_old`` with damage, the time-integration objects' arrays
    (``<object>/<key>``) and ``mesh/points``; ``metadata``: JSON data (see the module)."""
    if not sim.initialised:
        raise ValueError("checkpoint.save: the simulation is not initialised (call "
                         "sim.initialise() or step it first)")
    arrays = {}
    for sym, gf in sim.store.gf.items():
        arrays[f"gf/{sym}"] = gf.vec.FV().NumPy().copy()
        arrays[f"gf_old/{sym}"] = sim.store.gf_old[sym].vec.FV().NumPy().copy()
    fields = {}
    for name, f in sim.fields.items():  # a field's own state (damage: H, H_old)
        fields[name] = {}
        for key, value in f.state_dict().items():
            if isinstance(value, np.ndarray):
                arrays[key] = value
            else:
                fields[name][key] = value
    blocks = []
    for block in sim.blocks:
        ref = block.reference_norms
        blocks.append({"name": block.name,
                       "reference_norms": None if ref is None else [float(v) for v in ref]})
    integration = {}
    for name in STATE_OBJECTS:
        obj = getattr(sim, name)
        if obj is None:
            continue
        integration[name] = {}
        for key, value in obj.state_dict().items():
            if isinstance(value, np.ndarray):
                arrays[f"{name}/{key}"] = value
            else:
                integration[name][key] = value.item() if isinstance(value, np.generic) else value
    arrays["mesh/points"] = _mesh_points(sim)
    meta = {"t": float(sim.t), "step_count": int(sim.step_count),
            "dt": float(sim.dt.Get()), "time_integration": integration, "blocks": blocks,
            "fields": fields,
            "history": [_history_entry(info) for info in sim.history],
            "fingerprint": fingerprint(sim)}
    from .parallel import is_parallel, ranks

    if is_parallel(sim.mesh):  # (serial checkpoints are unchanged: 1 rank by default)
        meta["mpi_ranks"] = ranks(sim.mesh)
    return arrays, meta


def versions() -> dict:
    import ngsolve

    from . import __version__

    return {"ngcryo": __version__, "ngsolve": ngsolve.__version__, "numpy": np.__version__}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save(sim, folder, extra_arrays: dict | None = None, extra: dict | None = None) -> Path:
    """Write a checkpoint of ``sim`` into ``folder``; returns the path of checkpoint.json.

    Parameters
    ----------
    sim : ngcryo.Simulation
        Between steps (after ``initialise()`` or after a step of ``sim.steps()``).
    folder : path-like
        Created if missing. An earlier checkpoint there is replaced atomically.
    extra_arrays : dict of str -> array, optional
        The caller's arrays (e.g. recorded profiles), returned by :func:`load`.
    extra : dict, optional
        The caller's JSON-serializable data (e.g. run options), returned by :func:`load`.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    arrays, meta = state(sim)
    for name, value in (extra_arrays or {}).items():
        arrays[f"extra/{name}"] = np.asarray(value)
    npz_name = f"state-{int(sim.step_count):07d}.npz"
    npz = folder / npz_name
    with atomic_path(npz) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    meta = {"format": FORMAT, "version": FORMAT_VERSION, "arrays": npz_name,
            "arrays_sha256": _sha256(npz), **meta, "extra": extra or {},
            "versions": versions(),
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}
    text = json.dumps(meta, indent=1)  # a non-finite counter is written as NaN/Infinity
    target = folder / METADATA
    with atomic_path(target) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")
    for old in folder.glob("state-*.npz"):  # committed: older arrays are garbage now
        if old.name != npz_name:
            old.unlink(missing_ok=True)
    return target


def exists(folder) -> bool:
    """True if ``folder`` holds a committed checkpoint (its checkpoint.json)."""
    return (Path(folder) / METADATA).is_file()


def read_metadata(folder, mesh=None) -> dict:
    """The checkpoint.json of ``folder``, checked for format and version (ValueError); with
    ``mesh`` (MPI: this rank's part), also for the number of ranks that wrote it."""
    path = Path(folder) / METADATA
    if not path.is_file():
        raise ValueError(f"no checkpoint in {str(Path(folder))!r} (missing {METADATA})")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ValueError(f"checkpoint {str(path)!r} is not valid JSON: {err}") from err
    if meta.get("format") != FORMAT:
        raise ValueError(f"{str(path)!r} is not an ngcryo checkpoint (format "
                         f"{meta.get('format')!r})")
    if meta.get("version") != FORMAT_VERSION:
        raise ValueError(f"checkpoint {str(path)!r} has format version {meta.get('version')!r}; "
                         f"this ngcryo reads version {FORMAT_VERSION}")
    if mesh is not None:
        from .parallel import ranks

        saved, here = int(meta.get("mpi_ranks", 1)), ranks(mesh)
        if saved != here:
            raise ValueError(f"checkpoint {str(Path(folder))!r} was written by {saved} MPI "
                             f"rank(s), this run has {here}: a checkpoint holds each rank's "
                             f"part of the distributed mesh; resume on {saved} rank(s)")
    return meta


def _set(gf, values: np.ndarray, label: str) -> None:
    vec = gf.vec.FV().NumPy()
    if vec.shape != values.shape:
        raise ValueError(f"checkpoint: {label} has {values.size} values, this scene "
                         f"{vec.size}")
    vec[:] = values


def _read(sim, folder: Path) -> tuple[dict, dict]:
    """(metadata, arrays) of the checkpoint in ``folder``, checked for completeness and,
    under MPI, for the number of ranks (ValueError)."""
    meta = read_metadata(folder, sim.mesh)
    npz = folder / meta["arrays"]
    if not npz.is_file():
        raise ValueError(f"checkpoint {str(folder)!r}: arrays file {meta['arrays']!r} missing")
    if _sha256(npz) != meta["arrays_sha256"]:
        raise ValueError(f"checkpoint {str(folder)!r}: {meta['arrays']!r} is corrupt "
                         "(SHA-256 differs from checkpoint.json)")
    with np.load(npz, allow_pickle=False) as data:
        return meta, {k: data[k] for k in data.files}


def load(sim, folder) -> Checkpoint:
    """Restore ``sim`` from the checkpoint in ``folder``; ``sim.steps()`` then continues.

    ``sim`` must be a fresh or running Simulation of the same scene (see
    :func:`fingerprint`). Raises ValueError naming every mismatch, or for a missing,
    corrupt or foreign checkpoint; ``sim`` is left untouched then.
    """
    from .parallel import collective, gany

    folder = Path(folder)
    # MPI: each rank reads its own folder (parallel.rank_folder); a failure on one rank
    # is raised on all
    meta, arrays = collective(sim.mesh, lambda: _read(sim, folder))
    diffs = _differences(meta["fingerprint"], fingerprint(sim))
    points = arrays.get("mesh/points")
    here = _mesh_points(sim)
    if not diffs and (points is None or points.shape != here.shape or not np.allclose(
            points, here, rtol=0.0,
            atol=1e-9 * max(float(np.ptp(here)) if here.size else 0.0, 1e-300))):
        diffs.append("mesh vertex coordinates differ")
    # MPI: one checkpoint per rank (same partition on resume); refused on every rank if on
    # any (a rank's mesh differs: another partition or number of ranks)
    if gany(sim.mesh, bool(diffs)) and not diffs:
        diffs.append("another rank's checkpoint is from another scene or partition")
    if diffs:
        raise ValueError(f"checkpoint {str(folder)!r} is from another scene: "
                         + "; ".join(diffs[:8]) + (f" (and {len(diffs) - 8} more)"
                                                   if len(diffs) > 8 else ""))
    if [b["name"] for b in meta["blocks"]] != [b.name for b in sim.blocks]:
        raise ValueError(f"checkpoint {str(folder)!r}: blocks "
                         f"{[b['name'] for b in meta['blocks']]} differ from this scene's "
                         f"{[b.name for b in sim.blocks]}")
    restore(sim, arrays, meta)
    extra_arrays = {k[len("extra/"):]: v for k, v in arrays.items() if k.startswith("extra/")}
    return Checkpoint(folder, meta, extra_arrays, meta.get("extra", {}))


def restore(sim, arrays: dict, meta: dict) -> None:
    """Put the restartable state ``(arrays, meta)`` (as :func:`state` returns it, or as
    :func:`load` read it) into ``sim``, without the scene checks of :func:`load`: the
    vectors must fit ``sim``'s spaces. ``ngcryo.adaptivity`` uses it after moving the
    state to a new mesh."""
    for sym, gf in sim.store.gf.items():
        _set(gf, arrays[f"gf/{sym}"], f"gf/{sym}")
        _set(sim.store.gf_old[sym], arrays[f"gf_old/{sym}"], f"gf_old/{sym}")
    for name, f in sim.fields.items():
        saved = meta["fields"][name]
        f.load_state_dict({**saved, **{k: v for k, v in arrays.items() if "/" not in k}})
    for block, saved in zip(sim.blocks, meta["blocks"]):
        ref = saved["reference_norms"]
        block.reference_norms = None if ref is None else list(ref)
        block.solver_cache.clear()  # factorizations are not saved: refactorize
    sim.t = float(meta["t"])
    sim.step_count = int(meta["step_count"])
    sim.time.Set(sim.t)
    sim.dt.Set(float(meta["dt"]))
    for name, values in meta["time_integration"].items():
        prefix = name + "/"
        getattr(sim, name).load_state_dict(
            {**values, **{k[len(prefix):]: v for k, v in arrays.items()
                          if k.startswith(prefix)}})
    sim.history = [_step_info(e) for e in meta["history"]]
    sim.initialised = True  # steps() must not re-initialise
