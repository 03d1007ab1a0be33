"""One run loop with outputs attached: ``RunLoop(sim, outputs).run()``.

Every way ngcryo runs a simulation -- ``ngcryo run`` (:func:`ngcryo.case_runner.run_case`),
a study point (:func:`ngcryo.study.execute_run`) and the validations -- is this loop; what
each writes or measures is a list of :class:`Output` objects. Adding an output touches no
solver code and no other output::

    from ngcryo import pipeline as pl
    loop = pl.RunLoop(sim, [pl.Series(out / "series.csv"), pl.VTK(out / "vtk")])
    loop.run()

The loop calls, on every output in list order:

* ``setup(loop)`` once, before the simulation is initialised or restored (build what needs
  the fields: coefficient functions, samplings, files);
* ``start(loop)`` after ``sim.initialise()`` (the state at t = 0), or, when the loop resumes
  from a checkpoint, ``restore(loop, arrays, extra)`` with this output's part of it;
* ``step(loop, info)`` after every accepted step; ``loop.at_output`` says whether the step
  ends at an output instant (``scene.output_times``, or the instants given to the loop). A
  true return value asks the loop to stop after this step;
* ``failed(loop, error)`` when the run cannot go on (a
  :class:`~ngcryo.errors.SimulationError`: the step cut below its minimum, ...);
* ``close(loop)`` always (also when an exception propagates), then ``finish(loop)`` when
  the loop ended normally, was stopped, or failed.

Outputs that carry state across a restart return it from ``checkpoint_arrays()`` (numpy
arrays, stored under ``<key>/<name>``) and ``checkpoint_extra()`` (JSON, stored under
``extra[<key>]``); :class:`Checkpoints` collects them.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .errors import SimulationError

__all__ = ["Callback", "Checkpoints", "Contours", "Output", "Probe", "Profiles", "RunLoop",
           "Series", "StepLog", "StudyMetrics", "VTK", "matches", "named_outputs"]


def matches(t: float, instants) -> bool:
    """True when ``t`` equals one of ``instants`` to a relative 1e-9."""
    return any(abs(t - s) <= 1e-9 * max(s, 1e-300) for s in instants)


class Output:
    """An object attached to a :class:`RunLoop`; every hook is optional (see the module
    notes). ``key`` names its part of a checkpoint."""

    key: str | None = None

    def setup(self, loop: RunLoop) -> None:
        pass

    def start(self, loop: RunLoop) -> None:
        pass

    def restore(self, loop: RunLoop, arrays: dict, extra) -> None:
        pass

    def step(self, loop: RunLoop, info) -> bool | None:
        return None

    def failed(self, loop: RunLoop, error: Exception) -> None:
        pass

    def close(self, loop: RunLoop) -> None:
        pass

    def finish(self, loop: RunLoop) -> None:
        pass

    def checkpoint_arrays(self) -> dict:
        return {}

    def checkpoint_extra(self):
        return None


class RunLoop:
    """``sim.steps()`` with outputs; see the module notes.

    Parameters
    ----------
    sim : ngcryo.Simulation
        Not yet initialised (the loop initialises it, or restores a checkpoint into it).
    outputs : list of Output
    instants : sequence of float, optional
        Output instants [s] (default ``sim.scene.output_times``); the simulation lands on
        the scene's output times exactly.
    should_stop : callable, optional
        Checked after every step: true stops the loop (e.g. a signal was received).

    Attributes
    ----------
    at_output : bool
        The current step ends at an output instant.
    complete : bool
        After :meth:`run`: the simulation reached its end time.
    failure : SimulationError or None
        After :meth:`run`: why the run could not go on.
    stopped : bool
        After :meth:`run`: an output or ``should_stop`` ended the loop early.
    wall_before : float
        Wall time [s] of the run before a resume (from the checkpoint).
    """

    def __init__(self, sim, outputs=(), instants=None, should_stop=None):
        self.sim = sim
        self.outputs = list(outputs)
        self.instants = tuple(float(t) for t in (sim.scene.output_times if instants is None
                                                 else instants))
        self._should_stop = should_stop or (lambda: False)
        self.at_output = False
        self.complete = False
        self.failure = None
        self.stopped = False
        self.t0 = time.perf_counter()
        self.wall_before = 0.0

    @property
    def stopping(self) -> bool:
        """``should_stop()`` now (MPI: on any rank, so that all stop together)."""
        from .parallel import gany

        return gany(self.sim.mesh, bool(self._should_stop()))

    @property
    def wall(self) -> float:
        """Wall time of the run so far [s], the part before a resume included."""
        return self.wall_before + time.perf_counter() - self.t0

    def is_output_instant(self, info) -> bool:
        """Whether the step ``info`` ends at an output instant (``info.output`` when the
        step reports it, else its time against :attr:`instants`)."""
        flag = getattr(info, "output", None)
        if isinstance(flag, bool):
            return flag
        return matches(info.time, self.instants)

    def run(self, checkpoint=None) -> RunLoop:
        """Set up the outputs, initialise (or restore ``checkpoint``, a loaded
        :class:`ngcryo.checkpoint.Checkpoint`), step to the end; returns ``self``.

        A :class:`~ngcryo.errors.SimulationError` is caught (``failure``; the outputs get
        ``failed`` and ``finish``), anything else propagates after ``close``."""
        sim = self.sim
        for o in self.outputs:
            o.setup(self)
        if checkpoint is None:
            sim.initialise()
            for o in self.outputs:
                o.start(self)
        else:
            self.wall_before = float(checkpoint.extra.get("wall", 0.0))
            for o in self.outputs:
                if o.key is not None:
                    prefix = f"{o.key}/"
                    arrays = {k[len(prefix):]: v for k, v in checkpoint.extra_arrays.items()
                              if k.startswith(prefix)}
                    o.restore(self, arrays, checkpoint.extra.get(o.key))
        try:
            try:
                for info in sim.steps():
                    self.at_output = self.is_output_instant(info)
                    stop = False
                    for o in self.outputs:
                        stop = bool(o.step(self, info)) or stop
                    if stop or self.stopping:
                        self.stopped = True
                        break
            except SimulationError as err:  # the run cannot go on: keep what it computed
                self.failure = err
                for o in self.outputs:
                    o.failed(self, err)
        finally:
            for o in self.outputs:
                o.close(self)
        self.complete = sim.t >= sim.scene.end_time * (1 - 1e-12)
        for o in self.outputs:
            o.finish(self)
        return self

    def checkpoint_payload(self) -> tuple[dict, dict]:
        """(arrays, extra) of every output's restart state."""
        arrays, extra = {}, {}
        for o in self.outputs:
            if o.key is None:
                continue
            arrays.update({f"{o.key}/{k}": v for k, v in o.checkpoint_arrays().items()})
            value = o.checkpoint_extra()
            if value is not None:
                extra[o.key] = value
        return arrays, extra


# -- outputs -----------------------------------------------------------------------------------
class Callback(Output):
    """``func(loop, info)`` after every step (``at_output_only``: at output instants only);
    a true return value stops the run."""

    def __init__(self, func, at_output_only: bool = False):
        self.func = func
        self.at_output_only = at_output_only

    def step(self, loop, info):
        if self.at_output_only and not loop.at_output:
            return None
        return self.func(loop, info)


class StepLog(Output):
    """One DEBUG line per accepted step on the ``ngcryo`` logger (``ngcryo -v``)."""

    def __init__(self, name: str = ""):
        import logging

        self.log = logging.getLogger("ngcryo")
        self.name = name

    def step(self, loop, info):
        newton = sum(int(v) for v in info.report.newton_iterations.values())
        self.log.debug("%sstep %d: t = %.6g s, dt = %.3g s, Newton %d, passes %d, retries %d%s",
                       f"{self.name}: " if self.name else "", info.step, info.time, info.dt,
                       newton, info.report.passes, info.retries,
                       " (output instant)" if loop.at_output else "")


class Profiles(Output):
    """Line profiles at the output instants (:class:`ngcryo.output.LineProfileRecorder`):
    ``<stem>.csv`` and ``<stem>.png`` (legend in tau = t / t_ref) at the end; ``key``
    names its part of a checkpoint (one per line of a run)."""

    key = "profiles"

    def __init__(self, p0, p1, times, folder, t_ref: float | None = None,
                 stem: str = "profiles", key: str | None = None):
        from .output import LineProfileRecorder

        self.recorder = LineProfileRecorder(p0, p1, times)
        self.folder = Path(folder)
        self.t_ref = t_ref
        self.stem = stem
        if key is not None:
            self.key = key

    def start(self, loop):
        self.recorder.record(loop.sim, time=0.0)

    def restore(self, loop, arrays, extra):
        self.recorder.load_arrays(arrays)

    def step(self, loop, info):
        self.recorder(loop.sim, info)

    def finish(self, loop):
        from .parallel import is_root

        if not is_root(loop.sim.mesh):  # MPI: the profiles are on every rank; rank 0 writes
            return
        self.recorder.write_csv(self.folder / f"{self.stem}.csv", t_ref=self.t_ref)
        self.recorder.plot(self.folder / f"{self.stem}.png", t_ref=self.t_ref)

    def checkpoint_arrays(self):
        return self.recorder.to_arrays()


class Series(Output):
    """The integral quantities of every accepted step (:class:`ngcryo.output.SeriesRecorder`)
    appended to ``path``; with ``plot``, that PNG at the end."""

    key = "series"

    def __init__(self, path, plot=None, title: str | None = None, t_ref: float | None = None):
        self.path = Path(path)
        self.plot_path = plot
        self.title, self.t_ref = title, t_ref
        self.recorder = None

    def setup(self, loop):
        from .output import SeriesRecorder

        from .parallel import is_root

        # MPI: every rank computes the rows (collective integrals), rank 0 writes them
        self.recorder = SeriesRecorder(loop.sim, self.path if is_root(loop.sim.mesh) else None)

    def start(self, loop):
        if self.recorder.path is not None:
            self.recorder.start()  # the header; one row per accepted step follows

    def restore(self, loop, arrays, extra):
        # (rows after the checkpoint, written by the killed run, are dropped and redone)
        self.recorder.restore(arrays)

    def step(self, loop, info):
        self.recorder(loop.sim, info)

    def finish(self, loop):
        if self.plot_path is not None and self.recorder.path is not None:
            self.recorder.plot(self.plot_path, title=self.title, t_ref=self.t_ref)

    def checkpoint_arrays(self):
        return self.recorder.to_arrays()


class VTK(Output):
    """A ParaView series of the fields (:class:`ngcryo.output.VTKSeries`): at t = 0 and
    every output instant, or, given ``times``, at those instants (put them in
    ``scene.output_times`` so that the steps land on them) and at the final state of a run
    that completed or failed."""

    key = "vtk"

    def __init__(self, folder, times=None):
        self.folder = Path(folder)
        self.times = None if times is None else tuple(float(t) for t in times)
        self.series = None

    def setup(self, loop):
        from .output import VTKSeries

        self.series = VTKSeries(loop.sim, self.folder)

    def start(self, loop):
        if self.times is None or matches(0.0, self.times):
            self.series.write(0.0)

    def restore(self, loop, arrays, extra):
        self.series.restore(extra or [])

    def step(self, loop, info):
        if loop.at_output if self.times is None else matches(info.time, self.times):
            self.series.write(info.time)

    def finish(self, loop):
        written = [t for t, _ in self.series.series]
        final = loop.complete or loop.failure is not None
        if self.times is not None and final and not matches(loop.sim.t, written[-1:]):
            self.series.write(loop.sim.t)
        self.series.close()

    def checkpoint_extra(self):
        return self.series.state()


class Contours(Output):
    """Contour panels (:func:`ngcryo.output.contour_plot`) at t = 0 and every output
    instant (``<folder>/evolution/contours_tau<tau>.png``, tau = t / t_ref) and of the last
    state (``<folder>/contours.png``); of a 3D mesh, one row of panels per slice plane
    (``slices``: (normal, at) pairs; default the bounding box's three mid-planes)."""

    def __init__(self, folder, name: str, t_ref: float, slices=None):
        self.folder = Path(folder)
        self.name, self.t_ref = name, t_ref
        self.slices = slices

    def _panel(self, sim):
        from .output import contour_plot

        tau = sim.t / self.t_ref
        from .parallel import is_root

        if is_root(sim.mesh):
            (self.folder / "evolution").mkdir(exist_ok=True)
        contour_plot(sim, self.folder / "evolution" / f"contours_tau{tau:.4g}.png",
                     title=f"{self.name}, t = {sim.t:.4g} s (tau = {tau:.4g})",
                     slices=self.slices)

    def start(self, loop):
        self._panel(loop.sim)

    def step(self, loop, info):
        if loop.at_output:
            self._panel(loop.sim)

    def finish(self, loop):
        from .output import contour_plot

        contour_plot(loop.sim, self.folder / "contours.png",
                     title=f"{self.name}, t = {loop.sim.t:.4g} s", slices=self.slices)


class Probe(Output):
    """Fields at a point after every accepted step; ``path`` (CSV: ``time`` [s] and a
    column per field) at the end. ``names``: the fields (:func:`ngcryo.output.scalar_fields`;
    default psi_el and phi; None: every active one but H); ``key`` names its part of a
    checkpoint (one per probe of a run)."""

    key = "probe"

    def __init__(self, point, path, header: str = "", names=("psi_el", "phi"),
                 key: str | None = None):
        self.point = tuple(point)
        self.path = Path(path)
        self.header = header
        self.names = None if names is None else tuple(names)
        if key is not None:
            self.key = key
        self.columns = ("time", *(self.names or ()))
        self.values = {k: [] for k in self.columns}
        self._cfs = self._mp = None

    def setup(self, loop):
        from .output import DEFAULT_SCALARS, _resolve, scalar_fields

        sim = loop.sim
        names = self.names or [n for n in _resolve(sim, None, DEFAULT_SCALARS) if n != "H"]
        self._cfs = scalar_fields(sim, names)
        self._mp = sim.mesh(*(np.array([c]) for c in self.point))
        self.columns = ("time", *names)
        self.values = {k: self.values.get(k, []) for k in self.columns}

    def restore(self, loop, arrays, extra):
        self.values = {k: [float(v) for v in arrays.get(k, [])] for k in self.columns}

    def step(self, loop, info):
        from .output import _evaluate, _values
        from .parallel import is_parallel

        self.values["time"].append(info.time)
        mesh = loop.sim.mesh
        if is_parallel(mesh):  # MPI: from the rank(s) holding the point (collective)
            values = _evaluate(self._cfs, self._mp, np.asarray(self._mp["nr"]) >= 0, mesh)
        else:
            values = _values(self._cfs, self._mp)
        for name, v in values.items():
            self.values[name].append(float(v[0]))

    def finish(self, loop):
        from .io import write_csv
        from .parallel import is_root

        if is_root(loop.sim.mesh):
            write_csv(self.path, self.values, header=self.header)

    def checkpoint_arrays(self):
        return {k: np.asarray(v, dtype=float) for k, v in self.values.items()}


def named_outputs(case, folder, names=None) -> list[Output]:
    """The named lines and probes of ``case`` (``case.extra["lines"]``: name -> (p0, p1),
    ``case.extra["probes"]``: name -> point; a scene file's ``[outputs.lines]`` and
    ``[outputs.probes]``): :class:`Profiles` at the case's instants written to
    ``<folder>/lines/<name>.csv`` and ``.png``, and :class:`Probe` of every active field
    but H (``names``: these fields) written to ``<folder>/probes/<name>.csv``."""
    folder = Path(folder)
    out: list[Output] = []
    for name, (p0, p1) in case.extra.get("lines", {}).items():
        out.append(Profiles(p0, p1, case.instants, folder / "lines", t_ref=case.t_R,
                            stem=name, key=f"line:{name}"))
    for name, point in case.extra.get("probes", {}).items():
        out.append(Probe(point, folder / "probes" / f"{name}.csv", names=names,
                         key=f"probe:{name}",
                         header=f"{case.name}: probe {name!r} at X = {tuple(point)} m"))
    return out


class Checkpoints(Output):
    """Restart points and checkpoints (:mod:`ngcryo.checkpoint`), last in the list.

    A restart point is every output instant and every ``every`` steps counted from the
    start; at each one every block drops its kept factorization
    (``Simulation.refresh_tangents``), so that a run resumed there repeats the
    uninterrupted one. A checkpoint is written at every output instant, at every restart
    point when ``write_every``, at the first restart point after ``wall`` seconds of wall
    time, when the loop is stopping (a signal), when the run fails, and at the end. It
    holds the simulation state, every output's :meth:`Output.checkpoint_arrays` /
    :meth:`Output.checkpoint_extra`, the wall time so far and ``extra``.
    """

    def __init__(self, folder, every: int = 10, write_every: bool = False,
                 wall: float | None = None, extra: dict | None = None):
        self.folder = Path(folder)
        self.every = int(every)
        self.write_every = bool(write_every)
        self.wall = wall
        self.extra = dict(extra or {})
        self._last = time.perf_counter()

    def save(self, loop, complete: bool = False) -> None:
        from . import checkpoint

        arrays, extra = loop.checkpoint_payload()
        extra.update(self.extra)
        extra.update(wall=loop.wall, complete=complete)
        checkpoint.save(loop.sim, self.folder, arrays, extra)

    def setup(self, loop):
        from .parallel import rank_folder

        self._last = time.perf_counter()
        self.folder = rank_folder(loop.sim.mesh, self.folder)  # MPI: rank<r>/, same partition

    def step(self, loop, info):
        from .parallel import gany

        sim = loop.sim
        now = time.perf_counter()
        restart_point = loop.at_output or sim.step_count % self.every == 0
        if restart_point:
            sim.refresh_tangents()
        # MPI: the wall-time test differs between ranks: save on all if on any
        if loop.stopping or gany(sim.mesh, restart_point and (
                loop.at_output or self.write_every
                or bool(self.wall and now - self._last >= self.wall))):
            self.save(loop)
            self._last = now

    def failed(self, loop, error):
        self.save(loop)

    def finish(self, loop):
        if loop.complete:  # (an interrupted run was checkpointed in the loop)
            self.save(loop, complete=True)


class StudyMetrics(Output):
    """The metrics of a study row (:data:`ngcryo.study.METRIC_COLUMNS`): the end state's
    extremes and fractions, and what needs the whole history -- the peaks over all steps
    of max |P_ij| and psi_el (2D, at the element vertices) and the freezing time (the
    first time the phi measure falls to ``freeze_threshold``, interpolated linearly
    between steps). ``options``: the study's metric options (``damage_threshold``,
    ``freeze_threshold``, ``freeze_measure``). :meth:`row` after the run."""

    def __init__(self, options: dict):
        self.cfg = dict(options)
        self.sim = None
        self.peaks = None
        self._sample = None
        self.freeze_time = None
        self._last = None  # (t, measure)

    def setup(self, loop):
        from ngsolve import CoefficientFunction, Integrate

        sim = self.sim = loop.sim
        self.mesh = sim.mesh
        self.area = Integrate(CoefficientFunction(1.0), self.mesh)
        if "mechanics" in sim.fields and self.mesh.dim == 2:
            try:  # compiled (P11, P22, P12, psi_el) at every element vertex: ~1 ms per step
                from .output import _VertexSampling

                P = sim.quantity("P")
                cf = CoefficientFunction((P[0], P[3], P[1], sim.quantity("psi_el"))).Compile()
                mp = _VertexSampling(self.mesh).mp
                self._sample = lambda: _abs_max_columns(cf(mp), 4)
                self.peaks = [0.0] * 4
            except Exception:  # noqa: BLE001 - fall back to the end values of summary()
                self._sample = None

    def phi_measure(self) -> float | None:
        if "phi" not in self.sim.store.gf:
            return None
        phi = self.sim.store.gf["phi"]
        how = self.cfg["freeze_measure"]
        if how == "mean":
            from ngsolve import Integrate
            return float(Integrate(phi, self.mesh)) / self.area
        values = phi.vec.FV().NumPy()
        return float(values.max() if how == "max" else values.min())

    def observe(self, t: float) -> None:
        if self._sample is not None:
            self.peaks = [max(a, b) for a, b in zip(self.peaks, self._sample())]
        m = self.phi_measure()
        if m is not None and self.freeze_time is None:
            thr = self.cfg["freeze_threshold"]
            if m <= thr:
                if self._last is None or self._last[1] == m:
                    self.freeze_time = t
                else:  # linear interpolation between the last two observations
                    t0, m0 = self._last
                    self.freeze_time = t0 + (t - t0) * (m0 - thr) / (m0 - m)
            self._last = (t, m)

    def start(self, loop):
        self.observe(0.0)

    def step(self, loop, info):
        self.observe(info.time)

    def row(self, wall: float) -> dict:
        """The metric columns of the run's row (``wall``: its wall time [s])."""
        from ngsolve import IfPos, Integrate

        from .output import summary

        s = summary(self.sim, wall)
        out = {k: s.get(k) for k in ("d_max", "phi_min", "T_min", "T_max", "P11_abs_max",
                                      "P22_abs_max", "P12_abs_max", "psi_el_max")}
        if self.peaks is not None:
            for name, v in zip(("P11_abs_max", "P22_abs_max", "P12_abs_max", "psi_el_max"),
                               self.peaks):
                out[name] = max(v, out.get(name) or 0.0)
        gf = self.sim.store.gf
        if "d" in gf:
            d = gf["d"]
            thr = self.cfg["damage_threshold"]
            order = 2 * d.space.globalorder + 6  # the indicator is discontinuous: many points
            out["damaged_fraction"] = float(Integrate(IfPos(d - thr, 1.0, 0.0), self.mesh,
                                                      order=order)) / self.area
        if "phi" in gf:
            out["phi_mean"] = float(Integrate(gf["phi"], self.mesh)) / self.area
        out["freeze_time"] = self.freeze_time
        out.update(sim_time=s["time"], steps=s["steps"], retries=s["retries"],
                   newton_iterations=int(sum(s["newton_iterations"].values())))
        return out


def _abs_max_columns(values, ncol: int) -> list[float]:
    v = np.abs(np.asarray(values, dtype=float).reshape(-1, ncol))
    return [float(x) for x in v.max(axis=0)]
