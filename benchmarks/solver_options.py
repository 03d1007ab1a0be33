"""Solver settings of the cases: Newton tolerance and predictor (``case1-solver``), and the
largest (T, phi) substep (``case1-substep``).

``case1-solver``: with every step and substep fixed (mechanics/damage steps ``dt``, (T, phi)
substeps ``substep``, ``adapt_substeps=False``), the only difference between configurations
is where Newton stops and where it starts: the error against a full-Newton run with
rtol = xtol = 1e-9 and no predictor (same steps) is the solver's error alone, separate from
the time and mesh errors.

``case1-substep``: the cases' own step control with another largest substep
(``THERMAL_SUBSTEP`` = 0.02 s by default) against a run with substeps of at most 0.0025 s:
the time error of the (T, phi) block and what it costs.
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: (n, end_time, dt, substep): 32^2 to 2 s (the phase where d grows), --quick 24^2 to 1 s
SETUP = {False: (32, 2.0, 0.05, 0.01), True: (24, 1.0, 0.05, 0.01)}
_REFERENCE: dict = {}


def configs(quick: bool):
    n, end, dt, sub = SETUP[quick]
    base = dict(n=n, end_time=end, dt=dt, substep=sub)
    key = (n, end, dt, sub)
    if key not in _REFERENCE:  # made here, before the timed runs
        _REFERENCE[key] = _lines(*key, rtol=1e-9, predictor=False, reference=True)
    return [(f"rtol={tol:g}{' +predictor' if pred else ''}",
             dict(base, rtol=tol, predictor=pred))
            for tol in (1e-6, 1e-5, 1e-4, 1e-3) for pred in (False, True)]


def fixed_steps(scene, substep, rtol, predictor=True, reference=False):
    """``scene`` on fixed steps (its dt) and substeps of at most ``substep``, no step or
    substep control, every block's Newton at rtol = xtol = ``rtol`` (``reference``: a fresh
    tangent every iteration), so that runs with other solver settings take the same steps."""
    tight = dict(rtol=rtol, xtol=rtol, reuse_factorization=not reference)
    newton = dataclasses.replace(scene.newton, **tight)
    by_field = {k: dataclasses.replace(v, **tight) for k, v in scene.newton_by_field.items()}
    return dataclasses.replace(
        scene, substep=substep, newton=newton, newton_by_field=by_field,
        time_step=dataclasses.replace(scene.time_step, target_change={}, predictor=predictor,
                                      adapt_substeps=False, substep_tolerance={},
                                      first_step_fraction=1.0))


def _lines(n, end_time, dt, substep, rtol=None, predictor=True, reference=False,
           tolerance=None, scheme=None):
    """Fields on the line X2 = L_R/2 at the end, (steps, substeps), Newton iterations per
    block. ``rtol`` given: fixed steps, that Newton tolerance, ``reference``: full Newton (a
    fresh tangent every iteration); None: the case's solver and step control (largest step
    ``dt``, None: the case's), only the largest substep changed; ``tolerance``: also
    ``TimeStepOptions.substep_tolerance``); ``scheme``: ``TimeStepOptions.substep_scheme``
    (None: the case's)."""
    from ngcryo import Simulation
    from ngcryo.cases import WHOLE_SQUARE, L_R, case1

    scene = case1(**WHOLE_SQUARE, n=n, dt=dt, end_time=end_time).scene
    if rtol is None:
        scene = dataclasses.replace(scene, substep=substep)
        if tolerance is not None:
            scene = dataclasses.replace(scene, time_step=dataclasses.replace(
                scene.time_step, substep_tolerance=tolerance))
    else:
        scene = fixed_steps(scene, substep, rtol, predictor, reference)
    if scheme is not None:
        scene = dataclasses.replace(scene, time_step=dataclasses.replace(
            scene.time_step, substep_scheme=scheme))
    sim = Simulation(scene)
    its = {}
    steps = substeps = 0
    for info in sim.steps():
        steps += 1
        substeps += info.report.substeps
        for block, k in info.report.newton_iterations.items():
            its[block] = its.get(block, 0) + k
    xs = np.linspace(0.0, L_R, 201)
    points = sim.mesh(xs, 0.5 * L_R + 0 * xs)
    lines = {s: np.asarray(sim.quantity(s)(points)).ravel() for s in ("d", "T", "phi")}
    lines["P22"] = np.asarray(sim.quantity("P")[3](points)).ravel()
    return lines, (steps, substeps), its


def run(n, end_time, dt, substep, rtol, predictor) -> dict:
    """Errors of d, T, phi on the line X2 = L_R/2 against the rtol = 1e-9 run."""
    ref, (ref_steps, ref_substeps), _ = _REFERENCE[(n, end_time, dt, substep)]
    lines, (steps, substeps), its = _lines(n, end_time, dt, substep, rtol, predictor)
    if (steps, substeps) != (ref_steps, ref_substeps):
        raise RuntimeError(f"case1-solver: {steps} steps and {substeps} substeps, the "
                           f"reference {ref_steps} and {ref_substeps}: not the same steps")
    d_err = float(np.max(np.abs(lines["d"] - ref["d"])) / ref["d"].max())
    return {"error": d_err, "steps": steps, "substeps": substeps,
            "T_error_K": float(np.max(np.abs(lines["T"] - ref["T"]))),
            "phi_error": float(np.max(np.abs(lines["phi"] - ref["phi"]))),
            "d_max": float(lines["d"].max()),
            **{f"its_{k.split('+')[0]}": v for k, v in its.items()}}


DESCRIPTION = ("Case I, fixed steps (dt 0.05 s, (T, phi) substeps 0.01 s; 32^2 to 2 s, "
               "--quick 24^2 to 1 s): Newton rtol = xtol of every block and the substep "
               "predictor; error = max |d - d_ref| / max d_ref on the line X2 = L_R/2 "
               "against rtol = 1e-9 without predictor on the same steps (the solver's error "
               "alone)")


#: (n, end_time): --quick 24^2 to 3 s, else 40^2 to 3 s; reference substeps <= 0.0025 s
SUBSTEP_SETUP = {False: (40, 3.0), True: (24, 3.0)}
SUBSTEP_REFERENCE = 0.0025


def _substep_reference(n, end_time) -> None:
    """The run with substeps <= SUBSTEP_REFERENCE (made once per process, not timed)."""
    key = ("substep", n, end_time)
    if key not in _REFERENCE:
        _REFERENCE[key] = _lines(n, end_time, None, SUBSTEP_REFERENCE, tolerance={})


def substep_configs(quick: bool):
    from ngcryo.cases import THERMAL_SUBSTEP

    n, end = SUBSTEP_SETUP[quick]
    _substep_reference(n, end)
    return [(f"substep <= {h:g} s{' (default)' if h == THERMAL_SUBSTEP else ''}",
             dict(n=n, end_time=end, substep=h)) for h in (0.01, 0.02, 0.04, 0.08)]


def substep_run(n, end_time, substep, tolerance=None, scheme=None) -> dict:
    """Errors of d, T, phi, P22 on the line X2 = L_R/2 at the end against substeps
    <= 0.0025 s; ``tolerance``: TimeStepOptions.substep_tolerance (None: none);
    ``scheme``: the substeps' scheme (None: the case's)."""
    ref, _, _ = _REFERENCE[("substep", n, end_time)]
    lines, (steps, substeps), its = _lines(n, end_time, None, substep,
                                           tolerance=tolerance or {}, scheme=scheme)
    return {"error": float(np.max(np.abs(lines["d"] - ref["d"])) / ref["d"].max()),
            "steps": steps, "substeps": substeps,
            "T_error_K": float(np.max(np.abs(lines["T"] - ref["T"]))),
            "phi_error": float(np.max(np.abs(lines["phi"] - ref["phi"]))),
            "P22_error": float(np.max(np.abs(lines["P22"] - ref["P22"]))
                               / np.max(np.abs(ref["P22"]))),
            "d_max": float(lines["d"].max()), "d_max_reference": float(ref["d"].max()),
            "its_thermal": its.get("thermal+freezing", 0)}


SUBSTEP_DESCRIPTION = ("Case I with the cases' step control and another largest (T, phi) "
                       "substep, no error control (--quick 24^2, else 40^2, to 3 s): "
                       "error = max |d - d_ref| / max d_ref on the line X2 = L_R/2 against "
                       "substeps <= 0.0025 s; "
                       "T_error_K and phi_error measure the front")


#: (n, end_time): Case I over its whole 34.2 s, --quick 24^2, else 40^2; reference as above
SUBSTEP_FULL_SETUP = {False: (40, 34.2), True: (24, 34.2)}
#: error-controlled configurations: label -> TimeStepOptions.substep_tolerance
SUBSTEP_TOLERANCES = {"T 0.005 K, phi 2e-4": {"T": 0.005, "phi": 2e-4},
                      "T 0.02 K, phi 1e-3": {"T": 0.02, "phi": 1e-3}}


def substep_full_configs(quick: bool):
    """Substeps <= 0.02 s by the Newton counts alone against substeps that may grow beyond
    0.02 s, up to the step (0.25 s), while their error estimate allows, over the whole of
    Case I (``substep_run`` with a tolerance)."""
    n, end = SUBSTEP_FULL_SETUP[quick]
    _substep_reference(n, end)
    rows = [("substep <= 0.02 s, no error control", dict(n=n, end_time=end, substep=0.02))]
    rows += [(f"error control {label}, substep 0.02 s up to the step",
              dict(n=n, end_time=end, substep=0.02, tolerance=tol))
             for label, tol in SUBSTEP_TOLERANCES.items()]
    return rows


SUBSTEP_FULL_DESCRIPTION = ("Case I over its whole 34.2 s (--quick 24^2, else 40^2): (T, phi) "
                            "substeps <= 0.02 s against substeps that grow beyond 0.02 s, up "
                            "to the step, where TimeStepOptions.substep_tolerance allows; "
                            "errors on "
                            "the line X2 = L_R/2 at the end against substeps <= 0.0025 s: "
                            "d (relative to max d), T [K], phi, P22 (relative to max |P22|)")


#: (n, end_time): Case I to tau = 0.1 (17.1 s, the paper's first instant, the front half-way
#: in), --quick 24^2, else 40^2; reference substeps <= SUBSTEP_REFERENCE (the case's scheme)
SUBSTEP_FRONT_SETUP = {False: (40, 17.1), True: (24, 17.1)}


def substep_front_configs(quick: bool):
    """Backward Euler at a 0.02 s cap against BDF2 at 0.02-0.08 s (0.04 s the cases'),
    with the cases' error control, while the front runs
    (the phase whose substeps the cap sets)."""
    from ngcryo.cases import SUBSTEP_TOLERANCE, THERMAL_SUBSTEP

    n, end = SUBSTEP_FRONT_SETUP[quick]
    _substep_reference(n, end)
    base = dict(n=n, end_time=end, tolerance=dict(SUBSTEP_TOLERANCE))
    rows = [("backward Euler, substep <= 0.02 s",
             dict(base, substep=0.02, scheme="backward-euler"))]
    rows += [(f"BDF2, substep <= {h:g} s{' (default)' if h == THERMAL_SUBSTEP else ''}",
              dict(base, substep=h, scheme="bdf2")) for h in (0.02, 0.04, 0.08)]
    return rows


SUBSTEP_FRONT_DESCRIPTION = ("Case I to tau = 0.1 (17.1 s, the front half-way in; --quick "
                             "24^2, else 40^2) with the cases' step and error control: the "
                             "(T, phi) substeps' scheme and largest length; errors on the "
                             "line X2 = L_R/2 at 17.1 s against BDF2 substeps <= 0.0025 s: d "
                             "(relative to max d), T [K], phi, P22 (relative to max |P22|)")
