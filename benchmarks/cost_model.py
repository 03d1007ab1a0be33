"""Cost model of Case I: what one call of each solver operation costs, per block, on a
window of a running case, and what the counts of a whole run then cost.

    python -m benchmarks run case1-cost --checkpoint DIR [--steps 5] [--repeats 3]
                                        [--summary RUN/summary.json]

Loads a Case I checkpoint (``DIR``, as ``case1-window``), takes one warm-up step, then
times ``--steps`` steps in a fresh subprocess per repeat with the operations wrapped in the
worker only (``benchmarks.scaling._instrument``: residual evaluations ``Apply``, tangent
assemblies ``AssembleLinearization``, numeric factorizations ``Update``, the damage
history's psi_0 evaluations; "other" is the rest of a block's solves: back-solves, norms,
predictors, boundary data). Per block it reports the calls per unit of work ((T, phi): per
substep; mechanics and damage: per staggered pass) and the median cost per call; the raw
timers of every repeat go to ``<--out>/case1-cost.json``.

With ``--summary`` (a whole run's summary.json at the same mesh) the per-unit costs times
that run's units (its accepted substeps and passes; its retried attempts are not in those
counts, so the projection is a lower bound where the window has no more retries than the
run) give each block's projected wall next to the
run's measured one -- the check that the window represents the run -- and the floor that
a wall target leaves for each block.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from datetime import date
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: the unit of work of each block: its solve calls ((T, phi): one per substep; the
#: quasi-static blocks: one per staggered pass)
UNITS = {"thermal+freezing": "substep", "mechanics": "pass", "damage": "pass"}


def worker(folder: str, steps: int) -> dict:
    import time

    import numpy as np

    from .scaling import _block_dofs, _instrument
    from .window import load_case1

    sim, meta, n = load_case1(folder)
    it = sim.steps()
    next(it)  # warm-up: the first factorizations after loading
    timers = _instrument()  # (class-level wrappers: the running generator sees them)
    t0 = time.perf_counter()
    passes = substeps = retries = 0
    for k, info in enumerate(it):
        passes += info.report.passes
        substeps += info.report.substeps
        retries += info.retries
        if k + 1 >= steps:
            break
    return {"wall_s": time.perf_counter() - t0, "n": n, "t_start": meta["t"], "t_end": sim.t,
            "steps": steps, "passes": passes, "substeps": substeps, "retries": retries,
            "blocks": timers.blocks, "dofs": _block_dofs(sim),
            "d_max": float(np.max(sim.store.gf["d"].vec.FV().NumPy()))}


def per_call(entry: dict) -> dict:
    """Cost per call of each operation of one block's timers, and its "other" time."""
    f = max(entry["factorizations"], 1)
    other = (entry["solve_s"] - entry["apply_s"] - entry["factorize_s"] - entry["history_s"])
    return {"apply": entry["apply_s"] / max(entry["applies"], 1),
            "assembly": entry["linearize_s"] / f,
            "factorization": (entry["factorize_s"] - entry["linearize_s"]) / f,
            "history": entry["history_s"] / max(entry["history_updates"], 1),
            "other": other}


def run_cost(folder: str, steps: int, repeats: int, cmd: str, summary: str = "",
             out_dir: Path | None = None) -> dict:
    """Run the workers, append the cost table (and the projection) to RESULTS.md; the
    workers' raw timers go to ``out_dir/case1-cost.json``."""
    from ngcryo import checkpoint

    from .scaling import _append, _machine

    whole = None
    if summary:  # checked before any run: the same mesh as the checkpoint
        whole = json.loads(Path(summary).read_text())
        elements = checkpoint.read_metadata(folder)["fingerprint"]["elements"]
        if whole.get("elements") != elements:
            raise ValueError(f"case1-cost: --summary {summary} has {whole.get('elements')} "
                             f"elements, the checkpoint {folder} {elements}: the run must "
                             "have the checkpoint's mesh")
    runs = []
    for _ in range(repeats):
        p = subprocess.run([sys.executable, "-m", "benchmarks.cost_model", folder, str(steps)],
                           cwd=HERE.parent, capture_output=True, text=True)
        if p.returncode != 0:
            raise RuntimeError(f"case1-cost worker failed:\n{p.stderr[-4000:]}")
        runs.append(json.loads(p.stdout.strip().splitlines()[-1]))
        print(json.dumps(runs[-1]), flush=True)
    r0 = runs[0]
    lines = [f"\n## case1-cost ({date.today().isoformat()})\n",
             f"Case I at {r0['n']}^2, {steps} steps from the checkpoint at t = "
             f"{r0['t_start']:.4g} s (to {r0['t_end']:.4g} s: {r0['substeps']} (T, phi) "
             f"substeps, {r0['passes']} staggered passes, {r0['retries']} retried steps), after "
             "one warm-up step, each repeat in a fresh process; operations timed by wrappers in "
             "the worker (benchmarks/cost_model.py). Calls are per unit of work ((T, phi): "
             "substep; mechanics, damage: staggered pass; the units of retried attempts "
             "included); costs are medians over the repeats "
             "of the mean per call; \"other\" (back-solves, norms, predictors, boundary data) "
             "and the block's wall are per unit.\n",
             f"Command: `{cmd}`; machine: {_machine()}; {repeats} runs, window wall median "
             f"{statistics.median(r['wall_s'] for r in runs):.1f} s, max d "
             f"{r0['d_max']:.10g}.\n",
             "| block | unknowns | unit | per unit: Newton its / residuals / factorizations "
             "/ psi_0 updates | apply [s] | tangent assembly [s] | numeric factorization [s] "
             "| psi_0 update [s] | other per unit [s] | wall per unit [s] |",
             "| --- " * 10 + "|"]
    per_unit = {}
    for name, unit in UNITS.items():
        if name not in r0["blocks"]:
            continue
        e0 = r0["blocks"][name]
        u = max(e0["solve_calls"], 1)  # the units done, of retried attempts too
        costs = [per_call(r["blocks"][name]) for r in runs]
        med = {k: statistics.median(c[k] for c in costs) for k in costs[0]}
        wall = statistics.median(r["blocks"][name]["solve_s"] for r in runs) / u
        per_unit[name] = wall
        lines.append(
            f"| {name} | {r0['dofs'][name]['ndof']:,} | {unit} | {e0['iterations'] / u:.2f} / "
            f"{e0['applies'] / u:.2f} / {e0['factorizations'] / u:.2f} / "
            f"{e0['history_updates'] / u:.2f} | {med['apply']:.3f} | "
            + (f"{med['assembly']:.3f} | {med['factorization']:.3f} | "
               if e0["factorizations"] else "– | – | ")
            + (f"{med['history']:.3f}" if e0["history_updates"] else "–")
            + f" | {med['other'] / u:.3f} | {wall:.3f} |")
    out = {"runs": runs, "per_unit_s": per_unit}
    if summary:
        out["projection"] = _projection(lines, per_unit, whole, summary)
    _append(lines)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "case1-cost.json").write_text(json.dumps(out, indent=1))
    return out


def _projection(lines: list, per_unit: dict, s: dict, path: str) -> dict:
    """Per-unit cost times a whole run's units, against that run's measured block walls."""
    units = {"substep": s["substeps"], "pass": s["passes"]}
    lines += ["", f"Projection on the whole run of `{path}` ({s['steps']} steps, "
              f"{s['substeps']} substeps, {s['passes']} passes, {s['retries']} retries; "
              f"its time stepping {s['step_wall']:.0f} s):", "",
              "| block | units | projected [s] | measured [s] | measured / projected |",
              "| --- " * 5 + "|"]
    rows = {}
    for name, cost in per_unit.items():
        unit = UNITS[name]
        projected = cost * units[unit]
        measured = s["block_wall"].get(name, 0.0)
        rows[name] = (projected, measured)
        lines.append(f"| {name} | {units[unit]} {unit}{'es' if unit == 'pass' else 's'} | {projected:.0f} | {measured:.0f} | "
                     f"{measured / projected:.2f} |")
    total = sum(p for p, _ in rows.values())
    lines.append(f"| all blocks | | {total:.0f} | "
                 f"{sum(m for _, m in rows.values()):.0f} | "
                 f"{sum(m for _, m in rows.values()) / total:.2f} |")
    return rows


if __name__ == "__main__":
    print(json.dumps(worker(sys.argv[1], int(sys.argv[2]))))
