"""The stop message (``ngcryo.diagnostics.stop_message``) on given failures: every retry's
first and last residual norms, the failing field, and a remedy by failure kind."""

from __future__ import annotations

import pytest

from ngcryo.diagnostics import REMEDIES, failure_kind, retry_summary, stop_message
from ngcryo.errors import BoundsError, ConvergenceError

SYMBOLS = {"thermal+freezing": ["T", "phi"], "mechanics": ["u", "p"], "damage": ["d"]}


def _newton(field, history, what="line search failed at iteration 3"):
    return ConvergenceError(f"Newton ({field}): {what}", field, history)


def test_retry_summary_first_last_and_count():
    assert retry_summary([[3.4066, 1.1e-9], [2.0, 5e-10], [1.25, 1e-9]]) == (
        "[3.41, 1.1e-09] -> [1.25, 1e-09] (3 iterates)")
    assert retry_summary([0.5, 0.01]) == "0.5 -> 0.01 (2 passes)"
    assert retry_summary([[7.0]]) == "[7] (1 iterate)"
    assert retry_summary([]) == "no residuals"


def test_stop_message_lists_every_retry_and_names_the_kind():
    attempts = [(0.2, _newton("mechanics", [[3.15, 2.9e-9], [0.1, 1e-11]])),
                (0.1, _newton("mechanics", [[9.2, 4e-11], [0.8, 9e-10], [0.7, 8e-10]])),
                (0.05, _newton("mechanics", [[9.3, 4e-11], [1.5, 7.7e-10]]))]
    msg = stop_message(1, 0.0, 0.06, attempts, SYMBOLS)
    lines = msg.splitlines()
    assert lines[0] == ("step 1 at t = 0 s: cut below dt_min = 0.06 s after 3 retries; "
                        "failing: mechanics (Newton line search)")
    assert lines[1] == "residual norms (u, p) per retry, first -> last:"
    assert lines[2:5] == [
        "  dt = 0.2 s, mechanics: [3.15, 2.9e-09] -> [0.1, 1e-11] (2 iterates)",
        "  dt = 0.1 s, mechanics: [9.2, 4e-11] -> [0.7, 8e-10] (3 iterates)",
        "  dt = 0.05 s, mechanics: [9.3, 4e-11] -> [1.5, 7.7e-10] (2 iterates)"]
    # the first residual grew (3.15 -> 9.3) while dt shrank 4x
    assert lines[5].startswith("the first residual does not shrink with the step")
    assert lines[6] == ("last failure (dt = 0.05 s): Newton (mechanics): line search failed "
                        "at iteration 3")
    assert lines[7] == f"Remedy: {REMEDIES['mechanics line search']}."
    assert len(lines) == 8


def test_no_dt_note_when_the_residual_follows_the_step():
    attempts = [(0.4, _newton("damage", [[8.0], [4.0]], "no convergence in 25 iterations")),
                (0.1, _newton("damage", [[2.0], [1.0]], "no convergence in 25 iterations"))]
    msg = stop_message(4, 1.5, 0.2, attempts, SYMBOLS)
    assert "does not shrink" not in msg
    assert "failing: damage (Newton)" in msg and f"Remedy: {REMEDIES['damage']}." in msg
    assert "residual norms per retry" in msg  # one unknown: no label


def test_dt_note_compares_with_the_smallest_first_residual_of_the_longer_steps():
    """The fixed eps0 = 0.09 square (tests/test_stability.py) since the 0.04 s substeps:
    the long steps' failing solves start from 54 (a later staggered pass), the 0.025 s one
    from 7.55 and the last (0.0002 s, 128x shorter) from 9.53: the step size does not
    matter, shown against the 0.025 s retry; a residual that follows the step (the last
    4x below the smallest longer one) gets no note even beside such an outlier."""
    flat = [(0.2, _newton("mechanics", [[54.0, 1.9e-9], [0.03, 1e-10]])),
            (0.025, _newton("mechanics", [[7.55, 2.6e-9], [7.31, 2.6e-9]])),
            (0.0002, _newton("mechanics", [[9.53, 5.1e-11], [7e-5, 1e-10]]))]
    msg = stop_message(1, 0.0, 0.0002, flat, SYMBOLS)
    assert ("the first residual does not shrink with the step (dt = 0.025 s: "
            "[7.55, 2.6e-09], dt = 0.0002 s: [9.53, 5.1e-11]): a smaller dt does not help"
            in msg.splitlines())
    following = [(0.2, _newton("mechanics", [[54.0, 1.9e-9]])),
                 (0.025, _newton("mechanics", [[7.55, 2.6e-9]])),
                 (0.0002, _newton("mechanics", [[0.06, 5.1e-11]]))]
    assert "does not shrink" not in stop_message(1, 0.0, 0.0002, following, SYMBOLS)


@pytest.mark.parametrize("err, substep_block, kind", [
    (_newton("mechanics", [[1.0]]), None, "mechanics line search"),
    (_newton("mechanics", [[1.0]], "no convergence in 25 iterations"), None, "mechanics"),
    (_newton("mechanics", [[1.0]], "non-finite residual at iteration 0"), None, "non-finite"),
    (ConvergenceError("substeps of thermal+freezing cut below", "thermal+freezing", [[1.0]]),
     "thermal+freezing", "substeps"),
    (_newton("thermal+freezing", [[1.0]]), None, "other"),
    (ConvergenceError("staggered scheme: ...", "staggered", [0.1, 0.05]), None, "staggered"),
    (BoundsError("bounds (mechanics): u: det ...", "u"), None, "inverted"),
    (BoundsError("bounds (mechanics): the damage history H ...", "H"), None, "inverted"),
    (BoundsError("bounds (thermal+freezing): phi left [0, 1]", "phi"), None, "phase bounds"),
    (BoundsError("bounds (thermal+freezing): T has 1 non-finite", "T"), None, "non-finite"),
    (ConvergenceError("change 3 x time_step.target_change", "step control"), None,
     "step control"),
])
def test_failure_kinds(err, substep_block, kind):
    assert failure_kind(err, substep_block) == kind


def test_other_kinds_get_their_remedy_and_bounds_lines_their_block():
    inverted = BoundsError("bounds (mechanics): u: det(I + grad u) <= 0 at 4 of 900 "
                           "integration points (min -0.2): inverted elements", "u",
                           [[1.9e-8, 9.7e-18], [3.7e-15, 3.8e-23]])
    attempts = [(0.2, ConvergenceError("change 200 x time_step.target_change",
                                       "step control")),
                (0.1, inverted), (0.05, inverted),
                (0.025, _newton("mechanics", [[33.6, 1.7e-9], [0.2, 6e-10]],
                                "no convergence in 25 iterations"))]
    msg = stop_message(1, 0.0, 0.03, attempts, SYMBOLS)
    lines = msg.splitlines()
    assert lines[2] == "  dt = 0.2 s: change 200 x time_step.target_change"
    assert lines[3] == ("  dt = 0.1 s: bounds (mechanics): u: det(I + grad u) <= 0 at 4 of "
                        "900 integration points (min -0.2): inverted elements; last mechanics "
                        "solve [1.9e-08, 9.7e-18] -> [3.7e-15, 3.8e-23] (2 iterates)")
    assert f"Remedy: {REMEDIES['mechanics']}." in lines
    assert (f"Also failed (inverted elements or non-finite H, 2 of 4 retries): "
            f"{REMEDIES['inverted']}.") in lines
    assert not any(ln.startswith("Also failed (damage-increment") for ln in lines)
