"""Single-edge-notched tension test (paper §4.4) against Miehe et al. (2010).

Specimen: Miehe's 1 x 1 mm square with a horizontal slit of length a = 0.5 mm at mid-height
(``ngcryo.geometry.sent_mesh``; the paper's table gives a height 2h with h = 1 mm, which
contradicts the specimen it compares with -- ngcryo uses Miehe's). Isothermal, phi = 1:
only mechanics (small-strain linear elasticity, E = 210 GPa, nu = 0.3) and AT2 damage
(G_c = 2.7 N/mm) are built, with no tension/compression split (the paper's model).

Boundary conditions (Miehe 2010, Fig. 7): bottom fixed (u = 0); top edge moved vertically,
u_2 = U, u_1 = 0. Load program: U in steps of 1e-5 mm to 5e-3 mm, then 1e-6 mm (Miehe's
increments) by default; the validation runner uses 2e-4 mm / 2e-5 mm. The staggered scheme is iterated to
convergence in every step (rel. L2 change of d < 1e-4), so the curve does not depend on the
increment the way a single-pass scheme does.

Reaction: the discrete top reaction per unit thickness [N/m], reported in kN for Miehe's
1 mm thickness (F[kN] = R[N/m] * 1e-3 m / 1e3).

Reference: ``ngcryo/validation/data/miehe2010_sent_tension.csv`` (package data; the
digitized Miehe et al. 2010 curve, peak 0.701 kN at U = 0.00555 mm).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..geometry import sent_mesh
from ..parameters import sent_validation
from ..scene import DisplacementBC, Scene, TimeStepOptions
from ..pipeline import Callback, RunLoop
from ..simulation import Simulation
from ..solvers.staggered import StaggeredOptions

__all__ = ["load_program", "sent_scene", "run_sent", "read_reference", "REFERENCE_PEAK_KN"]

MM = 1e-3
REFERENCE_PEAK_KN = 0.701  #: Miehe et al. 2010, peak of the digitized curve (0.70117 kN)


def load_program(coarse_step: float = 1e-5 * MM, fine_step: float = 1e-6 * MM,
                 switch: float = 5e-3 * MM, end: float = 6.5e-3 * MM):
    """Knots (pseudo-time = step number, U) of a piecewise-linear load program."""
    n1 = int(round(switch / coarse_step))
    n2 = int(round((end - switch) / fine_step))
    steps = np.arange(n1 + n2 + 1, dtype=float)
    U = np.where(steps <= n1, steps * coarse_step, switch + (steps - n1) * fine_step)
    return steps, U


def sent_scene(l: float = 0.015 * MM, h_fine: float | None = None, order: int = 1,
               program=None, max_staggered: int = 100) -> Scene:
    """The §4.4 scene; ``h_fine`` defaults to l / 2 along the crack path.

    In the step where the crack runs unstably through the ligament, alternate minimization
    needs thousands of passes (the relative change of d decays like 1/k); that step is
    accepted after ``max_staggered`` passes (``accept_on_max``) and the propagation goes on
    in the next steps. The steps before the peak are converged to rel_tol = 1e-4; the
    number of unconverged steps is reported by :func:`run_sent`.

    Without the mechanics step predictor (``TimeStepOptions.step_predictor``): the first
    pass of a step is linear elasticity with d frozen, solved at once from the lifted
    boundary increment, and an extrapolated guess only made the kept factorization's chord
    steps longer -- h = l/2, increments 5e-4 / 5e-5 mm, first 12 steps: mechanics
    iterations 352 -> 656, mechanics wall 14.3 -> 23.3 s, the same d to 5e-10
    (``python -m benchmarks.step_predictor sent --steps 12``).
    """
    material = sent_validation(l)
    mesh = sent_mesh(h_fine or l / 2.0)
    steps, U = program if program is not None else load_program()
    top = lambda t: float(np.interp(t, steps, U))
    return Scene(mesh=mesh, material=material, physics=("mechanics", "damage"),
                 end_time=float(steps[-1]), dt=1.0,
                 displacement=[DisplacementBC("bottom", 0, 0.0), DisplacementBC("bottom", 1, 0.0),
                               DisplacementBC("top", 0, 0.0), DisplacementBC("top", 1, top)],
                 mechanics_formulation="displacement", displacement_order=order,
                 groups=[["mechanics"], ["damage"]],
                 staggered=StaggeredOptions(max_its=max_staggered, rel_tol=1e-4,
                                            accept_on_max=True),
                 time_step=TimeStepOptions(step_predictor=False),
                 name=f"sent_l{l / MM:g}mm")


def run_sent(scene: Scene, stop_after_drop: float = 0.5, progress=None) -> dict:
    """Run the scene; return U [mm], F [kN] per step, the peak and the cost.

    Stops once the load has fallen below ``stop_after_drop`` times its peak (the specimen
    is broken; the rest of the curve is zero).
    """
    sim = Simulation(scene)
    out = {"U_mm": [0.0], "F_kN": [0.0], "passes": [], "max_d": [], "unconverged_steps": 0}
    top = next(bc for bc in scene.displacement if bc.region == "top" and bc.component == 1)

    def record(loop, info):
        U = top.value(info.time)
        F = sim.reaction_force("top", 1) * MM / 1e3
        out["U_mm"].append(U / MM)
        out["F_kN"].append(F)
        out["passes"].append(info.report.passes)
        out["unconverged_steps"] += 0 if info.report.converged else 1
        out["max_d"].append(float(sim.store.gf["d"].vec.FV().NumPy().max()))
        if progress:
            progress(info, U, F)
        peak = max(out["F_kN"])
        return F < stop_after_drop * peak and peak > 0  # broken: stop

    loop = RunLoop(sim, [Callback(record)]).run()
    if loop.failure is not None:
        raise loop.failure
    i = int(np.argmax(out["F_kN"]))
    out["peak_kN"] = out["F_kN"][i]
    out["U_at_peak_mm"] = out["U_mm"][i]
    out["steps"] = sim.step_count
    out["ndof"] = {s: V.ndof for s, V in sim.store.spaces.items()}
    out["elements"] = scene.mesh.ne
    return out


def read_reference(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(U [mm], F [kN]) of the digitized Miehe et al. 2010 curve."""
    rows = [r for r in csv.reader(l for l in Path(path).read_text().splitlines()
                                  if l and not l.startswith("#"))]
    data = np.array([[float(a), float(b)] for a, b in rows[1:]])
    return data[:, 0], data[:, 1]
