"""Time integration as objects: the substeps of the first block, the mechanics step
predictor and the step-size control.

Each object holds the state that decides later steps and returns it from ``state_dict()``
(floats, ints, None and numpy arrays; ``ngcryo.checkpoint`` stores it) and takes it back in
``load_state_dict()``, so that a resumed run repeats the uninterrupted one.

* :class:`Substepper`: the multirate substeps of the first block, e.g. (T, phi) (paper §4.1,
  the staggered scheme, with the heat and Allen--Cahn equations integrated by their own
  substeps inside each step of the quasi-static blocks): variable-step BDF2 (default) or
  backward Euler, their local-error estimate, the predictor of a substep's initial guess
  and the history samples inside a step.
* :class:`StepPredictor`: the initial guess of (u, p) of a step from the last two steps.
* :class:`StepController`: the length of the next step: cut back on failure, regrow after
  easy steps, or sized by a wanted change per step (``TimeStepOptions.target_change``).
"""

from __future__ import annotations

import math

import numpy as np

from .parallel import gmax

from .errors import ConvergenceError

__all__ = ["CHANGE_CONTROL_FLOOR", "StepController", "StepPredictor", "Substepper",
           "bdf2_coefficients", "extrapolation_weights"]

#: the damage step control's floor, as a fraction of the largest step: a step that overshoots
#: its ``target_change`` is redone shorter down to it, and the control shrinks none below it
CHANGE_CONTROL_FLOOR = 1.0 / 64.0


def bdf2_coefficients(h: float, h_prev: float) -> tuple[float, float, float]:
    """(dt, c_now, c_before) of a variable-step BDF2 substep of length ``h`` after one of
    ``h_prev``: omega = h / h_prev, a0 = (1 + 2 omega)/(1 + omega), dt = h / a0, old level
    c_now w_n - c_before w_{n-1} with c_now = (1 + omega)/a0, c_before = omega^2/((1 +
    omega) a0) (:class:`~ngcryo.physics.base.TwoStepState`)."""
    omega = h / h_prev
    a0 = (1.0 + 2.0 * omega) / (1.0 + omega)
    return h / a0, (1.0 + omega) / a0, omega * omega / ((1.0 + omega) * a0)


def extrapolation_weights(h: float, h_prev: float, h_prev2: float | None = None) -> tuple:
    """Weights of w_n, w_{n-1} (and w_{n-2}) of the polynomial through the last levels at
    t_n + h: linear from two levels, ``(1 + h/h_prev, -h/h_prev)``; with ``h_prev2``
    quadratic (Lagrange weights of the nodes t_n, t_n - h_prev, t_n - h_prev - h_prev2)."""
    if h_prev2 is None:
        return (1.0 + h / h_prev, -h / h_prev)
    h1, h2 = h_prev, h_prev2
    return ((h + h1) * (h + h1 + h2) / (h1 * (h1 + h2)), -h * (h + h1 + h2) / (h1 * h2),
            h * (h + h1) / ((h1 + h2) * h2))


def _copy(carry: dict | None, source: dict) -> dict:
    """``carry`` (allocated on first use) set to a copy of the vectors of ``source``."""
    if carry is None:
        carry = {sym: vec.CreateVector() for sym, vec in source.items()}
    for sym, vec in carry.items():
        vec.data = source[sym]
    return carry


def _arrays(prefix: str, vectors: dict | None) -> dict:
    return {f"{prefix}/{sym}": vec.FV().NumPy().copy() for sym, vec in (vectors or {}).items()}


def _vectors(prefix: str, state: dict, like: dict) -> dict | None:
    """{symbol: vector} from the arrays ``prefix/<sym>`` of ``state`` (None if none)."""
    out = {}
    for key, values in state.items():
        if key.startswith(prefix + "/"):
            sym = key[len(prefix) + 1:]
            vec = like[sym].vec.CreateVector()
            vec.FV().NumPy()[:] = values
            out[sym] = vec
    return out or None


class Substepper:
    """Adaptive substeps of the first block over each step (``Scene.substep``).

    The substep grows by ``time_step.growth`` after a solve of at most 4 Newton
    iterations, shrinks by 0.7 after more than 8 (unless ``time_step.adapt_substeps`` is
    False: then it grows after every solve), starts from the predictor
    (``time_step.predictor``, :meth:`predict`), and is cut by ``time_step.cutback`` on
    failure (counted in ``retries``, the step report's ``substep_retries``); below
    ``substep / 1024`` the whole step fails (and is cut).

    With ``time_step.substep_tolerance`` a substep may also grow beyond ``scene.substep``,
    up to ``time_step.substep_max`` (default the step), while the estimated local error
    allows it (:meth:`error`): the next length is ``h * clamp(0.9 err^(-1/(q + 1)),
    cutback, growth)`` (q the order of the estimate) but not below ``scene.substep`` (nor
    above the Newton rule's), and a substep longer than ``scene.substep`` whose estimate
    exceeds its tolerance is redone shorter (a retry). Up to ``scene.substep`` the lengths
    are those without error control.

    ``time_step.substep_scheme = "bdf2"`` (default): each substep is BDF2 on the last two
    levels (:meth:`set_time_level`), the first of a run backward Euler; the level before
    the step's first substep is the last step's last (``carry``). Its error is estimated
    from the quadratic extrapolation of the last three levels (the one before kept in
    ``carry2``); until three levels exist, backward Euler's estimate.

    ``time_step.sample_history``: the state after every substep but the last (and, with
    ``samples_per_substep`` m > 1, at m - 1 instants inside each) is kept in
    ``ctx.extras["history_samples"]`` as (fraction of the step, {symbol: values}) for the
    damage history (``DamageField.update_history``).

    Every substep starts from a fresh tangent: the substep lengths follow from the Newton
    counts, so they then depend only on the state at the step's start, and a resumed run
    takes the same substeps.

    State (``state_dict``): ``next`` (the next substep's length), ``last`` and ``last2``
    (the last accepted step's last two substeps) and the levels before them, ``carry`` and
    ``carry2``.
    """

    def __init__(self, store, ctx, substep: float, dt_max: float, options, symbols,
                 sample: bool = False):
        self.store, self.ctx = store, ctx
        self.substep = substep
        self.dt_max = dt_max
        self.options = options
        self.symbols = list(symbols)
        self.bdf2 = options.substep_scheme == "bdf2"
        self.sample = sample  # history samples for the damage field
        if self.bdf2:  # before any block builds its forms
            store.enable_two_step(self.symbols)
        self.block = None
        self.check = None
        self.retries = 0  # failed substeps in the current step
        self.step_start = None  # the step's start, {symbol: vector}
        self._before = None  # the level before gf_old, {symbol: vector}
        self._before2 = None  # the level before that (BDF2's error estimate)
        self._pending = None  # (last, last2) of the current try
        self.reset()

    def attach(self, block, check) -> None:
        """The block to substep and ``check(symbols)``, raising ConvergenceError on a state
        out of bounds."""
        self.block, self.check = block, check

    def reset(self) -> None:
        """State of a run at t = 0: no earlier substep."""
        self.next = self.substep
        self.last = None
        self.last2 = None
        self.carry = None
        self.carry2 = None
        self._pending = None

    # -- checkpoint state ----------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"next": self.next, "last": self.last, "last2": self.last2,
                **_arrays("carry", self.carry), **_arrays("carry2", self.carry2)}

    def load_state_dict(self, state: dict) -> None:
        self.next, self.last, self.last2 = state["next"], state["last"], state["last2"]
        self.carry = _vectors("carry", state, self.store.gf_old)
        self.carry2 = _vectors("carry2", state, self.store.gf_old)
        self._pending = None

    # -- one step ------------------------------------------------------------------------
    @property
    def _history(self) -> bool:
        """Whether the last substep is carried across steps."""
        return bool(self.options.substep_tolerance) or self.bdf2

    def _allocate(self) -> None:
        gf_old = self.store.gf_old
        if self.step_start is None:
            self.step_start = {s: gf_old[s].vec.CreateVector() for s in self.symbols}
            self._before = {s: gf_old[s].vec.CreateVector() for s in self.symbols}
        if self.bdf2 and self.options.substep_tolerance and self._before2 is None:
            self._before2 = {s: gf_old[s].vec.CreateVector() for s in self.symbols}

    def start_step(self) -> None:
        """Before the first try of a step."""
        self.retries = 0

    def advance(self, t0: float, t1: float, sample: bool = True):
        """Integrate the block from t0 to t1; returns (Newton iterations, factorizations,
        accepted substeps). ``sample``: keep history samples (not in a run's first step:
        u at t = 0 is not in equilibrium with the initial state)."""
        ts, store, block, symbols = self.options, self.store, self.block, self.symbols
        tolerance = ts.substep_tolerance
        history = self._history
        base = self.substep  # the largest substep without error control
        cap = (ts.substep_max or self.dt_max) if tolerance else base
        self._allocate()
        for sym in symbols:  # the step's start, for undo (gf_old moves with the substeps)
            self.step_start[sym].data = store.gf_old[sym].vec
        samples = [] if ts.sample_history and self.sample and sample else None
        self.ctx.extras["history_samples"] = samples  # states inside the step, for H
        h = min(self.next, cap)
        tau, count, iterations, factorizations = t0, 0, 0, 0
        h_prev = None  # length of the last accepted substep (of this step, or the last's)
        h_prev2 = None  # of the one before (BDF2's error estimate)
        second = self.bdf2 and bool(tolerance)  # keep the level before _before
        if history and self.last is not None:  # the last step's last substep
            h_prev = self.last
            for sym in symbols:
                self._before[sym].data = self.carry[sym]
            if second and self.last2 is not None and self.carry2:
                h_prev2 = self.last2
                for sym in symbols:
                    self._before2[sym].data = self.carry2[sym]
        elif tolerance:  # no estimate without an earlier substep
            h = min(h, base)
        while tau < t1 - 1e-12 * max(t1, 1.0):
            left = t1 - tau
            h_try = left / math.ceil(left / h - 1e-9)  # equal substeps up to t1
            self.set_time_level(h_try, h_prev)
            self.ctx.time.Set(tau + h_try)
            block.refresh_tangent()  # fresh tangent per substep (see the class)
            if h_prev is not None and ts.predictor:
                self.predict(h_try, h_prev, h_prev2 if ts.predictor_order == 2 else None)
            err = None
            try:
                rep = block.solve(tau + h_try, first_pass=True)
                iterations += rep.iterations  # (also of a substep redone for its error)
                factorizations += rep.factorizations
                self.check(symbols)
                err, order = (self.error(h_try, h_prev, h_prev2)
                              if tolerance and h_prev is not None else (None, 1))
                if err is not None and err > 1.0 and h_try > base * (1 + 1e-9):
                    raise ConvergenceError(
                        f"estimated time error {err:.3g} x time_step.substep_tolerance",
                        block.name)
            except ConvergenceError as err_info:
                self.retries += 1
                for sym in symbols:
                    store.gf[sym].vec.data = store.gf_old[sym].vec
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
                self._sample(samples, tau, h_try, t0, t1)
            for sym in symbols:
                if second:
                    self._before2[sym].data = self._before[sym]
                if ts.predictor or history:
                    self._before[sym].data = store.gf_old[sym].vec
                store.gf_old[sym].vec.data = store.gf[sym].vec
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
        self.next = h
        if history:
            self._pending = (h_prev, h_prev2)
        self.set_time_level(t1 - t0, None)  # the quasi-static blocks' step
        return iterations, factorizations, count

    def accept(self) -> None:
        """After an accepted step: keep its last substep's length and the state before it,
        from which the next step's first substep estimates its error, and for BDF2's
        estimate the substep and state before those."""
        if self._pending is None:
            return
        self.last, self.last2 = self._pending
        self.carry = _copy(self.carry, self._before)
        if self.last2 is not None:
            self.carry2 = _copy(self.carry2, self._before2)
        self._pending = None

    def undo(self) -> None:
        """Back to the step's start (gf_old moved with the substeps)."""
        if self.step_start is not None:
            for sym, vec in self.step_start.items():
                self.store.gf_old[sym].vec.data = vec

    # -- the scheme ----------------------------------------------------------------------
    def set_time_level(self, h: float, h_prev: float | None) -> None:
        """Step parameters of a substep of length ``h`` after one of ``h_prev`` (None: no
        earlier level, backward Euler): ``ctx.dt`` and, for BDF2, the two-step coefficients
        (:func:`bdf2_coefficients`) with w_{n-1} the level before the last substep."""
        if not self.bdf2:
            self.ctx.dt.Set(h)
            return
        c_now, c_before = self.store.two_step
        if h_prev is None:
            self.ctx.dt.Set(h)
            c_now.Set(1.0)
            c_before.Set(0.0)
            return
        dt, now, before = bdf2_coefficients(h, h_prev)
        self.ctx.dt.Set(dt)
        c_now.Set(now)
        c_before.Set(before)
        for sym in self.symbols:
            self.store.gf_before_old[sym].vec.data = self._before[sym]

    def set_levels(self, before, before2=None) -> None:
        """Set the levels before gf_old: {symbol: values} of w_{n-1} (and w_{n-2})."""
        self._allocate()
        for level, values in ((self._before, before), (self._before2, before2)):
            for sym, v in (values or {}).items():
                level[sym].FV().NumPy()[:] = v

    def _error_factor(self, err: float, order: int = 1) -> float:
        """Next / current substep length from an error estimate (per unit tolerance) of a
        method of ``order``: 0.9 err^(-1/(order + 1)), within [cutback, growth]."""
        ts = self.options
        return min(ts.growth, max(ts.cutback, 0.9 * max(err, 1e-12) ** (-1.0 / (order + 1))))

    def error(self, h: float, h_prev: float,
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
        weights = extrapolation_weights(h, h_prev, h_prev2)
        if h_prev2 is not None:
            h1 = h_prev
            a = h * (h + h1) * (h + h1 + h_prev2) / 6.0
            b = h * h * (h + h1) ** 2 / (6.0 * (2.0 * h + h1))
            factor, order = b / (a + b), 2
        else:
            ratio = h / h_prev
            factor, order = ratio / (2.0 * ratio + 1.0), 1
        worst = 0.0
        for sym, tol in self.options.substep_tolerance.items():
            levels = (self.store.gf_old[sym].vec, self._before[sym],
                      *((self._before2[sym],) if order == 2 else ()))
            guess = sum(c * v.FV().NumPy() for c, v in zip(weights, levels))
            new = self.store.gf[sym].vec.FV().NumPy()
            estimate = factor * gmax(self.store.mesh,
                                     float(np.max(np.abs(new - guess), initial=0.0)))
            worst = max(worst, estimate / tol)
        return worst, order

    def predict(self, h: float, h_prev: float, h_prev2: float | None = None) -> None:
        """Initial guess of a substep of length ``h``: the extrapolation of the last levels
        (:func:`extrapolation_weights`), linear from the last two, or quadratic from the
        last three with ``h_prev2`` (``time_step.predictor_order = 2`` and three levels
        kept: BDF2 with error control); phase fields clipped to [0, 1]."""
        weights = extrapolation_weights(h, h_prev, h_prev2)
        for sym in self.symbols:
            guess = (weights[0] * self.store.gf_old[sym].vec.FV().NumPy()
                     + weights[1] * self._before[sym].FV().NumPy())
            if h_prev2 is not None:
                guess += weights[2] * self._before2[sym].FV().NumPy()
            bounds = self.store.owner[sym].bounds.get(sym)
            if bounds is not None:
                np.clip(guess, *bounds, out=guess)
            self.store.gf[sym].vec.FV().NumPy()[:] = guess

    def _sample(self, samples, tau, h, t0, t1) -> None:
        """Append the history samples of the accepted substep (tau, tau + h) of the step
        (t0, t1): ``time_step.samples_per_substep`` equally spaced instants ending at its
        end, linear in time between gf_old (its start) and gf (its end); the step's end is
        left out (the step's own solution)."""
        m = self.options.samples_per_substep
        gf, gf_old = self.store.gf, self.store.gf_old
        for k in range(1, m + 1):
            t = tau + h * k / m
            if t >= t1 - 1e-12 * max(t1, 1.0):
                break
            w = k / m
            samples.append(((t - t0) / (t1 - t0), {
                sym: (gf[sym].vec.FV().NumPy().copy() if k == m else
                      (1 - w) * gf_old[sym].vec.FV().NumPy() + w * gf[sym].vec.FV().NumPy())
                for sym in self.symbols}))


class StepPredictor:
    """Initial guess of a quasi-static block's first pass (``time_step.step_predictor``):
    ``w = w_n + (dt / dt_prev)(w_n - w_{n-1})`` for ``symbols`` from the last two accepted
    levels; nothing before two levels exist.

    State (``state_dict``): ``last`` (the last step's length) and ``carry`` (the symbols at
    that step's start)."""

    def __init__(self, store, dt, symbols):
        self.store, self.dt = store, dt
        self.symbols = tuple(symbols)
        self.reset()

    def reset(self) -> None:
        self.last = None
        self.carry = None

    def state_dict(self) -> dict:
        return {"last": self.last, **_arrays("carry", self.carry)}

    def load_state_dict(self, state: dict) -> None:
        self.last = state["last"]
        self.carry = _vectors("carry", state, self.store.gf_old)

    @property
    def ready(self) -> bool:
        """Whether two accepted levels exist (the next step is predicted)."""
        return self.carry is not None and bool(self.last)

    def predict(self, symbols) -> None:
        if not self.ready:
            return
        ratio = self.dt.Get() / self.last
        for sym in symbols:
            now = self.store.gf_old[sym].vec.FV().NumPy()
            before = self.carry[sym].FV().NumPy()
            self.store.gf[sym].vec.FV().NumPy()[:] = now + ratio * (now - before)

    def accept(self, dt: float) -> None:
        """After an accepted step of length ``dt`` (before the store accepts it): its start
        becomes the older level."""
        if self.symbols:
            self.carry = _copy(self.carry, {s: self.store.gf_old[s].vec for s in self.symbols})
            self.last = dt


class StepController:
    """The length of the next step of the quasi-static blocks.

    Without ``target_change``: keep a cut-back step, regrow by ``growth`` after
    ``grow_after`` easy steps. With it: scale the step by 0.9 target / change, limited to
    [cutback, growth] (and to the step that just succeeded after a retry), and not below
    dt_max / 64 (damage that grows at fixed load is not slowed by shorter steps); a step
    whose change exceeds twice its target is redone shorter, down to dt_max / 64
    (:meth:`overshoots`).

    State (``state_dict``): ``dt_next`` and ``easy_steps``.
    """

    def __init__(self, options, dt_max: float):
        self.options = options
        self.dt_max = dt_max
        self.dt_min = options.dt_min or dt_max / 1024.0
        self.floor = dt_max * CHANGE_CONTROL_FLOOR  # the shortest step the control redoes
        self.reset()

    def reset(self) -> None:
        self.dt_next = self.dt_max * self.options.first_step_fraction
        self.easy_steps = 0

    def state_dict(self) -> dict:
        return {"dt_next": self.dt_next, "easy_steps": self.easy_steps}

    def load_state_dict(self, state: dict) -> None:
        self.dt_next, self.easy_steps = state["dt_next"], state["easy_steps"]

    def change_ratio(self, store, start: dict | None = None) -> float:
        """Largest (nodal change in this step / ``target_change``); 0 if unset.

        ``start``: {symbol: vector} at the step's start of a substepped block's symbols
        (their ``gf_old`` holds only the last substep's start): ``{"phi": 0.2}`` limits how
        far the front moves within one step of the quasi-static blocks."""
        ratio = 0.0
        start = start or {}
        for sym, target in self.options.target_change.items():
            if sym in store.gf:
                old = start[sym] if sym in start else store.gf_old[sym].vec
                diff = store.gf[sym].vec.FV().NumPy() - old.FV().NumPy()
                ratio = max(ratio, gmax(store.mesh, float(np.max(np.abs(diff), initial=0.0)))
                            / target)
        return ratio

    def overshoots(self, change: float, dt: float) -> bool:
        """Whether a step of ``dt`` with this change ratio is redone shorter: the initial
        jump of d is thereby taken with a short step (H is a maximum over time and the
        response right after t = 0 its largest), while a crack that runs at fixed load
        (unstable growth) is accepted rather than cut forever."""
        return change > 2.0 and dt * self.options.cutback >= max(self.dt_min, self.floor)

    def cut(self, dt: float) -> float:
        """The step after a failure of ``dt``."""
        self.easy_steps = 0
        return dt * self.options.cutback

    def accept(self, dt: float, retries: int, change: float) -> None:
        """Next step size after an accepted step of ``dt``."""
        ts, dt_max = self.options, self.dt_max
        if ts.target_change:
            factor = ts.growth if change == 0.0 else min(ts.growth, max(ts.cutback,
                                                                         0.9 / change))
            if retries:
                factor = min(factor, 1.0)
            self.dt_next = min(max(dt * factor, min(dt, dt_max * CHANGE_CONTROL_FLOOR)),
                               dt_max)
            return
        if retries:
            self.dt_next = dt
        self.easy_steps = self.easy_steps + 1 if retries == 0 else 0
        if self.easy_steps >= ts.grow_after and self.dt_next < dt_max:
            self.dt_next = min(self.dt_next * ts.growth, dt_max)
            self.easy_steps = 0
