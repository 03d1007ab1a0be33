"""Cost against problem size: Case I wall time vs unknowns, Case IV peak memory.

    python -m benchmarks run case1-scaling [--sizes 50,100,200] [--end-time 0.3] [--repeats 3]
    python -m benchmarks run case4-memory [--maxh-divisor 585]

Every run is made in a fresh subprocess (``python -m benchmarks.scaling worker ...``), so
that the peak resident memory (``ru_maxrss``) belongs to that run alone and no cache of an
earlier run helps a later one. Nothing of the package is changed: the per-block times come
from wrapping ``Block.solve`` (wall per block), the tangent assembly (a proxy of the
BilinearForm handed to ``newton._factorize``: ``AssembleLinearization``) and
``newton._factorize`` itself (assembly + numeric factorization) in the worker process only.
"""

from __future__ import annotations

import json
import math
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

from . import report

HERE = Path(__file__).resolve().parent


# ---------------------------------------------------------------------------------------
# instrumentation (worker process only)
class _Timers:
    def __init__(self):
        self.current: list[str] = []
        self.blocks: dict[str, dict] = {}

    def entry(self, name):
        return self.blocks.setdefault(name, {"solve_s": 0.0, "solve_calls": 0,
                                             "linearize_s": 0.0, "factorize_s": 0.0,
                                             "factorizations": 0, "iterations": 0,
                                             "apply_s": 0.0, "applies": 0,
                                             "history_s": 0.0, "history_updates": 0})


class _TimedForm:
    """Forwards everything to the BilinearForm; times AssembleLinearization and Apply."""

    def __init__(self, form, entry):
        object.__setattr__(self, "_form", form)
        object.__setattr__(self, "_entry", entry)

    def Apply(self, *args, **kw):
        t0 = time.perf_counter()
        out = self._form.Apply(*args, **kw)
        self._entry["apply_s"] += time.perf_counter() - t0
        self._entry["applies"] += 1
        return out
    def AssembleLinearization(self, *args, **kw):
        t0 = time.perf_counter()
        out = self._form.AssembleLinearization(*args, **kw)
        self._entry["linearize_s"] += time.perf_counter() - t0
        return out

    def __getattr__(self, name):
        return getattr(self._form, name)


def _instrument() -> _Timers:
    """Wrap ``Block.solve`` (its form by a :class:`_TimedForm` during the call: residual
    evaluations), ``newton._factorize`` (assembly + numeric factorization) and
    ``DamageField.update_history`` (psi_0 at the history points and samples, inside the
    damage block's solve) in this process; the times and counts go to the returned timers,
    per block."""
    from ngcryo.physics import damage as damage_mod
    from ngcryo.solvers import block as block_mod
    from ngcryo.solvers import newton as newton_mod

    timers = _Timers()
    orig_solve = block_mod.Block.solve
    orig_factorize = newton_mod._factorize
    orig_history = damage_mod.DamageField.update_history

    def solve(self, *args, **kw):
        e = timers.entry(self.name)
        timers.current.append(self.name)
        form, self.a = self.a, _TimedForm(self.a, e)
        t0 = time.perf_counter()
        try:
            report = orig_solve(self, *args, **kw)
        finally:
            e["solve_s"] += time.perf_counter() - t0
            e["solve_calls"] += 1
            self.a = form
            timers.current.pop()
        e["iterations"] += report.iterations
        return report

    def factorize(a, *args, **kw):
        e = timers.entry(timers.current[-1] if timers.current else "?")
        t0 = time.perf_counter()
        inv = orig_factorize(a if isinstance(a, _TimedForm) else _TimedForm(a, e), *args, **kw)
        e["factorize_s"] += time.perf_counter() - t0  # includes the linearization
        e["factorizations"] += 1
        return inv

    def update_history(self, *args, **kw):
        e = timers.entry(timers.current[-1] if timers.current else "?")
        t0 = time.perf_counter()
        try:
            return orig_history(self, *args, **kw)
        finally:
            e["history_s"] += time.perf_counter() - t0
            e["history_updates"] += 1

    block_mod.Block.solve = solve
    newton_mod._factorize = factorize
    damage_mod.DamageField.update_history = update_history
    return timers


def _rss_gb() -> float:
    """Peak resident set size of this process so far [GB] (Linux: ru_maxrss in kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0 ** 2


def _block_dofs(sim) -> dict:
    return {b.name: {"ndof": b.fes.ndof, "free": b.freedofs.NumSet()} for b in sim.blocks}


def worker_case1(n: int, end_time: float, fixed_dt: float = 0.0) -> dict:
    """Case I to ``end_time`` with the case defaults, or (``fixed_dt`` > 0) with fixed
    mechanics/damage steps and (T, phi) substeps of ``fixed_dt`` (no damage-increment
    control: the same number of steps at every N, cut back only on failure)."""
    timers = _instrument()
    import dataclasses

    from ngcryo.cases import WHOLE_SQUARE, case1
    from ngcryo.scene import TimeStepOptions
    from ngcryo.simulation import Simulation

    t0 = time.perf_counter()
    if fixed_dt > 0:
        case = case1(**WHOLE_SQUARE, n=n, dt=fixed_dt, end_time=end_time)
        scene = dataclasses.replace(case.scene,
                                    time_step=TimeStepOptions(
                                        substep_scheme="backward-euler"))
    else:
        scene = case1(**WHOLE_SQUARE, n=n, end_time=end_time).scene
    sim = Simulation(scene)
    build = time.perf_counter() - t0
    t1 = time.perf_counter()
    steps = substeps = retries = substep_retries = passes = 0
    for info in sim.steps():
        steps += 1
        retries += info.retries
        substeps += info.report.substeps
        substep_retries += info.report.substep_retries
        passes += info.report.passes
    run = time.perf_counter() - t1
    d = sim.store.gf["d"].vec.FV().NumPy()
    return {"n": n, "end_time": end_time, "fixed_dt": fixed_dt, "build_s": build, "run_s": run,
            "steps": steps, "step_retries": retries, "substeps": substeps,
            "substep_retries": substep_retries, "staggered_passes": passes,
            "threaded": bool(sim.threaded), "d_max": float(d.max()),
            "dofs": _block_dofs(sim), "blocks": timers.blocks, "peak_rss_gb": _rss_gb()}


def worker_case4(divisor: float, phase: str) -> dict:
    """Mesh, build and first step of Case IV at maxh = L_R / divisor; peak RSS after each.

    ``phase``: ``step`` takes ``next(sim.steps())``; ``factorize`` only assembles and
    factorizes the mechanics tangent once at the initial state (for when a step is too long).
    """
    timers = _instrument()
    from ngcryo.cases import L_R, case4
    from ngcryo.geometry import kidney_mesh
    from ngcryo.simulation import Simulation

    out = {"divisor": divisor, "maxh": L_R / divisor, "phase": phase, "rss_start_gb": _rss_gb()}
    t0 = time.perf_counter()
    mesh = kidney_mesh(L_R, maxh=L_R / divisor)
    out.update(mesh_s=time.perf_counter() - t0, ne=mesh.ne, nv=mesh.nv, rss_mesh_gb=_rss_gb())
    del mesh
    if phase == "mesh":
        return out
    print(json.dumps(out), flush=True)  # progress: the driver keeps the last line on timeout
    t0 = time.perf_counter()
    case = case4(maxh=L_R / divisor)  # meshes again (the case owns its mesh)
    out.update(case_s=time.perf_counter() - t0, rss_case_gb=_rss_gb())
    t0 = time.perf_counter()
    sim = Simulation(case.scene)
    sim.initialise()
    out.update(build_s=time.perf_counter() - t0, rss_build_gb=_rss_gb(), dofs=_block_dofs(sim),
               threaded=bool(sim.threaded))
    print(json.dumps(out), flush=True)
    t0 = time.perf_counter()
    if phase == "step":  # progress every 20 s: a stopped step still tells where time went
        import threading

        done = threading.Event()

        def progress():
            while not done.wait(20.0):
                try:
                    line = json.dumps({**out, "step_running_s": time.perf_counter() - t0,
                                       "rss_step_gb": _rss_gb(), "blocks": timers.blocks})
                except RuntimeError:  # a timer dict grew while being read: next time
                    continue
                print(line, flush=True)

        threading.Thread(target=progress, daemon=True).start()
        info = next(sim.steps())
        out.update(step_dt=info.dt, step_retries=info.retries, substeps=info.report.substeps,
                   newton_iterations=info.report.newton_iterations,
                   factorizations=info.report.factorizations, passes=info.report.passes)
        done.set()
    else:
        from ngsolve import TaskManager

        from ngcryo.solvers.newton import _new_inverse

        mech = next(b for b in sim.blocks if "u" in b.symbols)
        with TaskManager():
            t1 = time.perf_counter()
            mech.a.AssembleLinearization(mech.gf.vec)
            out["linearize_s"] = time.perf_counter() - t1
            t1 = time.perf_counter()
            inv = _new_inverse(mech.a.mat, mech.freedofs, mech.inverse)
            out["factorize_s"] = time.perf_counter() - t1
        out["inverse"] = type(inv).__name__
    out.update(step_s=time.perf_counter() - t0, rss_step_gb=_rss_gb(), blocks=timers.blocks)
    return out


# ---------------------------------------------------------------------------------------
# driver (the benchmark process)
def _spawn(args: list[str], timeout: float | None = None) -> dict:
    """Run a worker; its last JSON line is the result. On ``timeout`` the worker is killed
    and its last progress line is returned with ``timed_out = True``."""
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "benchmarks.scaling", "worker", *args],
                         cwd=HERE.parent, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    timed_out = False
    try:
        stdout, stderr = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        stdout, stderr = p.communicate()
        timed_out = True
    out = None
    for ln in reversed(stdout.strip().splitlines()):  # a killed worker may cut its last line
        try:
            out = json.loads(ln)
            break
        except ValueError:
            continue
    if out is None or (p.returncode != 0 and not timed_out):
        raise RuntimeError(f"worker {args} failed:\n{stderr[-4000:]}")
    out["process_s"] = time.perf_counter() - t0
    out["timed_out"] = timed_out
    return out


def fit_exponent(x, y) -> float:
    """Least-squares slope of log y against log x."""
    lx = [math.log(v) for v in x]
    ly = [math.log(v) for v in y]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    sxx = sum((a - mx) ** 2 for a in lx)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sxx


_TP, _MECH, _DAM = "thermal+freezing", "mechanics", "damage"


def _row(runs: list[dict]) -> dict:
    """Median over repeats of one size (counts are deterministic: taken from the first)."""
    med = statistics.median
    r0 = runs[0]
    row = {"n": r0["n"], "repeats": len(runs), "wall_median_s": med(r["run_s"] for r in runs),
           "wall_min_s": min(r["run_s"] for r in runs),
           "wall_max_s": max(r["run_s"] for r in runs),
           "build_s": med(r["build_s"] for r in runs), "steps": r0["steps"],
           "step_retries": r0["step_retries"], "substeps": r0["substeps"],
           "substep_retries": r0["substep_retries"], "passes": r0["staggered_passes"],
           "threaded": r0["threaded"], "d_max": r0["d_max"],
           "peak_rss_gb": max(r["peak_rss_gb"] for r in runs)}
    row["dofs_total"] = sum(v["ndof"] for v in r0["dofs"].values())
    blocks_wall = 0.0
    for key, tag in ((_TP, "tp"), (_MECH, "mech"), (_DAM, "dam")):
        b0 = r0["blocks"].get(key, {})
        row[f"{tag}_dofs"] = r0["dofs"][key]["ndof"]
        row[f"{tag}_iterations"] = b0.get("iterations", 0)
        row[f"{tag}_factorizations"] = b0.get("factorizations", 0)
        row[f"{tag}_solve_calls"] = b0.get("solve_calls", 0)
        for q in ("solve_s", "linearize_s", "factorize_s"):
            row[f"{tag}_{q}"] = med(r["blocks"].get(key, {}).get(q, 0.0) for r in runs)
        blocks_wall += row[f"{tag}_solve_s"]
        row[f"{tag}_factorize_only_s"] = row[f"{tag}_factorize_s"] - row[f"{tag}_linearize_s"]
    row["other_s"] = row["wall_median_s"] - blocks_wall
    # unit costs: per (T, phi) substep (all substep solves incl. failed ones), per mechanics
    # Newton iteration, per mechanics factorization (assembly + factorization)
    row["per_substep_s"] = row["tp_solve_s"] / max(row["tp_solve_calls"], 1)
    row["per_mech_iteration_s"] = row["mech_solve_s"] / max(row["mech_iterations"], 1)
    row["per_mech_factorization_s"] = row["mech_factorize_s"] / max(row["mech_factorizations"], 1)
    row["per_step_s"] = row["wall_median_s"] / max(row["steps"], 1)
    row["per_tp_iteration_s"] = row["tp_solve_s"] / max(row["tp_iterations"], 1)
    row["per_dam_iteration_s"] = row["dam_solve_s"] / max(row["dam_iterations"], 1)
    return row


def run_case1_scaling(sizes, end_time, repeats, large_repeats, out: Path, cmd: str,
                      fixed_dt: float = 0.0) -> list:
    rows = []
    stem = "case1-scaling" + (f"-fixed{fixed_dt:g}" if fixed_dt > 0 else "")
    for n in sizes:
        reps = repeats if n <= 100 else large_repeats
        runs = []
        for k in range(reps):
            r = _spawn(["case1", str(n), repr(end_time), repr(fixed_dt)])
            runs.append(r)
            print(f"case1-scaling n={n} run {k + 1}/{reps}: {r['run_s']:.1f} s, "
                  f"{r['steps']} steps, {r['substeps']} substeps, "
                  f"blocks {json.dumps({k2: round(v['solve_s'], 2) for k2, v in r['blocks'].items()})}",
                  flush=True)
        rows.append(_row(runs))
        out.mkdir(parents=True, exist_ok=True)
        with open(out / f"{stem}-raw.json", "w") as fh:  # every run, for re-analysis
            json.dump({"rows": rows, "end_time": end_time, "fixed_dt": fixed_dt}, fh, indent=1)
    fits = _fits(rows)
    _write_csv(out / f"{stem}.csv", rows)
    _plot_scaling(out / f"{stem}.png", rows, fits, end_time, fixed_dt)
    report.write(stem, {"kind": "case1-scaling", "command": cmd, **report.context(),
                        "description": _case1_description(end_time, fixed_dt),
                        "end_time": end_time, "fixed_dt": fixed_dt, "rows": rows})
    return rows


def _fits(rows) -> dict:
    if len(rows) < 2:
        return {}
    x = [r["dofs_total"] for r in rows]
    fits = {"wall vs total dofs": fit_exponent(x, [r["wall_median_s"] for r in rows]),
            "wall per step vs total dofs": fit_exponent(x, [r["per_step_s"] for r in rows])}
    for tag, label in (("tp", "(T, phi)"), ("mech", "mechanics"), ("dam", "damage")):
        xb = [r[f"{tag}_dofs"] for r in rows]
        fits[f"{label} block wall vs its dofs"] = fit_exponent(
            xb, [max(r[f"{tag}_solve_s"], 1e-9) for r in rows])
    xb = [r["tp_dofs"] for r in rows]
    fits["(T, phi) per substep vs its dofs"] = fit_exponent(xb, [r["per_substep_s"]
                                                                 for r in rows])
    fits["(T, phi) per Newton iteration vs its dofs"] = fit_exponent(
        xb, [r["tp_solve_s"] / max(r["tp_iterations"], 1) for r in rows])
    fits["damage per Newton iteration vs its dofs"] = fit_exponent(
        [r["dam_dofs"] for r in rows],
        [r["dam_solve_s"] / max(r["dam_iterations"], 1) for r in rows])
    xb = [r["mech_dofs"] for r in rows]
    fits["mechanics per Newton iteration vs its dofs"] = fit_exponent(
        xb, [r["per_mech_iteration_s"] for r in rows])
    fits["mechanics per factorization (assembly + factorization) vs its dofs"] = fit_exponent(
        xb, [r["per_mech_factorization_s"] for r in rows])
    fits["mechanics numeric factorization alone vs its dofs"] = fit_exponent(
        xb, [max(r["mech_factorize_only_s"], 1e-9) / max(r["mech_factorizations"], 1)
             for r in rows])
    return fits


def _write_csv(path: Path, rows: list[dict]) -> None:
    keys = list(rows[0])
    with open(path, "w") as fh:
        fh.write(",".join(keys) + "\n")
        for r in rows:
            fh.write(",".join(f"{r[k]:.6g}" if isinstance(r[k], float) else str(r[k])
                              for k in keys) + "\n")


def _plot_scaling(path: Path, rows, fits, end_time, fixed_dt=0.0) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))  # pyplot-free (ngcryo.io.plots)
    FigureCanvasAgg(fig)
    ax, bx = fig.subplots(1, 2)
    x = [r["dofs_total"] for r in rows]
    series = [("total wall", [r["wall_median_s"] for r in rows], "wall vs total dofs"),
              ("(T, phi) block", [r["tp_solve_s"] for r in rows], None),
              ("mechanics block", [r["mech_solve_s"] for r in rows], None),
              ("damage block", [r["dam_solve_s"] for r in rows], None)]
    for label, y, fit in series:
        ax.loglog(x, y, "o-", label=label + (f" (slope {fits[fit]:.2f})" if fit else ""))
    x0, y0 = x[0], rows[0]["wall_median_s"]
    ax.loglog([x0, x[-1]], [y0, y0 * (x[-1] / x0)], "k:", label="slope 1")
    ax.loglog([x0, x[-1]], [y0, y0 * (x[-1] / x0) ** 1.2], "k--", label="slope 1.2 (target)")
    for r in rows:
        ax.annotate(f"{r['n']}$^2$ ({r['steps']} steps)", (r["dofs_total"],
                                                          r["wall_median_s"]), fontsize=7)
    ax.set_xlabel("total unknowns (all blocks); blocks at the same x")
    ax.set_ylabel("wall time [s]")
    ax.set_title(f"Case I, t = 0 to {end_time:g} s"
                 + (f", fixed steps {fixed_dt:g} s" if fixed_dt > 0 else ", case step control")
                 + ": wall per run and block", fontsize=9)
    ax.legend(fontsize=7)
    unit = [("(T, phi) per substep", "tp", "per_substep_s",
             "(T, phi) per substep vs its dofs"),
            ("(T, phi) per Newton it.", "tp", "per_tp_iteration_s",
             "(T, phi) per Newton iteration vs its dofs"),
            ("mechanics per Newton it.", "mech", "per_mech_iteration_s",
             "mechanics per Newton iteration vs its dofs"),
            ("mechanics per factorization", "mech", "per_mech_factorization_s",
             "mechanics per factorization (assembly + factorization) vs its dofs"),
            ("damage per Newton it.", "dam", "per_dam_iteration_s",
             "damage per Newton iteration vs its dofs")]
    for label, tag, key, fit in unit:
        if key not in rows[0]:
            continue
        bx.loglog([r[f"{tag}_dofs"] for r in rows], [r[key] for r in rows], "o-",
                  label=label + (f" (slope {fits[fit]:.2f})" if fit in fits else ""))
    bx.set_xlabel("unknowns of the block")
    bx.set_ylabel("wall per unit of work [s]")
    bx.set_title("unit costs (" + ", ".join(f"{r['n']}$^2$" for r in rows if r["threaded"])
                 + " threaded)", fontsize=9)
    bx.legend(fontsize=7)
    fig.savefig(path, dpi=120, bbox_inches="tight")


def replot(out: Path, end_time: float, stem: str = "case1-scaling") -> dict:
    """Recompute the fits, CSV and PNG from ``<stem>-raw.json`` (no runs)."""
    with open(out / f"{stem}-raw.json") as fh:
        rows = json.load(fh)["rows"]
    for r in rows:
        r["per_tp_iteration_s"] = r["tp_solve_s"] / max(r["tp_iterations"], 1)
        r["per_dam_iteration_s"] = r["dam_solve_s"] / max(r["dam_iterations"], 1)
    fits = _fits(rows)
    _write_csv(out / f"{stem}.csv", rows)
    _plot_scaling(out / f"{stem}.png", rows, fits, end_time)
    return fits


def _case1_description(end_time: float, fixed_dt: float) -> str:
    """What a case1-scaling run does (its record's description)."""
    from ngcryo.cases import DEFAULTS

    what = (f"`case1(n=N, grading=0, quarter=False, dt={fixed_dt:g}, end_time={end_time:g})` with "
            f"`time_step = "
            f"TimeStepOptions()`: fixed mechanics/damage steps and (T, phi) substeps of "
            f"{fixed_dt:g} s, no damage-increment control, so every N does the same steps"
            if fixed_dt > 0 else
            f"`case1(n=N, grading=0, quarter=False, end_time={end_time:g})`, the case "
            f"defaults: multirate (T, phi) "
            f"substeps <= {DEFAULTS.substep:g} s, damage-controlled mechanics/damage steps")
    return (f"Case I ({what}) from t = 0 to {end_time:g} s; wall of `Simulation.steps()` "
            "(building the spaces and forms excluded, column build), each run in a fresh "
            "process; per-block walls by wrapping `Block.solve`, tangent assembly and "
            "factorization by wrapping `newton._factorize` in the benchmark process")


def run_case4_memory(divisor: float, phase: str, out: Path, cmd: str,
                     timeout: float = 1200.0, fallback: bool = True) -> dict:
    """``phase`` step: if the worker (meshing, set-up and first step) takes longer than
    ``timeout`` s, it is stopped and (``fallback``) one mechanics assembly + factorization
    is measured instead (both reported)."""
    r = _spawn(["case4", repr(divisor), phase], timeout=timeout if phase == "step" else None)
    print(json.dumps(r, indent=1), flush=True)
    if r["timed_out"] and not fallback:
        r = {**r, "step_timed_out_after_s": timeout, "stopped_step": r, "phase": "stopped"}
    elif r["timed_out"]:
        r = {**_spawn(["case4", repr(divisor), "factorize"]),
             "step_timed_out_after_s": timeout, "stopped_step": r}
        print(json.dumps(r, indent=1), flush=True)
    report.write("case4-memory", {"kind": "case4-memory", "command": cmd,
                                  **report.context(), **r}, out)
    return r


def main(argv) -> int:
    if argv[:1] == ["replot"]:  # python -m benchmarks.scaling replot END_TIME
        stem = argv[2] if len(argv) > 2 else "case1-scaling"
        for k, v in replot(HERE / "results", float(argv[1]), stem).items():
            print(f"{k}: {v:.3f}")
        return 0
    if argv[:1] != ["worker"]:
        print("usage: python -m benchmarks run case1-scaling|case4-memory", file=sys.stderr)
        return 2
    kind = argv[1]
    if kind == "case1":
        out = worker_case1(int(argv[2]), float(argv[3]),
                           float(argv[4]) if len(argv) > 4 else 0.0)
    else:
        out = worker_case4(float(argv[2]), argv[3])
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
