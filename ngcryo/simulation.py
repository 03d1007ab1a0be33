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
from ngsolve import (VERTEX, CoefficientFunction, Det, Grad, GridFunction, Id, Integrate,
                     NodeId, Parameter, TaskManager, ds)
from ngsolve.comp import IntegrationRuleSpace

from .diagnostics import stop_message
from .errors import BoundsError, ConvergenceError, SimulationError
from .physics.base import Context
from .physics.damage import DamageField
from .physics.freezing import FreezingField
from .physics.mechanics import MechanicsField
from .physics.thermal import ThermalField
from .scene import AUTO_REAL_NDOF, Scene
from .solvers.block import Block, DirichletBC
from .solvers.staggered import StaggeredScheme, StepReport
from .store import FieldStore
from .time_integration import (CHANGE_CONTROL_FLOOR, STEP_PREDICTED, StepController,
                               StepPredictor, Substepper)

__all__ = ["CHANGE_CONTROL_FLOOR", "Simulation", "StepInfo"]

THREADED_NDOF = 100_000  #: blocks above this size are assembled and factorized in parallel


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
        self.fields = self._make_fields()
        self.ctx.extras["fields"] = self.fields
        self.store = FieldStore(mesh, self.fields, self.ctx)
        groups = scene.resolved_groups()
        self.substepper = None
        if scene.substep is not None:  # before the blocks build their forms (BDF2)
            self.substepper = Substepper(
                self.store, self.ctx, scene.substep, scene.dt, scene.time_step,
                [sym for f in groups[0] for sym in self.fields[f].symbols],
                sample="damage" in self.fields)
        bcs = self._dirichlet_bcs()
        fixed = self._pinned_dofs()
        self.compile = _compile_mode(scene.compile, self.store)
        self.ctx.extras["compile"] = self.compile  # (also of the damage history's psi_0)
        self.blocks = [Block([self.fields[f] for f in group], self.store, self.ctx, bcs, fixed,
                             scene.newton_options(group), compile=self.compile,
                             lazy={s: tol for f in group
                                   for s, tol in scene.lazy.get(f, {}).items()
                                   if s in self.store.gf})
                       for group in groups]
        self.scheme = StaggeredScheme(self.blocks, self.store, scene.staggered)
        # NGSolve's TaskManager costs ~30 ms per entry: worth it only for large blocks
        self._threaded = max(b.fes.ndof for b in self.blocks) > THREADED_NDOF
        if self.substepper is not None:
            self.substepper.attach(self.blocks[0], lambda symbols: self.check_bounds(symbols))
        self.step_predictor = self._attach_step_predictor()
        self.controller = StepController(scene.time_step, scene.dt)
        self.t = 0.0
        self.step_count = 0
        self.history: list[StepInfo] = []
        self._det_F = None  # (GridFunction on an IntegrationRuleSpace, det F), see _inverted
        self.initialised = False  # initial conditions set (by initialise() or a checkpoint)

    # -- construction --------------------------------------------------------------------
    def _make_fields(self) -> dict:
        s = self.scene
        fields = {}
        if "thermal" in s.physics:
            fields["thermal"] = ThermalField(dirichlet="|".join(s.temperature),
                                             thermoelastic=s.thermoelastic)
        if "freezing" in s.physics:
            fields["freezing"] = FreezingField()
        if "mechanics" in s.physics:
            dim = self.mesh.dim
            regions = ["|".join(bc.region for bc in s.displacement if bc.component == k)
                       for k in range(dim)]
            fields["mechanics"] = MechanicsField(dim, s.displacement_order,
                                                 s.mechanics_formulation, tuple(regions),
                                                 history_energy=s.history_energy)
        if "damage" in s.physics:
            fields["damage"] = DamageField(history_order=2 * s.displacement_order)
        return fields

    def _dirichlet_bcs(self) -> list[DirichletBC]:
        s = self.scene
        bcs = [DirichletBC("T", region, value) for region, value in s.temperature.items()]
        bcs += [DirichletBC("u", bc.region, bc.value, bc.component) for bc in s.displacement]
        return bcs

    def _pinned_dofs(self) -> dict:
        if not self.scene.pins:
            return {}
        V = self.store.spaces["u"]
        pts = np.array([v.point for v in self.mesh.vertices])
        dofs = []
        for pin in self.scene.pins:
            vnr = int(np.argmin(np.sum((pts - np.array(pin.point)) ** 2, axis=1)))
            comp_dofs = V.GetDofNrs(NodeId(VERTEX, vnr))
            dofs += [comp_dofs[c] for c in pin.components]
        return {"u": dofs}

    def _attach_step_predictor(self) -> StepPredictor:
        """The step predictor (``time_step.step_predictor``) of the quasi-static blocks that
        solve mechanics, attached to them."""
        predictor = []
        if self.scene.time_step.step_predictor:
            for block in self.blocks:
                symbols = [sym for sym in block.symbols if sym in STEP_PREDICTED]
                if symbols and not (self.substepper is not None and block is self.blocks[0]):
                    predictor += symbols
        step_predictor = StepPredictor(self.store, self.dt, predictor)
        for block in self.blocks:
            symbols = tuple(sym for sym in block.symbols if sym in predictor)
            if symbols:
                block.predictor = lambda symbols=symbols: step_predictor.predict(symbols)
        return step_predictor

    # -- lifecycle -----------------------------------------------------------------------
    def initialise(self) -> None:
        """Set initial conditions (defaults T = T_m, phi = 1, d = 0) and t = 0."""
        s = self.scene
        defaults = {"T": s.material.thermal.T_m, "phi": 1.0, "d": 0.0}
        for sym, default in defaults.items():
            if sym in self.store.gf:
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
                if "u" not in block.symbols:  # displacements are lifted by Newton instead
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
                    lands = next_target - (self.t + step_dt) <= 1e-9 * step_dt
                    report = self.try_step(step_dt, force=lands)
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

    def try_step(self, dt: float, force: bool = False) -> StepReport:
        """Solve the step (t, t + dt) without accepting it (:meth:`undo` takes it back);
        ``force`` solves lazy blocks too (output instants)."""
        if self._threaded:
            with TaskManager():
                return self._solve_step(dt, force)
        return self._solve_step(dt, force)

    def _solve_step(self, dt: float, force: bool) -> StepReport:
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
        report = self.scheme.solve_step(t_end, force, start=0 if sub is None else 1)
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
            block.forget_inputs()
            block.refresh_tangent()  # the kept tangent may be of a diverged iterate
        for f in self.fields.values():
            f.restore_step()

    def check_bounds(self, symbols=None) -> None:
        """BoundsError (a ConvergenceError: the step is cut) on a non-finite unknown, phi or
        d beyond ``scene.bounds_tol`` of [0, 1], det F <= 0 at an integration point (after a
        mechanics solve), or a non-finite history H (full steps). The error carries the
        residual history of the block that produced the field."""
        tol = self.scene.bounds_tol
        checked = list(symbols or self.store.gf)
        for sym in checked:
            values = self.store.gf[sym].vec.FV().NumPy()
            if not np.all(np.isfinite(values)):
                raise self._bounds_error(sym, f"{sym} has {int(np.sum(~np.isfinite(values)))}"
                                         f" non-finite values of {values.size}")
            bounds = self.store.owner[sym].bounds.get(sym)
            if bounds is not None:
                lo, hi = float(values.min()), float(values.max())
                if lo < bounds[0] - tol or hi > bounds[1] + tol:
                    raise self._bounds_error(sym, f"{sym} left [{bounds[0]:g}, {bounds[1]:g}] "
                                             f"beyond bounds_tol = {tol}: min {lo:.4g}, "
                                             f"max {hi:.4g}")
        if "u" in checked:
            bad, total, lowest = self._inverted()
            if bad:
                raise self._bounds_error("u", f"u: det(I + grad u) <= 0 at {bad} of {total} "
                                         f"integration points (min {lowest:.3g}): inverted "
                                         "elements")
        if symbols is None and "damage" in self.fields:
            h = self.fields["damage"].history.vec.FV().NumPy()
            if not np.all(np.isfinite(h)):
                raise self._bounds_error("H", f"the damage history H has "
                                         f"{int(np.sum(~np.isfinite(h)))} non-finite values "
                                         f"of {h.size} (integration points)")

    def _bounds_error(self, sym: str, message: str) -> BoundsError:
        """BoundsError for ``sym``, naming and carrying the residuals of its block (H: the
        mechanics block, whose state defines it)."""
        owner = "u" if sym == "H" else sym
        block = next((b for b in self.blocks if owner in b.symbols), None)
        if block is None:
            return BoundsError(f"bounds: {message}", sym)
        return BoundsError(f"bounds ({block.name}): {message}", sym,
                           block.last_report.residuals)

    def _inverted(self) -> tuple[int, int, float]:
        """(integration points with det F <= 0 or NaN, points, smallest det F).

        det F = det(I + grad u) is interpolated on the damage history's
        IntegrationRuleSpace (order 2 x displacement order), or on one of that order
        without damage."""
        if self._det_F is None:
            space = (self.fields["damage"].history.space if "damage" in self.fields else
                     IntegrationRuleSpace(self.mesh, order=2 * self.scene.displacement_order))
            J = Det(Id(self.mesh.dim) + Grad(self.store.gf["u"]))
            self._det_F = (GridFunction(space), J.Compile())
        work, J = self._det_F
        work.Interpolate(J)
        values = work.vec.FV().NumPy()
        bad = ~(values > 0.0)  # NaN counts as inverted
        finite = values[np.isfinite(values)]
        return int(np.sum(bad)), values.size, float(np.min(finite, initial=np.inf))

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
        """Coefficient function of an output quantity (see ``scene.OUTPUTS``)."""
        from .scene import OUTPUTS

        if name not in OUTPUTS:
            raise ValueError(f"quantity {name!r}: allowed {sorted(OUTPUTS)}")
        if OUTPUTS[name] not in self.fields:
            raise ValueError(f"quantity {name!r} needs the inactive field {OUTPUTS[name]!r}")
        if name in self.store.gf:
            return self.store.gf[name]
        state = self.store.state()
        mech = self.fields["mechanics"]
        if name == "P":
            return mech.first_piola(state, self.ctx)
        if name == "psi_el":
            return mech.stored_energy(state, self.ctx)
        if name == "H":
            return self.fields["damage"].history
        raise ValueError(name)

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
        return float(np.sum(r.FV().NumPy()[rg][dofs]))

    def boundary_mean(self, name: str, region: str):
        """Mean of a scalar quantity over a boundary region."""
        cf = self.quantity(name)
        bnd = self.mesh.Boundaries(region)
        return Integrate(cf * ds(definedon=bnd), self.mesh) / Integrate(
            1.0 * ds(definedon=bnd), self.mesh)


def _compile_mode(mode: str, store) -> str:
    """``Scene.compile`` with ``"auto"`` resolved by the number of unknowns."""
    if mode != "auto":
        return mode
    ndof = sum(space.ndof for space in store.spaces.values())
    return "real" if ndof > AUTO_REAL_NDOF else "fast"


def _diameter(mesh) -> float:
    pts = np.array([v.point for v in mesh.vertices])
    return float(math.sqrt(np.sum((pts.max(axis=0) - pts.min(axis=0)) ** 2)))
