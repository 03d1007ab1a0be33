"""Run a scene: build the active fields, then step in time with the staggered scheme.

Lifecycle::

    sim = Simulation(scene)      # validates the scene, builds spaces and forms once
    sim.initialise()             # initial conditions, t = 0
    for step in sim.steps():     # one accepted time step per iteration
        ...                      # probe, plot, stop early
    # or: sim.run() -> list of StepInfo

The quasi-static blocks take one implicit (backward-Euler) step per time step, sized by
:attr:`Simulation.controller` (:class:`~ngcryo.time_integration.StepController`). A failed
step (Newton or staggered divergence, NaN, a bounded unknown such as phi or d out of [0, 1]
beyond ``scene.bounds_tol``, an inverted element or a non-finite damage history) is undone
and retried with a smaller step; every output time is hit exactly. Below ``dt_min`` the run
stops with a ``SimulationError`` whose message lists every retry's residuals and a remedy
(``ngcryo.diagnostics``).

Multirate (``scene.substep``): the first block (e.g. heat + freezing) runs its own adaptive
substeps inside each step, BDF2 by default (:attr:`Simulation.substepper`,
:class:`~ngcryo.time_integration.Substepper`); the later, quasi-static blocks are solved once
per step.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np
from ngsolve import VERTEX, CoefficientFunction, NodeId, Parameter

from .diagnostics import stop_message
from .errors import BoundsError, ConvergenceError, SimulationError
from .parallel import gmax, gmin, gsum
from .physics import field_classes
from .physics.base import Context
from .scene import AUTO_REAL_NDOF, Scene
from .solvers.block import Block, DirichletBC
from .solvers.staggered import StaggeredScheme, StepReport
from .store import FieldStore
from . import threads
from .time_integration import CHANGE_CONTROL_FLOOR, StepController, StepPredictor, Substepper

__all__ = ["CHANGE_CONTROL_FLOOR", "Simulation", "StepInfo"]


@dataclass
class StepInfo:
    """One accepted time step."""

    step: int
    time: float
    dt: float
    report: StepReport
    retries: int = 0
    failures: list = field(default_factory=list)
    wall: float = 0.0
    extra: dict = field(default_factory=dict)


class Simulation:
    """Build and run the fields of a :class:`~ngcryo.scene.Scene`."""

    def __init__(self, scene: Scene):
        scene.validate()
        self.scene = scene
        mesh = scene.mesh
        self.mesh = mesh
        self.dt = Parameter(scene.dt)
        self.time = Parameter(0.0)
        extras = {"length_scale": _diameter(mesh)}
        if scene.T_reference is not None:
            extras["T_reference"] = scene.T_reference
        self.ctx = Context(mesh, scene.material, self.dt, self.time,
                           frozenset(scene.physics), extras)
        self.fields = {cls.name: cls.from_scene(scene) for cls in field_classes()
                       if cls.name in scene.physics}
        for f in self.fields.values():
            f.bind(self.fields)
        self.store = FieldStore(mesh, self.fields, self.ctx)
        groups = scene.resolved_groups()
        self.substepper = None
        if scene.substep is not None:  # before the blocks build their forms (BDF2)
            self.substepper = Substepper(
                self.store, self.ctx, scene.substep, scene.dt, scene.time_step,
                [sym for f in groups[0] for sym in self.fields[f].symbols],
                sample=any(f.samples_substeps for f in self.fields.values()))
        bcs = [bc for f in self.fields.values() for bc in f.dirichlet_bcs(scene)]
        fixed = {}
        for f in self.fields.values():
            fixed.update(f.fixed_dofs(scene, self.store.spaces, mesh))
        self.compile = _compile_mode(scene.compile, self.store)
        self.ctx.extras["compile"] = self.compile  # (also of the damage history's psi_0)
        self.blocks = [Block([self.fields[f] for f in group], self.store, self.ctx, bcs, fixed,
                             scene.newton_options(group), compile=self.compile)
                       for group in groups]
        self.scheme = StaggeredScheme(self.blocks, self.store, scene.staggered)
        #: unknowns of the largest block: steps run threaded above ``threads.THREADED_NDOF``
        self.ndof_max = max(b.fes.ndof for b in self.blocks)
        if self.substepper is not None:
            self.substepper.attach(self.blocks[0], lambda symbols: self.check_bounds(symbols))
        self.step_predictor = self._attach_step_predictor()
        self.controller = StepController(scene.time_step, scene.dt)
        self.t = 0.0
        self.step_count = 0
        self.history: list[StepInfo] = []
        self.initialised = False  # initial conditions set (by initialise() or a checkpoint)

    # -- construction --------------------------------------------------------------------
    def _attach_step_predictor(self) -> StepPredictor:
        """The step predictor (``time_step.step_predictor``) of the unknowns of the
        ``Field.extrapolated`` fields outside a substepped block, attached to their blocks."""
        predictor = []
        if self.scene.time_step.step_predictor:
            for block in self.blocks:
                if not (self.substepper is not None and block is self.blocks[0]):
                    predictor += [s for f in block.fields if f.extrapolated for s in f.symbols]
        step_predictor = StepPredictor(self.store, self.dt, predictor)
        for block in self.blocks:
            symbols = tuple(sym for sym in block.symbols if sym in predictor)
            if symbols:
                block.predictor = lambda symbols=symbols: step_predictor.predict(symbols)
        return step_predictor

    # -- lifecycle -----------------------------------------------------------------------
    def initialise(self) -> None:
        """Set initial conditions (``Scene.initial``, else each field's defaults, e.g.
        T = T_m, phi = 1, d = 0) and t = 0."""
        s = self.scene
        for f in self.fields.values():
            for sym, default in f.initial_values(self.ctx).items():
                value = s.initial.get(sym, default)
                # nodal interpolation: Set()'s local L2 projection over/undershoots a steep
                # initial profile (phi_i of Case I on a coarse mesh: -0.16 .. 1.04)
                self.store.gf[sym].Interpolate(CoefficientFunction(value))
        for block in self.blocks:  # boundary data at t = 0 on the initial field
            block.load()
            target = block.dirichlet_target(0.0)
            if target is not None:
                block.gf.vec.FV().NumPy()[:] = np.where(
                    np.array(list(block.freedofs), dtype=bool), block.gf.vec.FV().NumPy(),
                    target)
                if not any(f.lifts_dirichlet for f in block.fields):  # else Newton lifts
                    block.unload()
        self.store.accept()
        self.t = 0.0
        self.time.Set(0.0)
        self.step_count = 0
        self.history = []
        self.controller.reset()
        if self.substepper is not None:
            self.substepper.reset()
        self.step_predictor.reset()
        self.initialised = True

    def steps(self):
        """Generator: advance one accepted step at a time until ``end_time``.

        The step length comes from :attr:`controller`; a failed step is undone and retried
        shorter, and every output time is hit exactly.
        """
        if not self.initialised:
            self.initialise()
        s, control = self.scene, self.controller
        targets = sorted(set(float(t) for t in s.output_times if t > 0) | {s.end_time})
        while self.t < s.end_time * (1 - 1e-12):
            next_target = next(t for t in targets if t > self.t * (1 + 1e-12) + 1e-300)
            step_dt = min(control.dt_next, next_target - self.t)
            if next_target - (self.t + step_dt) < 1e-9 * step_dt:
                step_dt = next_target - self.t
            retries = 0
            failures = []
            attempts = []
            if self.substepper is not None:
                self.substepper.start_step()
            wall0 = _time.perf_counter()  # (the step's wall includes its failed attempts)
            block_wall0 = {b.name: b.wall for b in self.blocks}
            while True:
                try:
                    report = self.try_step(step_dt)
                    change = control.change_ratio(
                        self.store, None if self.substepper is None
                        else self.substepper.step_start)
                    if control.overshoots(change, step_dt):
                        raise ConvergenceError(
                            f"change {change:.3g} x time_step.target_change", "step control")
                    break
                except ConvergenceError as err:
                    self.undo()
                    retries += 1
                    failures.append(f"dt = {step_dt:.4g} s: {err}")
                    attempts.append((step_dt, err))
                    step_dt = control.cut(step_dt)
                    if step_dt < control.dt_min:
                        raise SimulationError(stop_message(
                            self.step_count + 1, self.t, control.dt_min, attempts,
                            {b.name: b.symbols for b in self.blocks},
                            None if s.substep is None else self.blocks[0].name)) from err
            if self.substepper is not None:
                report.substep_retries = self.substepper.retries
                self.substepper.accept()
            report.block_wall = {b.name: b.wall - block_wall0[b.name] for b in self.blocks}
            self.step_predictor.accept(step_dt)  # this step's start: the older level
            self.store.accept()
            for f in self.fields.values():
                f.accept_step()
            self.t += step_dt
            self.step_count += 1
            control.accept(step_dt, retries, change)
            info = StepInfo(self.step_count, self.t, step_dt, report, retries, failures,
                            _time.perf_counter() - wall0)
            self.history.append(info)
            yield info

    def run(self, callback=None) -> list[StepInfo]:
        """Run to the end; ``callback(sim, info)`` after each step."""
        for info in self.steps():
            if callback is not None:
                callback(self, info)
        return self.history

    @property
    def threaded(self) -> bool:
        """Whether the steps run under NGSolve's TaskManager (:mod:`ngcryo.threads`)."""
        return self.ndof_max > threads.THREADED_NDOF

    def try_step(self, dt: float) -> StepReport:
        """Solve the step (t, t + dt) without accepting it (:meth:`undo` takes it back)."""
        with threads.step_threads(self.ndof_max):
            return self._solve_step(dt)

    def _solve_step(self, dt: float) -> StepReport:
        t_end = self.t + dt
        # modified Newton across steps: a block keeps its last factorization while its steps
        # decrease the residual (mechanics: 71 % fewer factorizations for 17 % more
        # iterations, Case I 24^2, 3 s). The substepped block instead starts every substep
        # from a fresh tangent (see Substepper)
        sub = None
        if self.substepper is not None:
            sub = self.substepper.advance(self.t, t_end, sample=self.step_count > 0)
        self.dt.Set(dt)
        self.time.Set(t_end)
        report = self.scheme.solve_step(t_end, start=0 if sub is None else 1)
        if sub is not None:
            name = self.blocks[0].name
            iterations, factorizations, count = sub
            report.newton_iterations[name] = iterations
            report.factorizations += factorizations
            report.block_factorizations[name] = factorizations
            report.substeps = count
        self.check_bounds()
        return report

    def undo(self) -> None:
        """Take back a step solved by :meth:`try_step`."""
        if self.substepper is not None:
            self.substepper.undo()
        self.store.restore()
        for block in self.blocks:
            block.refresh_tangent()  # the kept tangent may be of a diverged iterate
        for f in self.fields.values():
            f.restore_step()

    def check_bounds(self, symbols=None) -> None:
        """BoundsError (a ConvergenceError: the step is cut) on a non-finite unknown, a
        bounded unknown (``Field.bounds``: phi, d in [0, 1]) beyond ``scene.bounds_tol``, or
        a field's own test (``Field.check``: det F <= 0 at an integration point after a
        mechanics solve, a non-finite history H at full steps). ``symbols``: those of a
        substep (default all, a full step). The error carries the residual history of the
        block that produced the field."""
        tol = self.scene.bounds_tol
        checked = list(symbols or self.store.gf)
        for sym in checked:
            values = self.store.gf[sym].vec.FV().NumPy()
            # MPI: every rank raises or none (the reductions are collective)
            bad = int(gsum(self.mesh, float(np.sum(~np.isfinite(values)))))
            if bad:
                raise self._bounds_error(sym, f"{sym} has {bad} non-finite values of "
                                         f"{int(gsum(self.mesh, values.size))}")
            bounds = self.store.owner[sym].bounds.get(sym)
            if bounds is not None:
                lo = gmin(self.mesh, float(values.min(initial=np.inf)))
                hi = gmax(self.mesh, float(values.max(initial=-np.inf)))
                if lo < bounds[0] - tol or hi > bounds[1] + tol:
                    raise self._bounds_error(sym, f"{sym} left [{bounds[0]:g}, {bounds[1]:g}] "
                                             f"beyond bounds_tol = {tol}: min {lo:.4g}, "
                                             f"max {hi:.4g}")
        for f in self.fields.values():
            if set(f.symbols) & set(checked):
                failed = f.check(self.store, symbols is None)
                if failed is not None:
                    label, message, blamed = failed
                    raise self._bounds_error(label, message, blamed)

    def _bounds_error(self, sym: str, message: str, blamed: str | None = None) -> BoundsError:
        """BoundsError for ``sym``, naming and carrying the residuals of the block that
        solves ``blamed`` (default ``sym``)."""
        owner = blamed or sym
        block = next((b for b in self.blocks if owner in b.symbols), None)
        if block is None:
            return BoundsError(f"bounds: {message}", sym)
        return BoundsError(f"bounds ({block.name}): {message}", sym,
                           block.last_report.residuals)

    # -- quantities ----------------------------------------------------------------------
    def refresh_tangents(self) -> None:
        """Drop every block's kept factorization: the next solve of each assembles and
        factorizes its tangent afresh. A checkpoint cannot store a factorization, so a run
        resumed from one starts fresh; doing the same at the same step of the
        uninterrupted run makes the two identical (``ngcryo.case_runner``'s restart
        points)."""
        for block in self.blocks:
            block.refresh_tangent()

    def quantity(self, name: str):
        """Coefficient function of an output quantity: an unknown (``T``, ``phi``, ``u``,
        ``p``, ``d``) or a field's derived quantity (``Field.quantities``: ``P``,
        ``psi_el``, ``H``)."""
        if name in self.store.gf:
            return self.store.gf[name]
        for cls in field_classes():
            if name in cls.symbols or name in cls.quantities:
                f = self.fields.get(cls.name)
                if f is None:
                    raise ValueError(f"quantity {name!r} needs the inactive field "
                                     f"{cls.name!r}")
                if name not in f.quantities:
                    raise ValueError(f"quantity {name!r} is not solved in this scene")
                return f.quantity(name, self.store.state(), self.ctx)
        allowed = sorted(q for cls in field_classes() for q in (*cls.symbols, *cls.quantities))
        raise ValueError(f"quantity {name!r}: allowed {allowed}")

    def reaction_force(self, region: str, component: int) -> float:
        """Resultant of the traction on ``region`` in ``component`` [N/m in 2D, N in 3D].

        Computed as the internal virtual work of the mechanics residual against the P1 hat
        functions of the region's vertices (the discrete reaction, consistent with the
        equilibrium actually solved).
        """
        block = next(b for b in self.blocks if "u" in b.symbols)
        block.load()
        r = block.gf.vec.CreateVector()
        block.a.Apply(block.gf.vec, r)
        V = self.store.spaces["u"]
        rg = block.ranges[block.symbols.index("u")]
        vertices = {v.nr for el in self.mesh.Boundaries(region).Elements() for v in el.vertices}
        dofs = [V.GetDofNrs(NodeId(VERTEX, v))[component] for v in vertices]
        # MPI: r of Apply is distributed (each rank its elements' part): the sum of the
        # local parts over the ranks is the global sum, each shared dof counted once
        return float(gsum(self.mesh, float(np.sum(r.FV().NumPy()[rg][dofs]))))


def _compile_mode(mode: str, store) -> str:
    """``Scene.compile`` with ``"auto"`` resolved by the number of unknowns."""
    if mode != "auto":
        return mode
    from .parallel import is_parallel
    # MPI: the global count, so that every rank compiles the same way
    par = is_parallel(store.mesh)
    ndof = sum(space.ndofglobal if par else space.ndof for space in store.spaces.values())
    return "real" if ndof > AUTO_REAL_NDOF else "fast"


def _diameter(mesh) -> float:
    from .parallel import is_parallel, vertex_points
    pts = vertex_points(mesh)
    if not is_parallel(mesh):
        return float(math.sqrt(np.sum((pts.max(axis=0) - pts.min(axis=0)) ** 2)))
    # MPI: the global extent per coordinate (rank 0 holds no vertices)
    hi = [gmax(mesh, float(pts[:, k].max(initial=-np.inf))) for k in range(pts.shape[1])]
    lo = [gmin(mesh, float(pts[:, k].min(initial=np.inf))) for k in range(pts.shape[1])]
    return float(math.sqrt(sum((h - l) ** 2 for h, l in zip(hi, lo))))
