"""Run a validation end to end: simulate, compare with the truth, write CSV, PNG, JSON.

``ngcryo validate stefan|uniaxial|sent [--full] [--out DIR]`` calls :func:`run_validation`.
The default sizes are the CI sizes of the tests; ``--full`` runs the documented full-size
configuration (see docs/validation.md for the numbers each produced).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..io import atomic_path, figure, save_figure, write_csv

__all__ = ["VALIDATIONS", "run_validation", "MIEHE_CSV"]

MIEHE_CSV = Path(__file__).with_name("data") / "miehe2010_sent_tension.csv"

#: configurations: (CI size, full size)
STEFAN_SIZES = {"ci": [(200, 0.2), (400, 0.1)], "full": [(400, 0.1), (800, 0.05)]}
SENT_SIZES = {
    "ci": [dict(l=0.015e-3, h_fine=0.0075e-3, coarse_step=2e-4 * 1e-3, fine_step=2e-5 * 1e-3,
                switch=5.0e-6)],
    # full: the CI increments (converged staggered steps make the curve insensitive to them)
    # on meshes with h = l/4 along the crack path, for both of the paper's length scales
    "full": [dict(l=0.015e-3, h_fine=0.00375e-3, coarse_step=2e-4 * 1e-3, fine_step=2e-5 * 1e-3,
                  switch=5.0e-6),
             dict(l=0.0075e-3, h_fine=0.001875e-3, coarse_step=2e-4 * 1e-3,
                  fine_step=2e-5 * 1e-3, switch=5.0e-6)],
}


def validate_uniaxial(out: Path, full: bool = False) -> dict:
    """Paper §4.2: P22(lambda_2) against eq. P22; P11 = 0."""
    from .uniaxial import run_uniaxial, uniaxial_scene

    n, steps = (40, 50) if full else (8, 10)
    t0 = time.perf_counter()
    r = run_uniaxial(uniaxial_scene(n=n, steps=steps))
    wall = time.perf_counter() - t0
    rel = [abs(a / b - 1.0) for a, b in zip(r["P22"], r["P22_exact"])]
    write_csv(out / "uniaxial.csv", {k: r[k] for k in ("lambda2", "P22", "P22_exact", "P11_max",
                                                       "lambda1", "lambda1_exact")},
              header="Uniaxial plane-strain neo-Hookean (paper 4.2); stresses in Pa")
    fig, ax = figure((5, 3.6))
    lam = np.linspace(1.0, max(r["lambda2"]), 100)
    from ..parameters import representative_cases
    from .uniaxial import analytical_P22

    el = representative_cases().elastic
    ax.plot(lam, [analytical_P22(v, el) / 1e3 for v in lam], "k-", label="analytical, eq. (P22)")
    ax.plot(r["lambda2"], np.array(r["P22"]) / 1e3, "o", mfc="none", label="ngcryo")
    ax.set_xlabel(r"$\lambda_2$")
    ax.set_ylabel(r"$P_{22}$ [kPa]")
    ax.legend()
    ax.set_title(f"uniaxial plane strain, max rel. error {max(rel):.1e}")
    save_figure(fig, out / "uniaxial.png")
    return {"max_rel_error_P22": max(rel), "max_abs_P11_Pa": max(r["P11_max"]),
            "mesh": f"{n}x{n} quads", "steps": steps, "wall_s": wall}


def validate_stefan(out: Path, full: bool = False) -> dict:
    """Paper §4.3: front position vs the Neumann solution, three mobilities."""
    from .stefan import run_stefan

    sizes = STEFAN_SIZES["full" if full else "ci"]
    taus = (0.05, 0.1, 0.25, 0.5, 0.75, 1.0)
    summary, curves = {}, {}
    for M in (1e-6, 1e-5, 1e-4):
        for n, dt in (sizes if M == 1e-6 else sizes[:1]):
            t0 = time.perf_counter()
            r = run_stefan(M, n, dt, taus)
            r["wall_s"] = time.perf_counter() - t0
            curves[(M, n, dt)] = r
    columns = {"M": [], "n": [], "dt": [], "tau": [], "front_over_LR": [],
               "neumann_over_LR": [], "rel_error": []}
    for (M, n, dt), r in curves.items():
        for tau, s, s_ex in zip(r["tau"], r["front"], r["neumann"]):
            for k, v in zip(columns, (M, n, dt, tau, s, s_ex, s / s_ex - 1.0)):
                columns[k].append(v)
        summary[f"M={M:g} n={n} dt={dt:g}"] = {
            "rel_error_tau1": r["front"][-1] / r["neumann"][-1] - 1.0,
            "steps": r["steps"], "wall_s": r["wall_s"]}
    (n1, dt1), (n2, dt2) = sizes
    a, b = curves[(1e-6, n1, dt1)]["front"][-1], curves[(1e-6, n2, dt2)]["front"][-1]
    summary["discretization_change_tau1"] = abs(b / a - 1.0)
    write_csv(out / "stefan.csv", columns,
              header="Stefan front (paper 4.3): phi = 0.5 position / L_R vs tau = t/t_R")
    fig, ax = figure((5, 3.6))
    tau = np.linspace(0, 1, 200)
    ax.plot(tau, 2 * _lambda() * np.sqrt(tau), "k-", label="Neumann (sharp interface)")
    for (M, n, dt), r in curves.items():
        if (n, dt) == sizes[-1] or M != 1e-6:
            ax.plot(r["tau"], r["front"], "o--", mfc="none", label=f"ngcryo M = {M:g}")
    ax.set_xlabel(r"$\tau = t/t_R$")
    ax.set_ylabel(r"front position $X_1/L_R$")
    ax.legend()
    save_figure(fig, out / "stefan.png")
    return summary


def _lambda() -> float:
    from ..parameters import solidification_validation
    from .stefan import neumann_lambda

    th = solidification_validation().thermal
    return neumann_lambda(th.C_v * 0.01 * th.T_m / th.L)


def validate_sent(out: Path, full: bool = False) -> dict:
    """Paper §4.4: SENT load-displacement curve against Miehe et al. 2010."""
    from .sent import load_program, read_reference, run_sent, sent_scene

    U_ref, F_ref = read_reference(MIEHE_CSV)
    summary, runs = {}, []
    for cfg in SENT_SIZES["full" if full else "ci"]:
        program = load_program(cfg["coarse_step"], cfg["fine_step"], switch=cfg["switch"],
                               end=7e-6)
        t0 = time.perf_counter()
        r = run_sent(sent_scene(cfg["l"], cfg["h_fine"], program=program))
        r["wall_s"] = time.perf_counter() - t0
        key = f"l={cfg['l'] * 1e3:g}mm h={cfg['h_fine'] * 1e3:g}mm"
        summary[key] = {"peak_kN": r["peak_kN"], "U_at_peak_mm": r["U_at_peak_mm"],
                        "rel_error_peak": r["peak_kN"] / F_ref.max() - 1.0,
                        "elements": r["elements"], "steps": r["steps"],
                        "unconverged_steps": r["unconverged_steps"], "wall_s": r["wall_s"]}
        write_csv(out / f"sent_l{cfg['l'] * 1e3:g}mm.csv",
                  {"U_mm": r["U_mm"], "F_kN": r["F_kN"]},
                  header=f"SENT (paper 4.4), {key}; reaction per 1 mm thickness")
        runs.append((key, r))
    fig, ax = figure((5, 3.6))
    ax.plot(U_ref, F_ref, "k-", label="Miehe et al. 2010 (digitized)")
    for key, r in runs:
        ax.plot(r["U_mm"], r["F_kN"], "--", label=f"ngcryo {key}")
    ax.set_xlabel("top displacement U [mm]")
    ax.set_ylabel("reaction F [kN]")
    ax.legend(fontsize=8)
    save_figure(fig, out / "sent.png")
    return summary


VALIDATIONS = {"uniaxial": validate_uniaxial, "stefan": validate_stefan, "sent": validate_sent}


def run_validation(name: str, out: str | Path = "results/validation", full: bool = False) -> dict:
    """Run one validation, write ``<name>.csv``, ``<name>.png`` and ``<name>.json`` in out."""
    if name not in VALIDATIONS:
        raise ValueError(f"validation {name!r}: allowed {sorted(VALIDATIONS)}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = VALIDATIONS[name](out, full)
    with atomic_path(out / f"{name}.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    return summary
