"""The time resolution of the cases' step control: ``with_time_resolution`` and the CLI's
``--substep`` / ``--damage-increment`` (docs/modelling-choices.md, "Time-step error of max d
at fine meshes": these are the knobs that make a fine-mesh case time-converged).

Truths: the (T, phi) fields converge at least at first order (backward Euler) as the largest
substep is halved, against a run with a 16x shorter substep on the same mesh; the step
control keeps each step's nodal change of d within the redo threshold (2x the increment)
except at its floor dt_max/64 (``Simulation.steps``); a resumed run keeps its options.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from ngcryo import cli
from ngcryo.cases import (DAMAGE_INCREMENT, FIRST_STEP_FRACTION, FRONT_INCREMENT,
                          THERMAL_SUBSTEP, WHOLE_SQUARE, case1, with_time_resolution)
from ngcryo.simulation import CHANGE_CONTROL_FLOOR, Simulation


def _final_fields(substep=None, damage_increment=None, n=8, end=0.1, dt=None):
    """Backward-Euler substeps (the cases' BDF2 reaches the mechanics steps' own error at
    the largest substep already: tests/test_bdf2.py has its order)."""
    case = with_time_resolution(case1(n=n, end_time=end, dt=dt, **WHOLE_SQUARE), substep,
                                damage_increment)
    scene = dataclasses.replace(case.scene, time_step=dataclasses.replace(
        case.scene.time_step, substep_scheme="backward-euler", sample_history=False))
    sim = Simulation(scene)
    sim.run()
    return sim, {s: sim.store.gf[s].vec.FV().NumPy().copy() for s in ("T", "phi")}


def test_substep_converges_at_first_order_or_better():
    """max |T - T_ref| and max |phi - phi_ref| at t = 0.1 s fall by >= 2^0.8 per halving of
    the largest substep 0.02 -> 0.01 -> 0.005 s (measured: T 9.3e-3, 2.7e-3, 4.3e-4 K)."""
    _, ref = _final_fields(THERMAL_SUBSTEP / 16)
    errors = {s: [] for s in ref}
    for h in (THERMAL_SUBSTEP, THERMAL_SUBSTEP / 2, THERMAL_SUBSTEP / 4):
        _, got = _final_fields(h)
        for s in ref:
            errors[s].append(float(np.max(np.abs(got[s] - ref[s]))))
    print("errors against substep 0.00125 s:", errors)
    for s, e in errors.items():
        orders = [math.log2(a / b) for a, b in zip(e, e[1:])]
        assert min(orders) >= 0.8, (s, e, orders)


def _run_within(case, symbol: str, increment: float) -> Simulation:
    """Run ``case``, asserting that every accepted step above the floor dt_max/64 changes
    ``symbol`` by at most 2 x ``increment`` at any node over the whole step (a larger
    change is redone shorter; a substepped field counts all its substeps); at least five
    such steps."""
    sim = Simulation(case.scene)
    sim.initialise()
    before = sim.store.gf[symbol].vec.FV().NumPy().copy()
    floor = case.scene.dt / 64
    checked = 0
    for info in sim.steps():
        now = sim.store.gf[symbol].vec.FV().NumPy().copy()
        if info.dt > floor * (1 + 1e-9):
            change = float(np.max(np.abs(now - before)))
            assert change <= 2 * increment, (info.step, info.dt, change)
            checked += 1
        before = now
    assert checked >= 5
    return sim


def test_damage_increment_bounds_the_change_of_d_per_step():
    """With damage_increment 0.0005 every accepted step changes d by at most 2 x 0.0005,
    and the run takes more steps than with the default 0.005 (Case I at 4 x 4 to 3 s,
    where d grows by about 0.01 after its initial jump)."""
    increment = 0.0005
    case = with_time_resolution(case1(n=4, end_time=3.0, **WHOLE_SQUARE),
                                damage_increment=increment)
    assert case.scene.time_step.target_change["d"] == increment
    sim = _run_within(case, "d", increment)
    default = Simulation(case1(n=4, end_time=3.0, **WHOLE_SQUARE).scene)
    default.run()
    assert DAMAGE_INCREMENT > increment and len(sim.history) > len(default.history)


def test_front_increment_bounds_the_change_of_phi_per_step():
    """With front_increment 0.1 every accepted mechanics/damage step changes phi by at
    most 2 x 0.1 at any node over the step (its (T, phi) substeps together), and the run
    takes more steps than without the control (Case I, graded quarter of 16², 3 s)."""
    increment = 0.1
    case = with_time_resolution(case1(n=16, end_time=3.0), front_increment=increment)
    assert case.scene.time_step.target_change == {"d": DAMAGE_INCREMENT, "phi": increment}
    sim = _run_within(case, "phi", increment)
    free = dataclasses.replace(case.scene, time_step=dataclasses.replace(
        case.scene.time_step, target_change={"d": DAMAGE_INCREMENT}))
    unlimited = Simulation(free)
    unlimited.run()
    assert len(sim.history) > len(unlimited.history)


def test_max_d_converges_in_the_front_increment():
    """Case I (graded quarter of 16², to 3 s): max d rises monotonically as the front
    increment is halved from 0.4 to 0.05, and each change is at most 1/1.8 of the one
    before, i.e. an observed order of at least 0.85 (measured: changes 1.97e-4, 9.3e-5,
    1.9e-5; docs/accuracy.md, "Time convergence")."""
    values = []
    for increment in (0.4, 0.2, 0.1, 0.05):
        sim = Simulation(with_time_resolution(case1(n=16, end_time=3.0),
                                              front_increment=increment).scene)
        sim.run()
        values.append(float(np.max(sim.store.gf["d"].vec.FV().NumPy())))
    changes = np.diff(values)
    print("max d:", values, "changes:", changes)
    assert np.all(changes > 0)
    assert np.all(changes[1:] <= changes[:-1] / 1.8)


def test_first_step_fraction_takes_the_first_step_of_the_redo_ladder():
    """The cases start at dt / 64 (``FIRST_STEP_FRACTION``): the first step the step control
    reaches from dt by six redone attempts (the initial jump of d overshoots its increment
    at every longer step), now taken at once: the same length, and d, u, T equal to
    round-off (measured: bit for bit)."""
    assert FIRST_STEP_FRACTION == CHANGE_CONTROL_FLOOR == 1 / 64
    runs = {}
    for fraction in (1.0, FIRST_STEP_FRACTION):
        case = case1(n=6, end_time=0.25, **WHOLE_SQUARE)
        scene = dataclasses.replace(case.scene, time_step=dataclasses.replace(
            case.scene.time_step, first_step_fraction=fraction))
        sim = Simulation(scene)
        info = next(sim.steps())
        runs[fraction] = (info, {s: sim.store.gf[s].vec.FV().NumPy().copy()
                                 for s in ("d", "u", "T")})
    (ladder, f_ladder), (direct, f_direct) = runs[1.0], runs[FIRST_STEP_FRACTION]
    assert ladder.retries == 6 and direct.retries == 0
    assert ladder.dt == direct.dt == 0.25 / 64
    for s, ref in f_ladder.items():
        assert np.max(np.abs(f_direct[s] - ref)) <= 1e-12 * np.max(np.abs(ref)), s


@pytest.mark.parametrize("kwargs, pattern", [
    ({"substep": 0.0}, r"case1: substep = 0\.0: must be a number of seconds in \(0, dt = 0\.1\]"),
    ({"substep": 0.2}, r"substep = 0\.2"),
    ({"substep": float("nan")}, r"substep = nan"),
    ({"substep": True}, r"substep = True"),
    ({"damage_increment": 1.5}, r"damage_increment = 1\.5: must be a number in \(0, 1\]"),
    ({"damage_increment": -0.01}, r"damage_increment = -0\.01"),
    ({"front_increment": 0.0}, r"front_increment = 0\.0: must be a number in \(0, 1\]"),
    ({"front_increment": float("inf")}, r"front_increment = inf"),
])
def test_with_time_resolution_refuses_bad_values(kwargs, pattern):
    case = case1(n=2, end_time=0.1, **WHOLE_SQUARE)
    scene = case.scene
    with pytest.raises(ValueError, match=pattern):
        with_time_resolution(case, **kwargs)
    assert case.scene is scene  # nothing changed half-way


def test_cli_records_the_time_resolution_and_resume_keeps_it(tmp_path, capsys):
    """``ngcryo run --substep --damage-increment``: the run options in the checkpoint hold
    them; ``--resume`` with another ``--substep`` is refused by name (exit 2)."""
    out = tmp_path / "run"
    argv = ["run", "case1", "--mesh-size", "4", "--end-time", "0.02", "--no-progress",
            "--substep", "0.005", "--damage-increment", "0.004"]
    assert cli.main(argv + ["--out", str(out)]) == 0
    meta = json.loads((out / "checkpoint" / "checkpoint.json").read_text())
    run = meta["extra"]["run"]
    assert (run["substep"], run["damage_increment"]) == (0.005, 0.004)
    fingerprint = json.dumps(meta)
    assert '"substep": 0.005' in fingerprint
    capsys.readouterr()
    status = cli.main(["run", "case1", "--resume", str(out), "--substep", "0.01"])
    err = capsys.readouterr().err
    assert status == 2
    assert "--substep 0.01 differs from the interrupted run's 0.005" in err


def test_stated_defaults_are_the_cases_values():
    """The defaults written out in ``ngcryo run --help`` and in a study's parameter table
    (cli.py does not import ngcryo.cases, hence NGSolve, to build its parser) are the
    values the cases use."""
    from ngcryo.study import RUN_PARAMETERS

    help_text = " ".join(cli._parser()._subparsers._group_actions[0].choices["run"]
                         .format_help().split())
    for name, value in (("substep", THERMAL_SUBSTEP), ("damage_increment", DAMAGE_INCREMENT)):
        stated = f"(default {value:g}"
        assert stated in RUN_PARAMETERS[name][2], name
        assert stated in help_text, name
    assert f"(default {FRONT_INCREMENT:g};" in help_text
    assert f"(default {FRONT_INCREMENT:g})" in RUN_PARAMETERS["front_increment"][2]
