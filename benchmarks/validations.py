"""Work-precision entries for the SENT validation (paper 4.4) and Case IV (paper 5.4)."""

from __future__ import annotations

import json
from pathlib import Path

MM = 1e-3
SENT_L = 0.015 * MM  #: AT2 length scale of the SENT runs [m]


def sent_configs(quick: bool):
    """(label, kwargs): crack-band mesh h = l/k and load increments (coarse / fine, mm)."""
    if quick:
        cases = [(1, 5e-4, 5e-5), (2, 5e-4, 5e-5), (1, 2e-4, 2e-5)]
    else:
        cases = [(1, 2e-4, 2e-5), (2, 2e-4, 2e-5), (4, 2e-4, 2e-5),
                 (2, 5e-4, 5e-5), (2, 1e-4, 1e-5)]
    return [(f"h=l/{k} dU={c:g}/{f:g} mm", dict(k=k, coarse_mm=c, fine_mm=f))
            for k, c, f in cases]


def sent_run(k, coarse_mm, fine_mm):
    """Peak reaction vs Miehe et al. 2010 (0.701 kN); the runner's program to 7e-3 mm."""
    from ngcryo.validation.sent import REFERENCE_PEAK_KN, load_program, run_sent, sent_scene

    program = load_program(coarse_mm * MM, fine_mm * MM, switch=5e-3 * MM, end=7e-3 * MM)
    r = run_sent(sent_scene(SENT_L, SENT_L / k, program=program))
    return {"error": abs(r["peak_kN"] / REFERENCE_PEAK_KN - 1.0), "steps": r["steps"],
            "peak_kN": r["peak_kN"], "U_at_peak_mm": r["U_at_peak_mm"],
            "elements": r["elements"], "unconverged_steps": r["unconverged_steps"]}


#: Case IV: reference maxh = L_R / CASE4_REF_DIVISOR
CASE4_REF_DIVISOR = 80
_CASE4_REFERENCE: dict = {}


def case4_configs(quick: bool):
    """(label, kwargs): maxh = L_R / divisor at a fixed end time [s]."""
    from ngcryo.cases import L_R
    from ngcryo.parameters import representative_cases

    t_R = representative_cases().thermal.reference_time(L_R)
    end = 0.2 if quick else 0.00356 * t_R  # the paper's first instant
    _case4_reference(end)  # here, once per benchmark run: outside the timed calls
    return [(f"maxh=L_R/{n} t={end:.3g}s", dict(divisor=n, end_time=end))
            for n in (20, 30, 40, 60)]


def _case4_reference(end_time):
    if end_time not in _CASE4_REFERENCE:
        _CASE4_REFERENCE[end_time] = _case4_state(CASE4_REF_DIVISOR, end_time)
    return _CASE4_REFERENCE[end_time]


def _case4_state(divisor, end_time):
    from ngcryo import Simulation
    from ngcryo.cases import L_R, case4
    from ngcryo.output import line_profile

    case = case4(maxh=L_R / divisor, end_time=end_time)
    sim = Simulation(case.scene)
    sim.run()
    d = line_profile(sim, *case.line, n=201, names=["d"])["d"]  # NaN outside the mesh
    return (float(sim.store.gf["d"].vec.FV().NumPy().max()), d, sim.step_count,
            case.scene.mesh.ne)


def case4_run(divisor, end_time):
    """Max d (whole sample) and d on the line X2 = 0 vs a maxh = L_R/80 run, same time."""
    import numpy as np

    ref_max, ref_line, _, ref_ne = _case4_reference(end_time)
    d_max, d_line, steps, ne = _case4_state(divisor, end_time)
    return {"error": abs(d_max / ref_max - 1.0), "steps": steps,
            "line_linf": float(np.nanmax(np.abs(d_line - ref_line))),
            "d_max": d_max, "d_max_reference": ref_max, "triangles": ne,
            "triangles_reference": ref_ne}


SENT_DESCRIPTION = (
    "SENT (paper 4.4, l = 0.015 mm, AT2): peak reaction against Miehe et al. 2010's "
    "0.701 kN, over the crack-band mesh size h_fine = l/k and the load increments "
    "(coarse to U = 5e-3 mm / fine after; the validation runner uses 2e-4 / 2e-5 mm); "
    "--quick: h = l and l/2 at 5e-4 / 5e-5 mm, h = l at 2e-4 / 2e-5 mm. The error includes the model error "
    "(AT2 with l = 0.015 mm against Miehe's curve; results/full/sent.json: -1.6 % at h = l/4), "
    "so it flattens there")
CASE4_DESCRIPTION = (
    "Case IV (kidney, paper 5.4): max d over the sample at a fixed time against a run on "
    f"maxh = L_R/{CASE4_REF_DIVISOR} to the same time (computed once, before the timed runs); line_linf = max |d - "
    "d_ref| on the line X2 = 0 (201 points); --quick: t = 0.2 s, else t = 0.61 s "
    "(tau = 0.00356). Same step control on every mesh, but its adaptive steps differ "
    "between meshes (steps column), so the error is the mesh error plus some step error")


#: the reference of ``case4-full``: the summary of ``ngcryo run case4 --mesh-size 1.71e-5``
#: (313,584 triangles, the paper's size; code at 575d51f, docs/cases.md)
CASE4_PAPER_SUMMARY = (Path(__file__).resolve().parents[1] / "docs" / "figures" / "cases"
                       / "case4_paper_summary.json")
CASE4_FULL_DESCRIPTION = (
    "Case IV (kidney, paper 5.4) over the whole run (tau = 0.00712, 1.22 s) with the case's "
    "defaults: max d over the sample against the run at the paper's mesh size (313,584 "
    "triangles, max d 0.50911, docs/figures/cases/case4_paper_summary.json, "
    "without the step predictor); its steps come from the same damage-increment control, "
    "so the error is the mesh error plus the step-sequence error; --quick: maxh = L_R/20, "
    "L_R/40, L_R/80, else also L_R/160")


def case4_full_configs(quick: bool):
    """(label, kwargs): maxh = L_R / divisor, whole run."""
    return [(f"maxh=L_R/{n}", dict(divisor=n))
            for n in ((20, 40, 80) if quick else (20, 40, 80, 160))]


def case4_full_run(divisor):
    """Max d at the end vs the paper-mesh run; solver counts of the run."""
    from ngcryo import Simulation
    from ngcryo.cases import L_R, case4
    from ngcryo.output import summary

    ref = json.loads(CASE4_PAPER_SUMMARY.read_text())
    case = case4(maxh=L_R / divisor)
    sim = Simulation(case.scene)
    sim.run()
    d_max = float(sim.store.gf["d"].vec.FV().NumPy().max())
    digest = summary(sim)  # the run's counters, summed over its steps
    return {"error": abs(d_max / ref["d_max"] - 1.0), "steps": sim.step_count,
            "retries": digest["retries"],
            "mech_its": digest["newton_iterations"].get("mechanics", 0),
            "mech_facts": digest["block_factorizations"].get("mechanics", 0),
            "d_max": d_max, "d_max_reference": ref["d_max"], "triangles": case.scene.mesh.ne,
            "triangles_reference": ref["elements"]}
