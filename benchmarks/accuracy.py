"""Case I damage against mesh size, for the candidate causes of its mesh dependence.

    python -m benchmarks.accuracy diagnose [--grid NAME] [--threads N] [--out benchmarks/results]
    python -m benchmarks.accuracy report [--out benchmarks/results] [--write docs/accuracy.md]
    python -m benchmarks.accuracy strip [--out benchmarks/results]

``diagnose`` runs Case I (paper §5.1) on a sequence of meshes for each variant of
``VARIANTS`` -- the damage-driving psi_0 evaluated from the displacement or from the
pressure (``Scene.history_energy``), uniform or edge-graded cells, the paper's temperature
jump or a boundary ramp -- and stores one JSON per run in ``<out>/case1-diagnosis/`` (a run
already stored is not run again: the grid resumes where a killed one stopped). ``report``
renders the tables of docs/accuracy.md from those files: max d per mesh, its location, the
observed order and the Richardson estimate of the limit (``ngcryo.convergence``).
``strip`` measures the largest history H of a strip frozen across a sharp front against
its exact uniaxial solution (``strip_history``, ``exact_psi0``; tests/test_history_energy.py
asserts the same) and writes ``<out>/strip-history.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: variant -> (history_energy, grading beta, boundary ramp [s], history rule order[,
#: material overrides]); the default is "pressure" (history at the 25 Gauss points of an
#: order-4 rule per quad)
VARIANTS = {
    "displacement": ("displacement", 0.0, 0.0, 4),
    "pressure": ("pressure", 0.0, 0.0, 4),
    "pressure, graded": ("pressure", 1.5, 0.0, 4),
    "pressure, ramp 0.5 s": ("pressure", 0.0, 0.5, 4),
    "pressure, 9-point history": ("pressure", 0.0, 0.0, 2),
    "pressure, graded, l = 1 mm": ("pressure", 1.5, 0.0, 4, {"l": 1e-3}),
    "pressure, graded, beta x 16": ("pressure", 1.5, 0.0, 4, {"beta": 16 * 4e-3}),
    # the lower-left quarter of the graded n x n mesh with symmetry conditions on its cuts
    # (case1(quarter=True)): the same mesh there, a quarter of the cost
    "pressure, graded, quarter": ("pressure", 1.5, 0.0, 4),
    # Case II (u_2 = 0 bottom, 0.02 L_R top) on its graded quarter (case2(quarter=True))
    "case2, graded, quarter": ("pressure", 1.5, 0.0, 4),
    # Case III on its quarter (case3(quarter=True)); n: maxh = L_R / n, reached by splitting
    # the cells of the maxh = L_R / 40 mesh (refine), so the levels are nested
    "case3, quarter": ("pressure", 0.0, 0.0, 4),
    # Case IV at maxh L_R / n (n = 40: its default mesh)
    "case4": ("pressure", 0.0, 0.0, 4),
}
#: (variant, cells per side, end time [s]) of each grid
GRIDS = {
    "short": [(v, n, 0.5) for v in ("displacement", "pressure") for n in (16, 32, 64, 128)]
    + [("pressure, graded", n, 0.5) for n in (16, 32, 64, 128)]
    + [(v, n, 1.0) for v in ("pressure", "pressure, ramp 0.5 s") for n in (16, 32, 64)]
    + [("pressure, 9-point history", n, 0.5) for n in (16, 32, 64)],
    "full": [(v, n, 34.2) for v, n in (("pressure", 16), ("pressure", 32),
                                         ("pressure, graded", 16), ("pressure, graded", 32),
                                         ("pressure, graded", 64), ("pressure", 64),
                                         ("pressure, graded", 128))],
    # the damage length resolved twice as well on the same meshes
    "l": [("pressure, graded, l = 1 mm", n, 34.2) for n in (16, 32)],
    # a front 4x wider (sqrt(16)): does the whole-run sequence then converge?
    "beta": [("pressure, graded, beta x 16", n, 34.2) for n in (16, 32, 64)],
    # the finest graded levels, on the symmetric quarter (tests/test_quarter_symmetry.py)
    "fine": [("pressure, graded, quarter", 256, 34.2), ("pressure, graded, quarter", 512, 3.0)],
    # the reference sequence with Gamma: graded levels on the quarter, to the end
    "reference": [("pressure, graded, quarter", n, 34.2)
                  for n in (16, 32, 64, 96, 128, 192, 256)],
    "reference2": [("case2, graded, quarter", n, 34.2) for n in (16, 32, 64, 96, 128, 192)],
    "reference3": [("case3, quarter", n, 8.55) for n in (20, 40, 80, 160, 320)],
}
#: the time grid: (cells per side, end time, step-control factor): the largest (T, phi)
#: substep and the damage increment times the factor, on one mesh
TIME_GRID = [(32, 3.0, f) for f in (1.0, 0.5, 0.25, 0.125)]
#: which time control the time error comes from, one at a time on the graded quarter of 64²:
#: (substep factor, damage-increment factor, history samples per substep)
TIME_SPLIT_GRID = [(1.0, 1.0, 1), (0.5, 1.0, 1), (1.0, 0.5, 1), (1.0, 1.0, 4)]
#: the damage increment alone on Case I's default mesh (graded quarter of 128²), one grid
#: per factor so that two can run side by side: grid name -> increment factor
INCREMENT_GRIDS = {"increment-half": 0.5, "increment-quarter": 0.25}
#: the largest mechanics/damage step (the case's dt, 0.25 s for Case I) times the factor,
#: the substep cap and the damage increment kept, no front increment (factor 1: the
#: reference sequence's run): grid name -> (cells per side, factors)
STEP_GRIDS = {"step": (64, (0.5, 0.25, 0.125))}
#: the front increment (largest change of phi per mechanics/damage step; None: no such
#: limit) on each case's default mesh, and the Case I meshes at the cases' increment 0.2:
#: grid name -> [(variant, cells per side, end time, front increment)]
FRONT_GRIDS = {
    "front": [("pressure, graded, quarter", 64, 34.2, f) for f in (None, 0.2, 0.1, 0.05)],
    "front-128": [("pressure, graded, quarter", 128, 34.2, f) for f in (0.2, 0.1, 0.05)],
    "front-case3": [("case3, quarter", 80, 8.55, f) for f in (0.2, 0.1, 0.05)],
    "front-case4": [("case4", 40, 1.21752, f) for f in (None, 0.2, 0.1, 0.05)],
    "reference-front": [("pressure, graded, quarter", n, 34.2, 0.2) for n in (96, 192)],
    "reference-front-256": [("pressure, graded, quarter", 256, 34.2, 0.2)],  # the check
    "reference3-front": [("case3, quarter", n, 8.55, 0.2) for n in (40, 160)],
    # Case II's meshes at 0.2 (two grids: run side by side on 2 cores)
    "reference2-front": [("case2, graded, quarter", n, 34.2, 0.2) for n in (96, 128)],
    "reference2-front-192": [("case2, graded, quarter", 192, 34.2, 0.2)],
    # Case II's default mesh at the smaller increments (two grids: side by side)
    "front-case2": [("case2, graded, quarter", 128, 34.2, f) for f in (0.2, 0.1)],
    "front-case2-fine": [("case2, graded, quarter", 128, 34.2, 0.05)],
}
#: the grids whose runs vary the time controls, outside the mesh sequences
SIDE_GRIDS = ("time-split", "increment", "step", "front")
#: the reference's time error: (variant, cells per side, end time, step-control factor)
REFERENCE_TIME_GRID = [("pressure, graded, quarter", 128, 34.2, f) for f in (0.5, 0.25)]


STRIP = (4e-3, 0.5e-3)  #: strip length and height [m]; the front is 1/400 of the length


def exact_psi0(eps_T: float, elastic) -> float:
    """psi_0 of uniaxial strain at traction-free P_11 (plane strain, F = diag(lam, 1, 1)):
    lam minimizes psi_0(lam; eps_T) point by point (paper §3.1's psi_0)."""
    from scipy.optimize import minimize_scalar

    lp = 1.0 + eps_T

    def psi(lam):
        Je = lam / lp**3
        Ibar = Je ** (-2.0 / 3.0) * (lam**2 + 2.0) / lp**2
        return 0.5 * elastic.mu * (Ibar - 3.0) + 0.5 * elastic.K * np.log(Je) ** 2

    return float(minimize_scalar(psi, bounds=(0.5 * lp**3, 2.0 * lp**3), method="bounded",
                                 options={"xatol": 1e-14}).fun)


def strip_material():
    """The representative-case material with phi frozen in time (M = 1e-18)."""
    from ngcryo import representative_cases

    return representative_cases(M=1e-18)


def strip_history(nx: int, history_energy: str) -> float:
    """Largest H after one step of a strip, free in X_1 and held in X_2, frozen across a
    front of width L/400 that lies inside a cell (not on a vertex)."""
    from ngsolve import x
    from ngsolve.meshes import MakeStructured2DMesh

    import ngcryo as nc
    from ngcryo.seed import _tanh

    lx, ly = STRIP
    mesh = MakeStructured2DMesh(quads=True, nx=nx, ny=2, mapping=lambda a, b: (lx * a, ly * b))
    front = 0.5 * lx + 0.37 * lx / nx
    phi0 = 0.5 * (1.0 + _tanh((x - front) / (lx / 400)))
    scene = nc.Scene(mesh=mesh, material=strip_material(),
                     physics=["freezing", "mechanics", "damage"], end_time=1e-3, dt=1e-3,
                     initial={"phi": phi0},
                     displacement=[nc.DisplacementBC("bottom", 1, 0.0),
                                   nc.DisplacementBC("top", 1, 0.0)],
                     pins=[nc.Pin((0.0, 0.0), (0,))], history_energy=history_energy)
    sim = nc.Simulation(scene)
    for _ in sim.steps():
        pass
    return float(np.max(sim.fields["damage"].history.vec.FV().NumPy()))


def strip(out: Path) -> str:
    """Table of max H / exact psi_0 against the cells along the strip."""
    mat = strip_material()
    exact = exact_psi0(mat.elastic.eps0, mat.elastic)
    rows = [{"cells": nx, "h_over_front": (STRIP[0] / nx) / (STRIP[0] / 400),
             **{e: strip_history(nx, e) / exact for e in ("pressure", "displacement")}}
            for nx in (16, 64, 128, 256, 512)]
    out.mkdir(parents=True, exist_ok=True)
    (out / "strip-history.json").write_text(json.dumps({"exact_psi0": exact, "rows": rows},
                                                       indent=2))
    lines = [f"exact psi_0 of ice: {exact:.2f} J/m³\n",
             "| cells along the strip | cell / front width | max H / psi_0, pressure | "
             "max H / psi_0, displacement |", "|---|---|---|---|"]
    lines += [f"| {r['cells']} | {r['h_over_front']:.3g} | {r['pressure']:.3f} | "
              f"{r['displacement']:.2f} |" for r in rows]
    return "\n".join(lines)


def _key(variant: str, n: int, end: float) -> str:
    return f"{variant.replace(', ', '-').replace(' ', '')}_n{n}_t{end:g}"


def probe(variant: str, n: int, end: float, time_factor: float = 1.0,
          split: tuple = (1.0, 1.0, 1), dt_factor: float = 1.0,
          front_increment: float | None = None) -> dict:
    """One Case I run of ``variant`` on n x n cells to ``end``: max d per step, where it is.
    ``time_factor`` scales the substep cap and the damage increment; ``split`` = (substep
    factor, damage-increment factor, history samples per substep) changes them one by one;
    ``dt_factor`` scales the largest mechanics/damage step (the case's dt);
    ``front_increment``: the wanted largest change of phi per mechanics/damage step (None:
    no such limit, the step controls the stored sequences were run with)."""
    from ngsolve import VERTEX, NodeId, TaskManager

    from ngcryo import Simulation
    from ngcryo.cases import PiecewiseLinear, T_COLD, case1, case2, with_time_resolution

    import ngcryo.simulation
    from ngcryo.physics.damage import DamageField

    history_energy, grading, ramp, history_order = VARIANTS[variant][:4]
    overrides = VARIANTS[variant][4] if len(VARIANTS[variant]) > 4 else {}
    kw = {"grading": grading, **overrides}
    if ramp:
        kw["boundary_temperature"] = PiecewiseLinear((0.0, ramp), (273.0, T_COLD))
    if variant == "case4":
        from ngcryo.cases import L_R, case4

        case = case4(maxh=L_R / n, end_time=end, **overrides)
    elif variant.startswith("case3"):
        from ngcryo.cases import L_R, case3

        level = int(round(np.log2(n / 40))) if n >= 40 else 0
        case = case3(maxh=L_R / min(n, 40), refine=level, end_time=end,
                     quarter=variant.endswith("quarter"), **overrides)
    else:
        build = case2 if variant.startswith("case2") else case1
        if dt_factor != 1.0:  # the case's own largest step, read off a 2 x 2 build
            kw["dt"] = build(n=2, end_time=end, grading=0.0,
                             quarter=False).scene.dt * dt_factor
        case = build(n=n, end_time=end, quarter=variant.endswith("quarter"), **kw)
    case.scene = dataclasses.replace(case.scene, history_energy=history_energy)
    targets = {k: v for k, v in case.scene.time_step.target_change.items() if k != "phi"}
    if front_increment is not None:
        targets["phi"] = float(front_increment)
    case.scene = dataclasses.replace(case.scene, time_step=dataclasses.replace(
        case.scene.time_step, target_change=targets))
    if time_factor != 1.0:
        with_time_resolution(case, case.scene.substep * time_factor,
                             case.scene.time_step.target_change["d"] * time_factor)
    if split != (1.0, 1.0, 1):
        with_time_resolution(case, case.scene.substep * split[0],
                             case.scene.time_step.target_change["d"] * split[1])
        case.scene = dataclasses.replace(case.scene, time_step=dataclasses.replace(
            case.scene.time_step, samples_per_substep=int(split[2])))
    # the history rule is fixed by the simulation (2 x the displacement order): swapped here
    ngcryo.simulation.DamageField = lambda **_: DamageField(history_order=history_order)
    try:
        sim = Simulation(case.scene)
    finally:
        ngcryo.simulation.DamageField = DamageField
    from ngcryo.output import SeriesRecorder

    recorder = SeriesRecorder(sim)  # Gamma of every step, as in series.csv
    series, gamma = [], []
    t0, c0 = time.perf_counter(), time.process_time()
    with TaskManager():
        for info in sim.steps():
            series.append((float(info.time),
                           float(np.max(sim.store.gf["d"].vec.FV().NumPy()))))
            gamma.append(recorder.values(info.time)["crack_energy"])
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    gf = sim.store.gf["d"]
    dofs = [gf.space.GetDofNrs(NodeId(VERTEX, i))[0] for i in range(sim.mesh.nv)]
    k = int(np.argmax(gf.vec.FV().NumPy()[dofs]))
    where = [float(c) for c in sim.mesh.vertices[k].point]
    return {"variant": variant, "n": n, "end_time": end, "history_energy": history_energy,
            "grading": grading, "ramp": ramp, "time_factor": time_factor,
            "history_order": history_order, "overrides": overrides, "split": list(split),
            "dt_factor": dt_factor, "dt": case.scene.dt, "front_increment": front_increment,
            "cells": int(sim.mesh.ne),
            "steps": sim.step_count, "wall": wall, "cpu": cpu, "d_max": series[-1][1],
            "where": where, "series": series, "crack_energy": gamma}


def _store(path: Path, result: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(result))
    tmp.replace(path)


def _run_missing(path: Path, grid: str, label: str, variant: str, n: int, end: float,
                 **options) -> None:
    """Run ``probe(variant, n, end, **options)`` unless ``path`` holds it; store it tagged
    with ``grid`` and print one line starting with ``label``."""
    if path.exists():
        return
    result = dict(probe(variant, n, end, **options), grid=grid)
    _store(path, result)
    print(f"{label}: max d {result['d_max']:.6f} ({result['steps']} steps, "
          f"{result['wall']:.0f} s)", flush=True)


def diagnose(grid: str, out: Path) -> None:
    """Run the grid's missing runs (``grid``: a key of GRIDS, a side grid or all)."""
    folder = out / "case1-diagnosis"
    folder.mkdir(parents=True, exist_ok=True)
    if grid in ("time", "all"):
        for n, end, f in TIME_GRID:
            _run_missing(folder / f"time_n{n}_t{end:g}_f{f:g}.json", "time",
                         f"time factor {f:g} n={n} t={end:g}", "pressure", n, end,
                         time_factor=f)
        if grid == "time":
            return
    if grid == "time-split":
        for split in TIME_SPLIT_GRID:
            name = f"time-split_n64_t34.2_s{split[0]:g}_i{split[1]:g}_k{split[2]}.json"
            _run_missing(folder / name, "time-split", f"time split {split}",
                         "pressure, graded, quarter", 64, 34.2, split=split)
        return
    if grid in INCREMENT_GRIDS:
        split = (1.0, INCREMENT_GRIDS[grid], 1)
        _run_missing(folder / f"increment_n128_t34.2_i{split[1]:g}.json", "increment",
                     f"increment x{split[1]:g} n=128", "pressure, graded, quarter", 128,
                     34.2, split=split)
        return
    if grid in FRONT_GRIDS:
        for variant, n, end, f in FRONT_GRIDS[grid]:
            _run_missing(folder / f"front_{_key(variant, n, end)}_phi{f}.json", "front",
                         f"{variant} n={n} front increment {f}", variant, n, end,
                         front_increment=f)
        return
    if grid in STEP_GRIDS:
        n, factors = STEP_GRIDS[grid]
        for f in factors:
            _run_missing(folder / f"step_n{n}_t34.2_f{f:g}.json", "step",
                         f"step x{f:g} n={n}", "pressure, graded, quarter", n, 34.2,
                         dt_factor=f)
        return
    if grid == "reference-time":
        for variant, n, end, f in REFERENCE_TIME_GRID:
            _run_missing(folder / f"{_key(variant, n, end)}_f{f:g}.json", "reference-time",
                         f"{variant} time factor {f:g} n={n} t={end:g}", variant, n, end,
                         time_factor=f)
        return
    runs = (GRIDS["short"] + GRIDS["full"] + GRIDS["l"] + GRIDS["beta"] if grid == "all"
            else GRIDS[grid])
    for variant, n, end in runs:
        path = folder / f"{_key(variant, n, end)}.json"
        if path.exists() and (not grid.startswith("reference")
                              or "crack_energy" in json.loads(path.read_text())):
            continue
        result = probe(variant, n, end)
        _store(path, result)
        print(f"{variant:22s} n={n:4d} t={end:5g}: max d {result['d_max']:.5f} at "
              f"{result['where']} ({result['steps']} steps, {result['wall']:.0f} s)",
              flush=True)


def _d_at(run: dict, t: float) -> float:
    """max d at time t of a stored run: its value at a step that ends at t, else linear in
    time between the steps around t."""
    times = np.array([s[0] for s in run["series"]])
    values = np.array([s[1] for s in run["series"]])
    if t > times[-1] * (1 + 1e-9):
        raise ValueError(f"run {run['variant']} n={run['n']} ends before t = {t}")
    return float(np.interp(t, times, values))


#: stored ``ngcryo converge`` results (``convergence.json`` copied here) and their commands
CONVERGE = {
    "converge-case1-16-0.5s.json": "ngcryo converge case1 --levels 3 --mesh-size 16 "
                                   "--end-time 0.5 --no-quarter --grading 0",
    "converge-case1-3s.json": "ngcryo converge case1 --levels 3 --end-time 3 --no-quarter "
                              "--grading 0 --mesh-size 32",
    "converge-case1-default-3s.json": "ngcryo converge case1 --levels 2 --end-time 3",
    "converge-case2.json": "ngcryo converge case2 --levels 2 --no-quarter --grading 0 "
                           "--mesh-size 32",
    "converge-case3.json": "ngcryo converge case3 --levels 2 --no-quarter --mesh-size 0.00025",
    "converge-case4.json": "ngcryo converge case4 --levels 2",
}


def report_converge(out: Path) -> str:
    """The stored refinement sequences as the tables ``ngcryo converge`` prints."""
    from ngcryo.convergence import format_table

    lines = []
    for name, command in CONVERGE.items():
        path = out / name
        if path.exists():
            lines += [f"\n**{command}**\n", format_table(json.loads(path.read_text()))]
    return "\n".join(lines)


def _stored(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((out / "case1-diagnosis").glob("*.json"))]


def report_time(out: Path) -> str:
    """The time grid: max d against the step-control factor on one mesh."""
    timed = sorted((r for r in _stored(out) if r.get("grid") == "time"),
                   key=lambda r: -r["time_factor"])
    lines = []
    if len(timed) >= 2:
        n, end = TIME_GRID[0][:2]
        lines += [f"\n**Case I, {n}², max d at t = {end:g} s against the step controls** "
                  "(substep cap 0.04 s and damage increment 0.005, times the factor)\n",
                  "| factor | steps | max d | change from the previous |", "|---|---|---|---|"]
        prev = None
        for r in timed:
            change = "" if prev is None else f"{r['d_max'] - prev:+.2e}"
            lines.append(f"| {r['time_factor']:g} | {r['steps']} | "
                         f"{r['d_max']:.6f} | {change} |")
            prev = r["d_max"]
    return "\n".join(lines)


def report(out: Path) -> str:
    """Markdown tables of the stored mesh sequences, one per end time."""
    from ngcryo.convergence import richardson

    runs = [r for r in _stored(out)
            if r.get("grid") not in ("time", "reference-time", *SIDE_GRIDS)
            and not r["variant"].endswith("quarter")]  # (the quarters: report_sequence)
    lines = []
    for end in sorted({r["end_time"] for r in runs}):
        instants = [end]
        for t in instants:
            lines += [f"\n**Case I, max d at t = {t:g} s** (runs to {end:g} s)\n",
                      "| variant | " + " | ".join(f"{n}²" for n in (16, 32, 64, 128)) +
                      " | last change | observed order | limit estimate | location of max d "
                      "(finest) |", "|---|---|---|---|---|---|---|---|---|"]
            for variant in VARIANTS:
                if variant.endswith("quarter"):  # (in the reference table)
                    continue
                sel = sorted((r for r in runs if r["variant"] == variant and
                              r["end_time"] == end), key=lambda r: r["n"])
                if not sel:
                    continue
                by_n = {r["n"]: _d_at(r, t) for r in sel}
                cells = [f"{by_n[n]:.4f}" if n in by_n else "" for n in (16, 32, 64, 128)]
                values = [by_n[n] for n in sorted(by_n)]
                order, limit, change = "", "", ""
                if len(values) >= 2:
                    change = f"{(values[-1] - values[-2]) / values[-1]:+.1%}"
                if len(values) >= 3:
                    rr = richardson(values[-3:])
                    order = f"{rr['order']:.2f}" if rr["reliable"] else "not asymptotic"
                    limit = f"{rr['limit']:.4f}" if rr["reliable"] else ""
                where = sel[-1]["where"] if t == end else ""
                loc = f"({where[0] * 1e3:.2f}, {where[1] * 1e3:.2f}) mm" if where else ""
                lines.append(f"| {variant} | " + " | ".join(cells) +
                             f" | {change} | {order} | {limit} | {loc} |")
    lines.append("\nWall time [s] of each run (runs beside other jobs: a record, not a speed "
                 "measurement): " + ", ".join(
        f"{r['variant']} {r['n']}² to {r['end_time']:g} s: {r['wall']:.0f}"
        for r in sorted(runs, key=lambda r: (r["end_time"], r["variant"], r["n"]))))
    return "\n".join(lines)


#: instants [s] of the reference table
REFERENCE_INSTANTS = (0.5, 1.0, 3.0, 12.0, 34.2)


def report_reference(out: Path) -> str:
    """The graded sequence with its finest levels (on the symmetric quarter): max d per
    level at ``REFERENCE_INSTANTS``, the observed order and the Richardson limit of the
    finest three, and the error of each level against that limit."""
    from ngcryo.convergence import richardson

    runs = [r for r in _stored(out) if r["variant"] in ("pressure, graded",
                                                         "pressure, graded, quarter")
            and r.get("time_factor", 1.0) == 1.0 and r.get("grid") not in SIDE_GRIDS]
    levels = sorted({r["n"] for r in runs})
    lines = ["\n**Case I on edge-graded meshes (beta = 1.5), the finest levels on the symmetric "
             "quarter: max d**\n",
             "| t [s] | " + " | ".join(f"{n}²" for n in levels) + " | observed order | "
             "limit | error of 32² | error of 128² | error of 256² |",
             "|---|" + "---|" * (len(levels) + 5)]
    for t in REFERENCE_INSTANTS:
        by_n = {}
        for r in runs:
            if r["end_time"] + 1e-9 >= t:
                by_n[r["n"]] = _d_at(r, t)
        if len(by_n) < 2:
            continue
        cells = [f"{by_n[n]:.5f}" if n in by_n else "" for n in levels]
        finest = sorted(by_n)[-3:]
        rr = richardson([by_n[n] for n in finest], sizes=[1.0 / n for n in finest])
        if rr["reliable"]:
            order, limit = f"{rr['order']:.2f} ({finest[0]}–{finest[-1]}²)", rr["limit"]
            errors = [f"{(by_n[n] - limit) / limit:+.1%}" if n in by_n else ""
                      for n in (32, 128, 256)]
            limit_text = f"{limit:.5f}"
        else:
            order, limit_text, errors = "not asymptotic", "", ["", "", ""]
        lines.append(f"| {t:g} | " + " | ".join(cells) + f" | {order} | {limit_text} | "
                     + " | ".join(errors) + " |")
    return "\n".join(lines)


#: the order range that counts as asymptotic (ngcryo.convergence.ORDER_RANGE), as text
ORDER_TEXT = "(0.5, 4)"
#: the whole-run reference sequences: variant -> (title, mesh)
SEQUENCES = {
    "pressure, graded, quarter": ("Case I", "its edge-graded quarter (beta = 1.5)"),
    "case2, graded, quarter": ("Case II", "its edge-graded quarter (beta = 1.5)"),
    "case3, quarter": ("Case III",
                       "its quarter, maxh = L_R/40 split (maxh L_R/n; n = 20 unsplit)"),
}


def report_sequence(out: Path, variant: str) -> str:
    """A whole-run sequence of ``variant`` (the ``reference`` grids): per level its cells,
    steps, CPU time, max d and Gamma at the end, with each one's error against the
    Richardson limit of the finest three levels that have the quantity (cell size 1/n);
    where those are not asymptotic, against the finest level (a lower bound, marked *).
    Then Gamma of each level at the instants of :data:`REFERENCE_INSTANTS`."""
    from ngcryo.convergence import richardson

    title, mesh = SEQUENCES[variant]
    runs = {r["n"]: r for r in _stored(out) if r["variant"] == variant
            and r.get("time_factor", 1.0) == 1.0 and r.get("grid") not in SIDE_GRIDS}
    if not runs:
        return ""
    end = max(r["end_time"] for r in runs.values())
    quantities = {"max d": lambda r: r["d_max"],
                  "Gamma": lambda r: r["crack_energy"][-1] if "crack_energy" in r else None}
    estimates = {}  # quantity -> (levels used, richardson result)
    for q, get in quantities.items():
        levels = [n for n in sorted(runs) if get(runs[n]) is not None][-3:]
        if len(levels) == 3:
            estimates[q] = (levels, richardson([get(runs[n]) for n in levels],
                                               sizes=[1.0 / n for n in levels]))
    unit = "n" if variant.startswith("case3") else "n²"

    def label(n):
        return f"{n}" if unit == "n" else f"{n}²"

    lines = [f"\n**{title} on {mesh}, to t = {end:g} s: max d and Gamma (of the quarter) per "
             "level**\n",
             f"| {unit} | cells | steps | CPU [s] | max d | error | Gamma [J/m] | error |",
             "|---|---|---|---|---|---|---|---|"]
    for n in sorted(runs):
        r = runs[n]
        cells = []
        for q, get in quantities.items():
            v = get(r)
            levels, rr = estimates.get(q, (None, None))
            err = ""
            if v is not None and rr is not None:
                ref = rr["limit"] if rr["reliable"] else get(runs[levels[-1]])
                err = f"{(v - ref) / ref:+.1%}" + ("" if rr["reliable"] else "*")
            cells += ["" if v is None else f"{v:.5g}", err]
        cpu = f"{r['cpu']:.0f}" if "cpu" in r else ""
        lines.append(f"| {label(n)} | {r['cells']} | {r['steps']} | {cpu} | "
                     + " | ".join(cells) + " |")
    for q, (levels, rr) in estimates.items():
        a, b = quantities[q](runs[levels[-2]]), quantities[q](runs[levels[-1]])
        span = f"{label(levels[0])}–{label(levels[-1])}"
        if rr["reliable"]:
            lines.append(f"\n{q}: observed order {rr['order']:.2f} ({span}), Richardson limit "
                         f"{rr['limit']:.5g}; the last change is {abs(b - a) / rr['limit']:.1%} "
                         "of it.")
        else:
            lines.append(f"\n{q}: not asymptotic over {span} (the order lies outside "
                         f"{ORDER_TEXT}); * errors are against the finest level, whose own "
                         f"error is bounded by the last change, {abs(b - a) / b:.1%}.")
    lines.append("\nCPU: process time of the run (one thread, `--threads 1`), beside other jobs.")
    instants = [t for t in REFERENCE_INSTANTS if t < end] + [end]
    with_gamma = [n for n in sorted(runs) if "crack_energy" in runs[n]]
    lines += ["\nGamma of each level at t [s] (linear in time between a run's steps), and its "
              "change from the level before:\n",
              f"| {unit} | " + " | ".join(f"{t:g}" for t in instants) + " |",
              "|---|" + "---|" * len(instants)]
    prev = None
    for n in with_gamma:
        r = runs[n]
        times = [s[0] for s in r["series"]]
        g = [float(np.interp(t, times, r["crack_energy"])) for t in instants]
        cells = [f"{v:.4g}" + (f" ({(v - w) / w:+.1%})" if prev else "")
                 for v, w in zip(g, prev or g)]
        lines.append(f"| {label(n)} | " + " | ".join(cells) + " |")
        prev = g
    return "\n".join(lines)


def report_reference_time(out: Path) -> str:
    """The reference mesh with the step controls scaled (``REFERENCE_TIME_GRID``): max d and
    Gamma at the end per factor, and the change from the factor before."""
    rows = []
    for variant, n, end, f in [(REFERENCE_TIME_GRID[0][0], REFERENCE_TIME_GRID[0][1],
                                REFERENCE_TIME_GRID[0][2], 1.0)] + REFERENCE_TIME_GRID:
        path = out / "case1-diagnosis" / (f"{_key(variant, n, end)}.json" if f == 1.0 else
                                          f"{_key(variant, n, end)}_f{f:g}.json")
        if path.exists():
            rows.append((f, json.loads(path.read_text())))
    if len(rows) < 2:
        return ""
    n, end = rows[0][1]["n"], rows[0][1]["end_time"]
    lines = [f"\n**Case I on the quarter of graded {n}², to t = {end:g} s, against the step "
             "controls** (substep cap 0.04 s and damage increment 0.005, times the factor)\n",
             "| factor | steps | CPU [s] | max d | change | Gamma [J/m] | change |",
             "|---|---|---|---|---|---|---|"]
    prev = None
    for f, r in rows:
        d, g = r["d_max"], r["crack_energy"][-1]
        dd = f"{(d - prev[0]) / prev[0]:+.2%}" if prev else ""
        dg = f"{(g - prev[1]) / prev[1]:+.2%}" if prev else ""
        cpu = f"{r['cpu']:.0f}" if "cpu" in r else ""
        lines.append(f"| {f:g} | {r['steps']} | {cpu} | {d:.5g} | {dd} | {g:.5g} | {dg} |")
        prev = (d, g)
    inc = sorted((r for r in _stored(out) if r.get("grid") == "increment"),
                 key=lambda r: -r["split"][1])
    if inc:
        lines += ["\nThe damage increment alone (the substep cap kept at 0.04 s):\n",
                  "| increment factor | steps | CPU [s] | max d | change | Gamma [J/m] | change |",
                  "|---|---|---|---|---|---|---|"]
        d0, g0 = rows[0][1]["d_max"], rows[0][1]["crack_energy"][-1]
        prev = (d0, g0)
        lines.append(f"| 1 | {rows[0][1]['steps']} | {rows[0][1].get('cpu', 0):.0f} | "
                     f"{d0:.5g} |  | {g0:.5g} |  |")
        for r in inc:
            d, g = r["d_max"], r["crack_energy"][-1]
            lines.append(f"| {r['split'][1]:g} | {r['steps']} | {r['cpu']:.0f} | {d:.5g} | "
                         f"{(d - prev[0]) / prev[0]:+.2%} | {g:.5g} | "
                         f"{(g - prev[1]) / prev[1]:+.2%} |")
            prev = (d, g)
    return "\n".join(lines)


def report_time_split(out: Path) -> str:
    """The time controls one at a time (``TIME_SPLIT_GRID``): max d and Gamma at the end and
    their change from the default controls."""
    runs = sorted((r for r in _stored(out) if r.get("grid") == "time-split"),
                  key=lambda r: [-v for v in r["split"][:2]] + [r["split"][2]])
    base = next((r for r in runs if r["split"] == [1.0, 1.0, 1]), None)
    if base is None:
        return ""
    lines = ["\n**Case I on the quarter of graded 64², to t = 34.2 s: one time control at a "
             "time**\n",
             "| substep cap | damage increment | history samples per substep | steps | CPU [s] "
             "| max d | change | Gamma [J/m] | change |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        fs, fi, k = r["split"]
        d, g = r["d_max"], r["crack_energy"][-1]
        g0 = base["crack_energy"][-1]
        change = ("", "") if r is base else (f"{(d - base['d_max']) / base['d_max']:+.2%}",
                                             f"{(g - g0) / g0:+.2%}")
        lines.append(f"| {0.04 * fs:g} s | {0.005 * fi:g} | {k} | {r['steps']} | "
                     f"{r['cpu']:.0f} | {d:.6g} | {change[0]} | {g:.5g} | {change[1]} |")
    return "\n".join(lines)


def report_step(out: Path) -> str:
    """The step grids (``STEP_GRIDS``): per mesh, max d and Gamma at the end against the
    largest mechanics/damage step, each step's error against the Richardson limit of the
    three shortest (``_error_columns``). The factor-1 run of a mesh is the reference
    sequence's record (``_default_run``)."""
    stored = _stored(out)
    blocks = []
    for n, _ in STEP_GRIDS.values():
        runs = {r["dt_factor"]: r for r in stored if r.get("grid") == "step" and r["n"] == n}
        base = _default_run(stored, "pressure, graded, quarter", n, 34.2)
        if 1.0 not in runs and base is not None:
            runs[1.0] = base
        if len(runs) < 2:
            continue
        order = sorted(runs, reverse=True)
        rows, notes = _error_columns([runs[f] for f in order], order, QUANTITIES)
        lines = [f"\n**Case I on the quarter of graded {n}², to t = 34.2 s, against the "
                 "largest mechanics/damage step** (substep cap 0.04 s and damage increment "
                 "0.005 kept)\n",
                 "| largest step [s] | steps | CPU [s] | max d | error | Gamma [J/m] | error |",
                 "|---|---|---|---|---|---|---|"]
        for f, cells in zip(order, rows):
            r = runs[f]
            cpu = f"{r['cpu']:.0f}" + ("" if r.get("grid") == "step" else " (other batch)")
            lines.append(f"| {r.get('dt', 0.25 * f):g} | {r['steps']} | {cpu} | "
                         + " | ".join(cells) + " |")
        blocks.append("\n".join(lines + [""] + notes))
    return "\n".join(blocks)


def _error_columns(runs: list, sizes: list, quantities: dict, extra=()) -> tuple[list, list]:
    """Per run (and per run of ``extra``, first) the value and error of each quantity
    against the Richardson limit of the three finest of ``runs`` (``sizes`` decreasing;
    against the finest, marked *, where those are not asymptotic), and one line per
    quantity on the order and limit."""
    from ngcryo.convergence import richardson

    est = {q: richardson([get(r) for r in runs[-3:]], sizes=sizes[-3:])
           for q, get in quantities.items()} if len(runs) >= 3 else {}
    rows = []
    for r in (*extra, *runs):
        cells = []
        for q, get in quantities.items():
            v, rr = get(r), est.get(q)
            err = ""
            if rr is not None:
                ref = rr["limit"] if rr["reliable"] else get(runs[-1])
                err = f"{(v - ref) / ref:+.1%}" + ("" if rr["reliable"] else "*")
            cells += [f"{v:.5g}", err]
        rows.append(cells)
    notes = [f"{q}: observed order {rr['order']:.2f} over the three finest, limit "
             f"{rr['limit']:.5g}." if rr["reliable"] else
             f"{q}: not asymptotic over the three finest; * errors are against the finest."
             for q, rr in est.items()]
    return rows, notes


FRONT_TITLES = {"pressure, graded, quarter": "Case I on the quarter of graded {n}²",
                "case2, graded, quarter": "Case II on the quarter of graded {n}²",
                "case3, quarter": "Case III on its quarter, maxh L_R/{n}",
                "case4": "Case IV, maxh L_R/{n}"}
QUANTITIES = {"max d": lambda r: r["d_max"], "Gamma": lambda r: r["crack_energy"][-1]}


def _default_run(stored, variant, n, end):
    """The stored sequence's run of (variant, n, end) at the former step controls."""
    return next((r for r in stored if r["variant"] == variant and r["n"] == n
                 and r["end_time"] == end and "crack_energy" in r
                 and r.get("time_factor", 1.0) == 1.0 and r.get("grid") not in SIDE_GRIDS),
                None)


def report_front(out: Path) -> str:
    """The front grids (``FRONT_GRIDS``): per case and mesh, max d and Gamma at the end
    against the front increment (the run without the limit taken from the stored sequences
    where the grid has none), errors against the limit of the three smallest increments;
    then Case I's meshes at the increment 0.2, errors against the limit in h."""
    stored = _stored(out)
    front = [r for r in stored if r.get("grid") == "front"]
    blocks = []
    meshes = sorted({(r["variant"], r["n"], r["end_time"]) for r in front},
                    key=lambda k: (list(FRONT_TITLES).index(k[0]), k[1]))
    for variant, n, end in meshes:
        runs = {r["front_increment"]: r for r in front
                if (r["variant"], r["n"], r["end_time"]) == (variant, n, end)}
        if None not in runs and _default_run(stored, variant, n, end) is not None:
            runs[None] = _default_run(stored, variant, n, end)
        limited = sorted((f for f in runs if f is not None), reverse=True)
        if len(runs) < 2 or not limited:
            continue
        extra = [runs[None]] if None in runs else []
        rows, notes = _error_columns([runs[f] for f in limited], limited, QUANTITIES, extra)
        lines = [f"\n**{FRONT_TITLES[variant].format(n=n)}, to t = {end:g} s, against the "
                 "front increment**\n",
                 "| front increment | steps | CPU [s] | max d | error | Gamma [J/m] | error |",
                 "|---|---|---|---|---|---|---|"]
        for f, cells in zip([None] * len(extra) + limited, rows):
            r = runs[f]
            label = "none" if f is None else f"{f:g}"
            lines.append(f"| {label} | {r['steps']} | {r.get('cpu', 0):.0f} | "
                         + " | ".join(cells) + " |")
        blocks.append("\n".join(lines + [""] + notes))
    for variant, end, unit in (("pressure, graded, quarter", 34.2, "{n}²"),
                               ("case2, graded, quarter", 34.2, "{n}²"),
                               ("case3, quarter", 8.55, "L_R/{n}")):
        at = {r["n"]: r for r in front if r["variant"] == variant
              and r["front_increment"] == 0.2 and r["end_time"] == end}
        if len(at) < 3:
            continue
        ns = sorted(at)
        rows, notes = _error_columns([at[n] for n in ns], [1.0 / n for n in ns], QUANTITIES)
        title = FRONT_TITLES[variant].format(n="n").replace("n²", "n²")
        lines = [f"\n**{title}, to t = {end:g} s, at the front increment 0.2: max d and "
                 "Gamma per mesh**\n",
                 f"| {'n²' if '²' in unit else 'maxh'} | cells | steps | CPU [s] | max d | "
                 "error | Gamma [J/m] | error |",
                 "|---|---|---|---|---|---|---|---|"]
        for n, cells in zip(ns, rows):
            r = at[n]
            lines.append(f"| {unit.format(n=n)} | {r['cells']} | {r['steps']} | "
                         f"{r['cpu']:.0f} | " + " | ".join(cells) + " |")
        blocks.append("\n".join(lines + [""] + notes))
    return "\n".join(blocks)


def report_case1_reference(out: Path) -> str:
    """The reference of ``python -m benchmarks.case1_reference`` (its stored record)."""
    from .case1_reference import render

    path = out / "case1-reference.json"
    return render(json.loads(path.read_text())) if path.is_file() else ""


def write_tables(page: Path, parts: dict) -> None:
    """Put each rendered part between its markers in ``page`` (the rest is kept)."""
    import re

    text = page.read_text()
    for name, body in parts.items():
        pattern = re.compile(rf"(<!-- accuracy:{name} -->\n)(?:.*?\n)?(<!-- /accuracy:{name} -->)",
                             re.S)
        if not pattern.search(text):
            raise ValueError(f"{page}: no '<!-- accuracy:{name} -->' ... "
                             f"'<!-- /accuracy:{name} -->' markers")
        text = pattern.sub(lambda m: m.group(1) + body.strip() + "\n" + m.group(2), text)
    page.write_text(text)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.accuracy",
                                description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("diagnose")
    d.add_argument("--grid", default="short",
                   choices=("short", "full", "l", "beta", "fine", "reference", "reference2",
                            "reference3", "reference-time", "time-split", *INCREMENT_GRIDS,
                            *STEP_GRIDS, *FRONT_GRIDS,
                            "time", "all"))
    d.add_argument("--out", default=str(HERE / "results"))
    d.add_argument("--threads", type=int, default=None,
                   help="NGSolve threads (default: all cores); with 1, also run as "
                        "MKL_NUM_THREADS=1 OMP_NUM_THREADS=1 to run two grids side by side")
    r = sub.add_parser("report")
    r.add_argument("--out", default=str(HERE / "results"))
    r.add_argument("--write", default=None, metavar="PAGE",
                   help="replace the tables between the page's '<!-- accuracy:NAME -->' and "
                        "'<!-- /accuracy:NAME -->' markers (NAME: mesh, time, converge, "
                        "reference)")
    st = sub.add_parser("strip")
    st.add_argument("--out", default=str(HERE / "results"))
    args = p.parse_args(argv)
    if args.command == "diagnose":
        if args.threads:
            import ngsolve

            ngsolve.SetNumThreads(args.threads)
        diagnose(args.grid, Path(args.out))
    elif args.command == "strip":
        print(strip(Path(args.out)))
    else:
        out = Path(args.out)
        parts = {"mesh": report(out), "time": report_time(out), "converge": report_converge(out),
                 "reference": report_reference(out),
                 "reference-time": report_reference_time(out),
                 "time-split": report_time_split(out), "step": report_step(out),
                 "front": report_front(out), "case1-reference": report_case1_reference(out),
                 **{f"sequence-{spec[0].split()[-1]}": report_sequence(out, v)
                    for v, spec in SEQUENCES.items()}}
        if args.write:
            write_tables(Path(args.write), parts)
        else:
            print("\n".join(parts.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
