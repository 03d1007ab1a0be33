"""The message of a run that stopped: what failed, the residuals of every retry, a remedy.

``stop_message`` composes the text of the :class:`~ngcryo.errors.SimulationError` raised
when a step is cut below ``dt_min``, from the ``ConvergenceError`` of every attempt; the
remedy depends on the kind of the last failure (``failure_kind``), and other kinds seen in
the retries add theirs.
"""

from __future__ import annotations

import math

from .errors import BoundsError, ConvergenceError

__all__ = ["KINDS", "REMEDIES", "failure_kind", "retry_summary", "stop_message"]

#: failure kind -> what to change
REMEDIES = {
    "mechanics line search": (
        "the eigenstrain (or the prescribed displacement) is too large for the boundary "
        "constraint: a smaller eps0 (or slower cooling), fewer constrained boundary "
        "components, a finer mesh, or a larger residual stiffness k_res; larger "
        "NewtonOptions.max_its / max_backtracks may converge, but check for inverted "
        "elements"),
    "mechanics": (
        "more Newton iterations (NewtonOptions.max_its), or a smaller load increment (eps0, "
        "the boundary displacement, dt)"),
    "damage": "a smaller dt (TimeStepOptions.target_change on d) or a larger k_res",
    "substeps": (
        "the (T, phi) substeps fail even at Scene.substep / 1024: a smaller Scene.substep, a "
        "smaller mobility M (a stiff Allen-Cahn reaction), a finer mesh, or a milder "
        "boundary temperature"),
    "staggered": (
        "more staggered passes (StaggeredOptions.max_its), StaggeredOptions.accept_on_max = "
        "True, or a smaller dt (TimeStepOptions.target_change on d)"),
    "inverted": (
        "elements invert (det F <= 0) or the history H is non-finite (ln J of an inverted "
        "element): the load folds the mesh (the eigenstrain compressing a damaged zone "
        "against the boundary constraint, or the prescribed displacement); a smaller eps0 or "
        "boundary displacement, fewer constrained boundary components, a finer mesh, or a "
        "larger residual stiffness k_res"),
    "phase bounds": (
        "phi or d leaves [0, 1]: a smaller Scene.substep / dt, a finer mesh (interface "
        "width sqrt(beta/f0)), or a larger Scene.bounds_tol"),
    "non-finite": "a smaller dt or Scene.substep, and check the material parameters",
    "other": "a smaller dt, a finer mesh, or check the boundary data",
    "step control": "none: the damage-increment control redid a step that overshot its target",
}


#: failure kind -> how the stop message names it
KINDS = {"mechanics line search": "Newton line search", "mechanics": "Newton",
         "damage": "Newton", "substeps": "(T, phi) substeps", "staggered": "staggered loop",
         "inverted": "inverted elements or non-finite H", "phase bounds": "out of [0, 1]",
         "non-finite": "non-finite values", "other": "convergence",
         "step control": "damage-increment control"}


def failure_kind(err: ConvergenceError, substep_block: str | None = None) -> str:
    """A key of ``REMEDIES`` for ``err``; ``substep_block``: the substepped block's name."""
    if isinstance(err, BoundsError):
        if err.field in ("u", "p", "H"):
            return "inverted"
        return "phase bounds" if err.field in ("phi", "d") else "non-finite"
    if substep_block is not None and err.field == substep_block:
        return "substeps"
    if err.field in ("staggered", "step control"):
        return err.field
    if "non-finite" in str(err):
        return "non-finite"
    if "mechanics" in err.field:
        return "mechanics line search" if "line search" in str(err) else "mechanics"
    if err.field == "damage":
        return "damage"
    return "other"


def _vector(values) -> str:
    if isinstance(values, (int, float)):
        return f"{values:.3g}"
    return "[" + ", ".join(f"{v:.3g}" for v in values) + "]"


def retry_summary(history: list) -> str:
    """First and last entry of a residual history (Newton: norms per unknown, one list per
    iteration; staggered: relative changes per pass), and its length."""
    if not history:
        return "no residuals"
    unit = ("iterate", "iterates") if isinstance(history[0], (list, tuple)) else (
        "pass", "passes")
    n = len(history)
    if n == 1:
        return f"{_vector(history[0])} (1 {unit[0]})"
    return f"{_vector(history[0])} -> {_vector(history[-1])} ({n} {unit[1]})"


def stop_message(step: int, t: float, dt_min: float, attempts, symbols: dict,
                 substep_block: str | None = None) -> str:
    """Text of the stop: ``attempts`` is [(dt, ConvergenceError)] of the step's retries,
    ``symbols`` block name -> its unknowns (to label the residual norms)."""
    dt_last, err = attempts[-1]
    kinds = [failure_kind(e, substep_block) for _, e in attempts]
    block = _block_of(err, symbols)
    unknowns = symbols.get(block)
    label = f" ({', '.join(unknowns)})" if unknowns and len(unknowns) > 1 else ""
    headline = (f"step {step} at t = {t:.6g} s: cut below dt_min = {dt_min:.3g} s after "
                f"{len(attempts)} retries; failing: {err.field or 'unknown'} "
                f"({KINDS[kinds[-1]]})")
    lines = [headline, f"residual norms{label} per retry, first -> last:"]
    for dt, e in attempts:
        if not e.history:
            lines.append(f"  dt = {dt:.4g} s: {_short(e)}")
        elif isinstance(e, BoundsError):
            lines.append(f"  dt = {dt:.4g} s: {_short(e)}; last {_block_of(e, symbols)} "
                         f"solve {retry_summary(e.history)}")
        else:
            lines.append(f"  dt = {dt:.4g} s, {e.field}: {retry_summary(e.history)}")
    firsts = [(dt, e.history[0]) for dt, e in attempts
              if e.history and isinstance(e.history[0], (list, tuple))
              and _block_of(e, symbols) == block]
    # against the smallest first residual of the retries at >= 4x the last step (a later
    # staggered pass of a long step may start from a larger residual than its first)
    longer = [(dt, r) for dt, r in firsts[:-1] if dt >= 4 * firsts[-1][0]]
    if longer:
        dt_long, first_long = min(longer, key=lambda item: max(item[1], default=0.0))
        if _not_smaller(first_long, firsts[-1][1]):
            lines.append(f"the first residual does not shrink with the step (dt = "
                         f"{dt_long:.3g} s: {_vector(first_long)}, dt = {firsts[-1][0]:.3g}"
                         f" s: {_vector(firsts[-1][1])}): a smaller dt does not help")
    lines.append(f"last failure (dt = {dt_last:.4g} s): {err}")
    lines.append(f"Remedy: {REMEDIES[kinds[-1]]}.")
    others = sorted((k for k in dict.fromkeys(kinds) if k not in (kinds[-1], "step control")),
                    key=lambda k: -kinds.count(k))  # stable: ties in order of appearance
    lines += [f"Also failed ({KINDS[k]}, {kinds.count(k)} of {len(kinds)} retries): "
              f"{REMEDIES[k]}." for k in others]
    return "\n".join(lines)


def _block_of(err, symbols: dict) -> str:
    """The block behind ``err``: its field if a block, else the block of that unknown (the
    history H: the block of u)."""
    if err.field in symbols:
        return err.field
    sym = "u" if err.field == "H" else err.field
    return next((name for name, syms in symbols.items() if sym in syms), err.field)


def _not_smaller(a, b) -> bool:
    """The largest norm of ``b`` (at a >= 4x shorter step) is not below half that of ``a``
    (a load increment ~ dt would give a residual ~ dt)."""
    big_a, big_b = max(a, default=0.0), max(b, default=0.0)
    return math.isfinite(big_a) and math.isfinite(big_b) and big_a > 0 and big_b > 0.5 * big_a


def _short(err, limit: int = 160) -> str:
    text = " ".join(str(err).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."
