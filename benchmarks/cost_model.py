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


def unit_costs(runs: list[dict]) -> dict:
    """Per block of the workers' ``runs``: its unit, unknowns, calls per unit (of the first
    run), the median over the runs of the mean cost per call, and the median wall per unit."""
    r0 = runs[0]
    out = {}
    for name, unit in UNITS.items():
        if name not in r0["blocks"]:
            continue
        e0 = r0["blocks"][name]
        u = max(e0["solve_calls"], 1)  # the units done, of retried attempts too
        costs = [per_call(r["blocks"][name]) for r in runs]
        out[name] = {"unit": unit, "ndof": r0["dofs"][name]["ndof"],
                     "calls": {k: e0[k] / u for k in ("iterations", "applies",
                                                      "factorizations", "history_updates")},
                     "cost": {k: statistics.median(c[k] for c in costs) for k in costs[0]},
                     "other": statistics.median(c["other"] for c in costs) / u,
                     "wall": statistics.median(r["blocks"][name]["solve_s"] for r in runs) / u}
    return out


#: what the record keeps of a whole run's summary.json (``--summary``)
SUMMARY_KEYS = ("steps", "substeps", "passes", "retries", "step_wall", "block_wall")


def projection(per_unit: dict, summary: dict) -> dict:
    """block -> (projected, measured) wall of a whole run: the per-unit wall times the run's
    units, against the run's measured block wall."""
    units = {"substep": summary["substeps"], "pass": summary["passes"]}
    return {name: (cost * units[UNITS[name]], summary["block_wall"].get(name, 0.0))
            for name, cost in per_unit.items()}


def run_cost(folder: str, steps: int, repeats: int, cmd: str, summary: str = "",
             out_dir: Path | None = None) -> dict:
    """Run the workers and write the record ``case1-cost.json`` (kind ``case1-cost``: the
    workers' raw timers and, with ``summary``, that run's counts and the projection) to
    ``out_dir`` (default benchmarks/results); render RESULTS.md."""
    from ngcryo import checkpoint

    from . import report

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
    per_unit = {name: c["wall"] for name, c in unit_costs(runs).items()}
    out = {"kind": "case1-cost", "command": cmd, **report.context(), "steps": steps,
           "repeats": repeats, "runs": runs, "per_unit_s": per_unit}
    if whole is not None:
        out.update(summary_path=summary, summary={k: whole[k] for k in SUMMARY_KEYS},
                   projection=projection(per_unit, whole))
    report.write("case1-cost", out, out_dir or report.RESULTS)
    return out


if __name__ == "__main__":
    print(json.dumps(worker(sys.argv[1], int(sys.argv[2]))))
