"""Run a scene: build the active fields, then step in time with the staggered scheme.

Lifecycle (FESTIM/dream_solver style)::

    sim = Simulation(scene)      # validates the scene, builds spaces and forms once
    sim.initialise()             # initial conditions, t = 0
    for step in sim.steps():     # one accepted time step per iteration
        ...                      # probe, plot, stop early
    # or: sim.run() -> list of StepInfo

Backward Euler in time. A failed step (Newton or staggered divergence, NaN, phi or d out of
[0, 1] beyond ``scene.bounds_tol``, an inverted element or a non-finite damage history) is
undone and retried with a smaller step; the step grows back after easy steps, never beyond
``scene.dt``, and always lands on the output times. Below ``dt_min`` the run stops with a
``SimulationError`` whose message lists every retry's residuals and a remedy
(``ngcryo.diagnostics``).

Multirate (``scene.substep``): the first block (e.g. heat + freezing, whose Newton needs
steps of ~0.01 s in the representative cases) runs its own adaptive backward-Euler substeps
inside each step; the later, quasi-static blocks are solved once per step.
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

__all__ = ["Simulation", "StepInfo"]

THREADED_NDOF = 100_000  #: blocks above this size are assembled and factorized in parallel
#: the damage step control's floor, as a fraction of the largest step: a step that overshoots
#: its ``target_change`` is redone shorter down to it, and the control shrinks none below it
CHANGE_CONTROL_FLOOR = 1.0 / 64.0
#: symbols extrapolated across steps by ``TimeStepOptions.step_predictor`` (not d: it is
#: driven by its history and bounded)
STEP_PREDICTED = ("u", "p")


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
        self._bdf2 = scene.time_step.substep_scheme == "bdf2"
        if self._bdf2:  # before the blocks build their forms
            self.store.enable_two_step([sym for f in scene.resolved_groups()[0]
                                        for sym in self.fields[f].symbols])
        bcs = self._dirichlet_bcs()
        fixed = self._pinned_dofs()
        self.compile = _compile_mode(scene.compile, self.store)
        self.ctx.extras["compile"] = self.compile  # (also of the damage history's psi_0)
        self.blocks = [Block([self.fields[f] for f in group], self.store, self.ctx, bcs, fixed,
                             scene.newton_options(group), compile=self.compile,
                             lazy={s: tol for f in group
                                   for s, tol in scene.lazy.get(f, {}).items()
                                   if s in self.store.gf})
                       for group in scene.resolved_groups()]
        self.scheme = StaggeredScheme(self.blocks, self.store, scene.staggered)
        # NGSolve's TaskManager costs ~30 ms per entry: worth it only for large blocks
        self._threaded = max(b.fes.ndof for b in self.blocks) > THREADED_NDOF
        self.t = 0.0
        self.step_count = 0
        self.history: list[StepInfo] = []
        self._step_start = None
        self._det_F = None  # (GridFunction on an IntegrationRuleSpace, det F), see _inverted
        self._substep_retries = 0  # failed (T, phi) substeps in the current step
        self._substep_pending = None  # last two substep lengths of a try (error control)
        self.substep_last = None  # of the last accepted step (see _substeps)
        self._substep_carry = None  # the state before that substep, {symbol: vector}
        self.substep_last2 = None  # the substep before it (BDF2's error estimate)
        self._substep_carry2 = None  # the state before that one
        self._substep_before2 = None  # the level before _substep_before within a step
        # time_step.step_predictor: the mechanics symbols of the quasi-static blocks, their
        # state at the start of the last accepted step and its length (checkpointed)
        self._step_predicted = self._attach_step_predictor()
        self._step_carry = None
        self.step_last = None
        self._initialised = False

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

    def _attach_step_predictor(self) -> tuple:
        """Give the quasi-static blocks that solve mechanics the step predictor
        (``time_step.step_predictor``); returns the predicted symbols."""
        if not self.scene.time_step.step_predictor:
            return ()
        substepped = self.blocks[0] if self.scene.substep is not None else None
        predicted = []
        for block in self.blocks:
            symbols = [sym for sym in block.symbols if sym in STEP_PREDICTED]
            if symbols and block is not substepped:
                block.predictor = lambda symbols=tuple(symbols): self._predict_step(symbols)
                predicted += symbols
        return tuple(predicted)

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
        self.dt_next = s.dt * s.time_step.first_step_fraction
        self.easy_steps = 0
        self.substep_next = s.substep
        self.substep_last = None  # length of the last accepted substep (error control)
        self._substep_carry = None  # the state before it, {symbol: vector}
        self.substep_last2 = None  # the substep before it (BDF2's error estimate)
        self._substep_carry2 = None
        self._step_carry = None
        self.step_last = None
        self._initialised = True

    def steps(self):
        """Generator: advance one accepted step at a time until ``end_time``.

        The step controller's state (``dt_next``, ``easy_steps``) lives on the simulation,
        so that a checkpoint restores it with the fields.
        """
        if not self._initialised:
            self.initialise()
        s = self.scene
        dt_max = s.dt
        dt_min = s.time_step.dt_min or dt_max / 1024.0
        floor = dt_max * CHANGE_CONTROL_FLOOR  # the shortest step the change control redoes
        targets = sorted(set(float(t) for t in s.output_times if t > 0) | {s.end_time})
        while self.t < s.end_time * (1 - 1e-12):
            next_target = next(t for t in targets if t > self.t * (1 + 1e-12) + 1e-300)
            step_dt = min(self.dt_next, next_target - self.t)
            if next_target - (self.t + step_dt) < 1e-9 * step_dt:
                step_dt = next_target - self.t
            retries = 0
            failures = []
            attempts = []
            self._substep_retries = 0
            wall0 = _time.perf_counter()  # (the step's wall includes its failed attempts)
            block_wall0 = {b.name: b.wall for b in self.blocks}
            while True:
                try:
                    lands = next_target - (self.t + step_dt) <= 1e-9 * step_dt
                    report = self._try_step(step_dt, force=lands)
                    change = self._change_ratio()
                    # redo a step that overshot its target, down to dt_max / 64: the
                    # initial jump of d (the frozen layer of the initial data) is thereby
                    # taken with a short step -- H is a maximum over time and the response
                    # right after t = 0 its largest (a coarse first step loses 15 % of d in
                    # Case I) -- while a crack that runs at fixed load (unstable growth,
                    # Case IV) is accepted rather than cut forever
                    if change > 2.0 and step_dt * s.time_step.cutback >= max(dt_min, floor):
                        raise ConvergenceError(
                            f"change {change:.3g} x time_step.target_change", "step control")
                    break
                except ConvergenceError as err:
                    self._undo()
                    retries += 1
                    failures.append(f"dt = {step_dt:.4g} s: {err}")
                    attempts.append((step_dt, err))
                    step_dt *= s.time_step.cutback
                    self.easy_steps = 0
                    if step_dt < dt_min:
                        raise SimulationError(stop_message(
                            self.step_count + 1, self.t, dt_min, attempts,
                            {b.name: b.symbols for b in self.blocks},
                            None if s.substep is None else self.blocks[0].name)) from err
            report.substep_retries = self._substep_retries
            report.block_wall = {b.name: b.wall - block_wall0[b.name] for b in self.blocks}
            if self._substep_pending is not None:  # the substep history of error control
                self._commit_substep_history()
            if self._step_predicted:  # this step's start, the predictor's older level
                self._step_carry = self._carry(self._step_carry, {
                    sym: self.store.gf_old[sym].vec for sym in self._step_predicted})
                self.step_last = step_dt
            self.store.accept()
            if "damage" in self.fields:
                self.fields["damage"].accept_history()
            self.t += step_dt
            self.step_count += 1
            self._control_step(step_dt, retries, change, dt_max)
            info = StepInfo(self.step_count, self.t, step_dt, report, retries, failures,
                            _time.perf_counter() - wall0)
            self.history.append(info)
            yield info

    def _change_ratio(self) -> float:
        """Largest (nodal change in this step / ``time_step.target_change``); 0 if unset.

        A symbol of the substepped block is measured from the step's start (its ``gf_old``
        holds only the last substep's start): ``{"phi": 0.2}`` limits how far the front
        moves within one step of the quasi-static blocks."""
        ratio = 0.0
        start = self._step_start or {}
        for sym, target in self.scene.time_step.target_change.items():
            if sym in self.store.gf:
                old = start[sym] if sym in start else self.store.gf_old[sym].vec
                diff = self.store.gf[sym].vec.FV().NumPy() - old.FV().NumPy()
                ratio = max(ratio, float(np.max(np.abs(diff), initial=0.0)) / target)
        return ratio

    def _control_step(self, dt: float, retries: int, change: float, dt_max: float):
        """Next step size.

        Without ``target_change``: keep a cut-back step, regrow by ``growth`` after
        ``grow_after`` easy steps. With it: scale the step by 0.9 target / change, limited to
        [cutback, growth] (and to the step that just succeeded after a retry), and not below
        dt_max / 64 (damage that grows at fixed load is not slowed by shorter steps).
        """
        ts = self.scene.time_step
        if ts.target_change:
            factor = ts.growth if change == 0.0 else min(ts.growth, max(ts.cutback,
                                                                         0.9 / change))
            if retries:
                factor = min(factor, 1.0)
            # the damage control does not shrink the step below dt_max / 64 (see steps())
            self.dt_next = min(max(dt * factor, min(dt, dt_max * CHANGE_CONTROL_FLOOR)),
                               dt_max)
            return
        if retries:
            self.dt_next = dt
        self.easy_steps = self.easy_steps + 1 if retries == 0 else 0
        if self.easy_steps >= ts.grow_after and self.dt_next < dt_max:
            self.dt_next = min(self.dt_next * ts.growth, dt_max)
            self.easy_steps = 0

    def run(self, callback=None) -> list[StepInfo]:
        """Run to the end; ``callback(sim, info)`` after each step."""
        for info in self.steps():
            if callback is not None:
                callback(self, info)
        return self.history

    def _try_step(self, dt: float, force: bool = False) -> StepReport:
        """One backward-Euler step; ``force`` solves lazy blocks too (output instants)."""
        if self._threaded:
            with TaskManager():
                return self._solve_step(dt, force)
        return self._solve_step(dt, force)

    def _solve_step(self, dt: float, force: bool) -> StepReport:
        t_end = self.t + dt
        # modified Newton across steps: a block keeps its last factorization while its steps
        # decrease the residual (mechanics: 71 % fewer factorizations for 17 % more
        # iterations, Case I 24^2, 3 s). The substepped (T, phi) block instead starts every
        # substep from a fresh tangent, because its substep sizes follow from its Newton
        # counts (see _substeps): they then depend only on the state at the step's start, so
        # a resumed run takes the same substeps; the quasi-static blocks' iterates agree
        # with the uninterrupted run to the Newton and staggered tolerances
        sub = None
        if self.scene.substep is not None:
            sub = self._substeps(self.t, t_end)
        self.dt.Set(dt)
        self.time.Set(t_end)
        report = self.scheme.solve_step(t_end, force, start=0 if sub is None else 1)
        if sub is not None:
            name, iterations, factorizations, count = sub
            report.newton_iterations[name] = iterations
            report.factorizations += factorizations
            report.block_factorizations[name] = factorizations
            report.substeps = count
        self._check_bounds()
        return report

    def _substeps(self, t0: float, t1: float):
        """Integrate the first block from t0 to t1 by adaptive substeps (``scene.substep``).

        The substep grows by ``time_step.growth`` after a solve of at most 4 Newton
        iterations, shrinks by 0.7 after more than 8 (unless ``time_step.adapt_substeps`` is
        False: then it grows after every solve), starts from the predictor
        (``time_step.predictor``, :meth:`_predict`), and is cut by ``time_step.cutback``
        on failure (counted in ``_substep_retries``, the step report's ``substep_retries``);
        below ``substep / 1024`` the whole step fails (and is cut).

        With ``time_step.substep_tolerance`` a substep may also grow beyond
        ``scene.substep``, up to ``time_step.substep_max`` (default the step), while the
        local error of backward Euler allows it: the error is estimated from the linear
        extrapolation of the last two substeps (of this step, or the last step's last ones,
        kept in ``substep_last`` and ``_substep_carry`` and checkpointed;
        :meth:`_substep_error`), the next length is ``h * clamp(0.9 / sqrt(err), cutback,
        growth)`` but not below ``scene.substep`` (nor above the Newton rule's), and a
        substep longer than ``scene.substep`` whose estimate exceeds its tolerance is redone
        shorter (a retry). Up to ``scene.substep`` the lengths are those without error
        control: it only lengthens substeps where the solution has become smooth in time
        (Case I once frozen through).

        ``time_step.substep_scheme = "bdf2"``: each substep is BDF2 on the last two levels
        (:meth:`_set_time_level`), the first of a run backward Euler; the level before the
        step's first substep is the last step's last (``_substep_carry``, checkpointed). Its
        error is estimated from the quadratic extrapolation of the last three levels (the
        one before kept in ``substep_last2`` and ``_substep_carry2``), the next length is
        ``h * clamp(0.9 err^(-1/3), cutback, growth)``; until three levels exist, backward
        Euler's estimate, an upper bound of BDF2's error where the solution is smooth.

        ``time_step.sample_history``: the state after every substep but the last (and, with
        ``samples_per_substep`` m > 1, at m - 1 instants inside each, :meth:`_sample_substep`)
        is kept in ``ctx.extras["history_samples"]`` as (fraction of the step, {symbol:
        values}) for the damage history (``DamageField.update_history``).
        """
        s, ts = self.scene, self.scene.time_step
        block = self.blocks[0]
        symbols = block.symbols
        tolerance = ts.substep_tolerance
        history = bool(tolerance) or self._bdf2  # the last substep carried across steps
        base = s.substep  # the largest substep without error control
        cap = (ts.substep_max or s.dt) if tolerance else base
        if self._step_start is None:
            self._step_start = {sym: self.store.gf_old[sym].vec.CreateVector()
                                for sym in symbols}
            self._substep_before = {sym: self.store.gf_old[sym].vec.CreateVector()
                                    for sym in symbols}
        for sym in symbols:  # the step's start, for _undo (gf_old moves with the substeps)
            self._step_start[sym].data = self.store.gf_old[sym].vec
        # (not in the first step: u at t = 0 is not in equilibrium with the initial state)
        samples = ([] if ts.sample_history and "damage" in self.fields and self.step_count
                   else None)
        self.ctx.extras["history_samples"] = samples  # states inside the step, for H
        h = min(self.substep_next, cap)
        tau, count, iterations, factorizations = t0, 0, 0, 0
        h_prev = None  # length of the last accepted substep (of this step, or see below)
        h_prev2 = None  # of the one before (BDF2's error estimate)
        second = self._bdf2 and bool(tolerance)  # keep the level before _substep_before
        if second and self._substep_before2 is None:
            self._substep_before2 = {sym: self.store.gf_old[sym].vec.CreateVector()
                                     for sym in symbols}
        if history and self.substep_last is not None:  # the last step's last substep
            h_prev = self.substep_last
            for sym in symbols:
                self._substep_before[sym].data = self._substep_carry[sym]
            if second and self.substep_last2 is not None and self._substep_carry2:
                h_prev2 = self.substep_last2
                for sym in symbols:
                    self._substep_before2[sym].data = self._substep_carry2[sym]
        elif tolerance:  # no estimate without an earlier substep
            h = min(h, base)
        while tau < t1 - 1e-12 * max(t1, 1.0):
            left = t1 - tau
            h_try = left / math.ceil(left / h - 1e-9)  # equal substeps up to t1
            self._set_time_level(symbols, h_try, h_prev)
            self.time.Set(tau + h_try)
            block.refresh_tangent()  # fresh tangent per substep (see above)
            if h_prev is not None and s.time_step.predictor:
                self._predict(symbols, h_try, h_prev,
                              h_prev2 if ts.predictor_order == 2 else None)
            err = None
            try:
                rep = block.solve(tau + h_try, first_pass=True, force=True)
                iterations += rep.iterations  # (also of a substep redone for its error)
                factorizations += rep.factorizations
                self._check_bounds(symbols)
                err, order = (self._substep_error(symbols, h_try, h_prev, h_prev2)
                              if tolerance and h_prev is not None else (None, 1))
                if err is not None and err > 1.0 and h_try > base * (1 + 1e-9):
                    raise ConvergenceError(
                        f"estimated time error {err:.3g} x time_step.substep_tolerance",
                        block.name)
            except ConvergenceError as err_info:
                self._substep_retries += 1
                for sym in symbols:
                    self.store.gf[sym].vec.data = self.store.gf_old[sym].vec
                if err is not None and err > 1.0:  # the error rule's length
                    h = max(base, h_try * self._error_factor(err, order))
                else:
                    h = h_try * ts.cutback
                if h < base / 1024.0:
                    raise ConvergenceError(
                        f"substeps of {block.name} cut below {base / 1024:.3g} s at "
                        f"t = {tau:.6g} s: {err_info}", block.name,
                        err_info.history) from err_info
                continue
            if samples is not None:
                self._sample_substep(samples, symbols, tau, h_try, t0, t1)
            for sym in symbols:
                if second:
                    self._substep_before2[sym].data = self._substep_before[sym]
                if s.time_step.predictor or history:
                    self._substep_before[sym].data = self.store.gf_old[sym].vec
                self.store.gf_old[sym].vec.data = self.store.gf[sym].vec
            h_prev2 = h_prev if second else None
            h_prev = h_try
            tau += h_try
            count += 1
            if rep.iterations <= 4 or not ts.adapt_substeps:
                h = min(max(h, h_try) * ts.growth, cap)
            elif rep.iterations > 8:
                h = 0.7 * h_try
            if tolerance:  # beyond base only as far as the error estimate allows
                h = min(h, base if err is None else
                        max(base, h_try * self._error_factor(err, order)))
        self.substep_next = h
        if history:
            self._substep_pending = (h_prev, h_prev2)
        self._set_time_level(symbols, t1 - t0, None)  # the quasi-static blocks' step
        return block.name, iterations, factorizations, count

    def _sample_substep(self, samples, symbols, tau, h, t0, t1) -> None:
        """Append the history samples of the accepted substep (tau, tau + h) of the step
        (t0, t1): ``time_step.samples_per_substep`` equally spaced instants ending at its
        end, T and phi linear in time between gf_old (its start) and gf (its end); the
        step's end is left out (the step's own solution)."""
        m = self.scene.time_step.samples_per_substep
        for k in range(1, m + 1):
            t = tau + h * k / m
            if t >= t1 - 1e-12 * max(t1, 1.0):
                break
            w = k / m
            samples.append(((t - t0) / (t1 - t0), {
                sym: (self.store.gf[sym].vec.FV().NumPy().copy() if k == m else
                      (1 - w) * self.store.gf_old[sym].vec.FV().NumPy()
                      + w * self.store.gf[sym].vec.FV().NumPy())
                for sym in symbols}))

    def _set_time_level(self, symbols, h: float, h_prev: float | None) -> None:
        """Step parameters of a substep of length ``h`` after one of ``h_prev`` (None: no
        earlier level, backward Euler). Backward Euler: dt = h. BDF2
        (``time_step.substep_scheme``, :class:`~ngcryo.physics.base.TwoStepState`):
        omega = h / h_prev, a0 = (1 + 2 omega)/(1 + omega), dt = h / a0, old level
        (1 + omega)/a0 w_n - omega^2/((1 + omega) a0) w_{n-1}, with w_{n-1} the state
        before the last substep (``_substep_before``)."""
        if not self._bdf2:
            self.dt.Set(h)
            return
        c_now, c_before = self.store.two_step
        if h_prev is None:
            self.dt.Set(h)
            c_now.Set(1.0)
            c_before.Set(0.0)
            return
        omega = h / h_prev
        a0 = (1.0 + 2.0 * omega) / (1.0 + omega)
        self.dt.Set(h / a0)
        c_now.Set((1.0 + omega) / a0)
        c_before.Set(omega * omega / ((1.0 + omega) * a0))
        for sym in symbols:
            self.store.gf_before_old[sym].vec.data = self._substep_before[sym]

    def _error_factor(self, err: float, order: int = 1) -> float:
        """Next / current substep length from an error estimate (per unit tolerance) of a
        method of ``order``: 0.9 err^(-1/(order + 1)), within [cutback, growth]."""
        ts = self.scene.time_step
        return min(ts.growth, max(ts.cutback,
                                  0.9 * max(err, 1e-12) ** (-1.0 / (order + 1))))

    def _substep_error(self, symbols, h: float, h_prev: float,
                       h_prev2: float | None = None) -> tuple[float, int]:
        """Largest estimated local error of the substep just solved, per unit of
        ``time_step.substep_tolerance``, and the order of the scheme it assumes.

        Backward Euler (and BDF2 while fewer than three earlier levels exist): with the
        linear extrapolation ``w_p = w_n + (h / h_prev) (w_n - w_{n-1})``, Taylor expansion
        gives ``w - w_p = h (h + h_prev) w^(2) / 2`` and ``w_BE - w = h^2 w^(2) / 2`` at
        t_{n+1}, so the error is ``h / (2 h + h_prev) (w_BE - w_p)``; order 1.

        BDF2 with ``h_prev2`` (Milne's device): the quadratic extrapolation ``w_q`` of
        w_n, w_{n-1}, w_{n-2} misses by ``w - w_q = A w^(3)``, ``A = h (h + h_prev)
        (h + h_prev + h_prev2) / 6``, and variable-step BDF2's local error is
        ``w_BDF2 - w = B w^(3)``, ``B = h^2 (h + h_prev)^2 / (6 (2 h + h_prev))`` (2 h^3 / 9
        for equal substeps), so the error is ``B / (A + B) (w_BDF2 - w_q)``; order 2.
        Maximum over the nodes, per symbol."""
        if h_prev2 is not None:
            h1, h2 = h_prev, h_prev2
            weights = ((h + h1) * (h + h1 + h2) / (h1 * (h1 + h2)),
                       -h * (h + h1 + h2) / (h1 * h2), h * (h + h1) / ((h1 + h2) * h2))
            a = h * (h + h1) * (h + h1 + h2) / 6.0
            b = h * h * (h + h1) ** 2 / (6.0 * (2.0 * h + h1))
            factor, order = b / (a + b), 2
        else:
            ratio = h / h_prev
            weights = (1.0 + ratio, -ratio)
            factor, order = ratio / (2.0 * ratio + 1.0), 1
        worst = 0.0
        for sym, tol in self.scene.time_step.substep_tolerance.items():
            levels = (self.store.gf_old[sym].vec, self._substep_before[sym],
                      *((self._substep_before2[sym],) if order == 2 else ()))
            guess = sum(c * v.FV().NumPy() for c, v in zip(weights, levels))
            new = self.store.gf[sym].vec.FV().NumPy()
            estimate = factor * float(np.max(np.abs(new - guess), initial=0.0))
            worst = max(worst, estimate / tol)
        return worst, order

    def _commit_substep_history(self) -> None:
        """After an accepted step: keep its last substep's length and the state before it,
        from which the next step's first substep estimates its error (checkpointed), and for
        BDF2's estimate the substep and state before those."""
        self.substep_last, self.substep_last2 = self._substep_pending
        self._substep_carry = self._carry(self._substep_carry, self._substep_before)
        if self.substep_last2 is not None:
            self._substep_carry2 = self._carry(self._substep_carry2, self._substep_before2)
        self._substep_pending = None

    def _carry(self, carry: dict | None, source: dict) -> dict:
        """``carry`` (allocated on first use) set to a copy of the vectors of ``source``."""
        if carry is None:
            carry = {sym: vec.CreateVector() for sym, vec in source.items()}
        for sym, vec in carry.items():
            vec.data = source[sym]
        return carry

    def _predict_step(self, symbols) -> None:
        """Initial guess of a quasi-static block's first pass (``time_step.step_predictor``):
        ``w = w_n + (dt / dt_prev)(w_n - w_{n-1})`` for ``symbols`` from the last two
        accepted levels; nothing before two levels exist."""
        if self._step_carry is None or not self.step_last:
            return
        ratio = self.dt.Get() / self.step_last
        for sym in symbols:
            now = self.store.gf_old[sym].vec.FV().NumPy()
            before = self._step_carry[sym].FV().NumPy()
            self.store.gf[sym].vec.FV().NumPy()[:] = now + ratio * (now - before)

    def _predict(self, symbols, h: float, h_prev: float, h_prev2: float | None) -> None:
        """Initial guess of a substep of length ``h``: the extrapolation of the last levels,
        linear from the last two, ``w = w_n + (h / h_prev)(w_n - w_{n-1})``, or, with
        ``h_prev2`` (``time_step.predictor_order = 2`` and three levels kept: BDF2 with error
        control), the quadratic through the last three (Lagrange weights at t_n + h of the
        nodes t_n, t_n - h_prev, t_n - h_prev - h_prev2); phase fields clipped to [0, 1].
        The levels are those the error control carries (checkpointed), so a resumed run
        repeats the uninterrupted one."""
        if h_prev2 is None:
            weights = (1.0 + h / h_prev, -h / h_prev, 0.0)
        else:
            h1, h2 = h_prev, h_prev2
            weights = ((h + h1) * (h + h1 + h2) / (h1 * (h1 + h2)),
                       -h * (h + h1 + h2) / (h1 * h2),
                       h * (h + h1) / ((h1 + h2) * h2))
        for sym in symbols:
            guess = (weights[0] * self.store.gf_old[sym].vec.FV().NumPy()
                     + weights[1] * self._substep_before[sym].FV().NumPy())
            if h_prev2 is not None:
                guess += weights[2] * self._substep_before2[sym].FV().NumPy()
            if sym in ("phi", "d"):
                np.clip(guess, 0.0, 1.0, out=guess)
            self.store.gf[sym].vec.FV().NumPy()[:] = guess

    def _undo(self) -> None:
        if self.scene.substep is not None and self._step_start is not None:
            for sym, vec in self._step_start.items():
                self.store.gf_old[sym].vec.data = vec
        self.store.restore()
        for block in self.blocks:
            block.forget_inputs()
            block.refresh_tangent()  # the kept tangent may be of a diverged iterate
        if "damage" in self.fields:
            self.fields["damage"].restore_history()

    def _check_bounds(self, symbols=None) -> None:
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
            if sym in ("phi", "d"):
                lo, hi = float(values.min()), float(values.max())
                if lo < -tol or hi > 1 + tol:
                    raise self._bounds_error(sym, f"{sym} left [0, 1] beyond bounds_tol = "
                                             f"{tol}: min {lo:.4g}, max {hi:.4g}")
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
