"""Discretization error of a case's answer: a refinement sequence and its Richardson estimate.

``converge(name, levels)`` runs a case at ``refine = 0, 1, ..., levels - 1``: every cell
split that many times (h / 2^k, grading kept) and the two step controls (largest (T, phi)
substep, damage increment per step) halved with it, so that space and time are refined
together. For each quantity q (max d and the crack surface energy Gamma at the end, and the
line profile of d at the case's instants) it reports the successive differences, the
observed order

    p = log2(|q_{k-1} - q_{k-2}| / |q_k - q_{k-1}|)

of the last three levels, and the Richardson estimate of the limit q_inf = q_k + (q_k -
q_{k-1}) / (2^p - 1), with each level's estimated error |q_j - q_inf|. Where the sequence is
not (yet) asymptotic -- the differences do not shrink, change sign, or p is outside
(0.5, 4) -- no order is claimed and the error of the finest level is bounded by the last
difference instead (``reliable: false``). ``richardson(values, sizes=h)`` does the same
for levels that are not halvings (e.g. n = 64, 96, 128 cells per side, h = 1/n), with p
from (h1^p - h2^p) / (h2^p - h3^p) = (q1 - q2) / (q2 - q3).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["richardson", "converge", "format_table"]

#: observed orders outside this range are not trusted as asymptotic
ORDER_RANGE = (0.5, 4.0)


def _order(h, prev: float, last: float) -> float | None:
    """The p with (h1^p - h2^p) / (h2^p - h3^p) = prev / last for sizes h1 > h2 > h3
    (bisection on ORDER_RANGE; the left side grows with p), None if outside it."""
    target = prev / last

    def f(p):
        return (h[0] ** p - h[1] ** p) / (h[1] ** p - h[2] ** p) - target

    lo, hi = ORDER_RANGE
    if f(lo) > 0 or f(hi) < 0:
        return None
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


def extrapolate(values, sizes, order: float) -> float:
    """The limit q_inf of q = q_inf + C h^order through the last two (size, value) pairs."""
    (h2, h3), (q2, q3) = sizes[-2:], values[-2:]
    return q3 + (q3 - q2) * h3 ** order / (h2 ** order - h3 ** order)


def richardson(values, ratio: float = 2.0, sizes=None) -> dict:
    """Observed order and Richardson limit of a sequence refined by ``ratio`` per level,
    or with the cell sizes ``sizes`` (any decreasing values proportional to h, e.g. 1/n).

    ``values``: the quantity from coarse to fine (at least two); the last three give the
    order p and the limit of q = q_inf + C h^p. Returns ``{"order", "limit", "errors",
    "reliable"}``; ``errors[j]`` estimates |values[j] - limit|.
    """
    q = [float(v) for v in values]
    if len(q) < 2:
        raise ValueError(f"richardson: values = {values!r}: need at least two levels")
    if sizes is not None:
        h = [float(v) for v in sizes]
        if len(h) != len(q) or any(not b < a for a, b in zip(h, h[1:])) or h[-1] <= 0:
            raise ValueError(f"richardson: sizes = {sizes!r}: need one positive, decreasing "
                             "size per value")
    else:
        h = [ratio ** -k for k in range(len(q))]
    last = q[-1] - q[-2]
    order = None
    reliable = False
    limit = q[-1]
    if len(q) >= 3:
        prev = q[-2] - q[-3]
        if prev != 0.0 and last != 0.0 and prev * last > 0 and abs(last) < abs(prev):
            p = _order(h[-3:], prev, last)
            if p is not None and ORDER_RANGE[0] < p < ORDER_RANGE[1]:
                order, reliable = p, True
                limit = extrapolate(q, h, p)
    if not reliable:  # no asymptotic claim: the last difference bounds the finest error
        errors = [abs(v - q[-1]) for v in q[:-1]] + [abs(last)]
    else:
        errors = [abs(v - limit) for v in q]
    return {"order": order, "limit": limit, "errors": errors, "reliable": reliable}


def _profiles(path: Path) -> dict:
    """{time: (s, d)} of a run's profiles.csv."""
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    names = lines[0].split(",")
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    cols = {n: data[:, i] for i, n in enumerate(names)}
    out = {}
    for t in np.unique(cols["time"]):
        sel = (cols["time"] == t) & np.isfinite(cols["d"])  # NaN: outside the body (a hole)
        out[float(t)] = (cols["s"][sel], cols["d"][sel])
    return out


def _profile_errors(levels: list[dict]) -> dict:
    """Per instant: max-norm difference of each level's d profile from the finest level's,
    and of successive levels, with the observed order."""
    finest = levels[-1]["profiles"]
    out = {}
    for t, (s_f, d_f) in finest.items():
        diffs = []
        for lev in levels:
            s, d = lev["profiles"].get(t, (None, None))
            if s is None:
                break
            diffs.append(np.interp(s_f, s, d))  # (a hole between samples: interpolated)
        if len(diffs) != len(levels):
            continue
        successive = [float(np.max(np.abs(b - a))) for a, b in zip(diffs[:-1], diffs[1:])]
        order = None
        if len(successive) >= 2 and successive[-1] > 0 and successive[-2] > successive[-1]:
            order = math.log2(successive[-2] / successive[-1])
        out[f"{t:.6g}"] = {"max_d": [float(np.max(v)) for v in diffs],
                           "successive_max_diff": successive, "order": order}
    return out


def converge(name: str, levels: int = 3, end_time: float | None = None, out=None,
             mesh_size=None, overrides: dict | None = None, progress: bool | None = False,
             resume: bool = False, history_energy: str | None = None,
             grading: float | None = None, quarter: bool | None = None) -> dict:
    """Run ``name`` at ``refine = 0 .. levels - 1`` and estimate the error of each level.

    Writes ``out/level<k>/`` (the run folders) and ``out/convergence.json``; returns the
    same dict. ``resume``: levels whose run folder holds a complete summary are read, not
    run again (the levels are independent runs; a killed one resumes from its checkpoint).
    """
    from .case_runner import make_case, run_case

    if not isinstance(levels, int) or isinstance(levels, bool) or not 2 <= levels <= 6:
        raise ValueError(f"levels = {levels!r}: must be an int in [2, 6]")
    out = Path(out or f"results/{name}-converge")
    rows = []
    for k in range(levels):
        case = make_case(name, mesh_size, None, end_time, overrides, refine=k,
                         history_energy=history_energy, grading=grading, quarter=quarter)
        folder = out / f"level{k}"
        summary_path = folder / "summary.json"
        if resume and summary_path.exists():
            summary = json.loads(summary_path.read_text())
            end = case.scene.end_time
            done = abs(float(summary.get("time", -1.0)) - end) <= 1e-9 * end
        else:
            done = False
        if not done:
            has_checkpoint = (folder / "checkpoint").exists()
            summary = run_case(case, folder, overwrite=not (resume and has_checkpoint),
                               resume=resume and has_checkpoint, progress=progress)
        crack = summary.get("crack_energy")
        rows.append({"refine": k, "cells": int(case.scene.mesh.ne),
                     "substep": case.scene.substep,
                     "damage_increment": case.scene.time_step.target_change.get("d"),
                     "front_increment": case.scene.time_step.target_change.get("phi"),
                     "steps": summary.get("steps"), "wall": summary.get("wall_time"),
                     "d_max": summary.get("d_max"),
                     "crack_energy": crack.get("end") if isinstance(crack, dict) else None,
                     "profiles": _profiles(folder / "profiles.csv")})
    result = {"case": name, "end_time": end_time, "mesh_size": mesh_size,
              "history_energy": history_energy or "pressure", "grading": grading,
              "quarter": quarter,
              "overrides": dict(overrides or {}),
              "levels": [{k: v for k, v in r.items() if k != "profiles"} for r in rows]}
    for q in ("d_max", "crack_energy"):
        values = [r[q] for r in rows]
        if all(v is not None for v in values):
            result[q] = richardson(values)
    result["profiles"] = _profile_errors(rows)
    out.mkdir(parents=True, exist_ok=True)
    (out / "convergence.json").write_text(json.dumps(result, indent=2))
    return result


def _increment(level: dict) -> str:
    """A level's front increment (absent in records of runs without that control)."""
    value = level.get("front_increment")
    return "" if value is None else f"{value:.4g}"


def format_table(result: dict) -> str:
    """The convergence table of :func:`converge` as Markdown."""
    lines = ["| refine | cells | substep [s] | d increment | phi increment | steps | "
             "wall [s] | max d | est. error | Gamma | est. error |", "|" + "---|" * 11]
    est = {q: result.get(q, {}).get("errors") for q in ("d_max", "crack_energy")}
    for k, lev in enumerate(result["levels"]):
        cells = []
        for q in ("d_max", "crack_energy"):
            v, e = lev.get(q), est[q][k] if est[q] else None
            cells += [f"{v:.5g}" if v is not None else "",
                      f"{e / abs(result[q]['limit']):.1%}" if e is not None and
                      result[q]["limit"] else ""]
        wall = lev.get("wall")
        lines.append(f"| {lev['refine']} | {lev['cells']} | {lev['substep']:.4g} | "
                     f"{lev['damage_increment']:.4g} | {_increment(lev)} | {lev['steps']} | "
                     f"{wall:.0f} | " if wall is not None else "| | ")
        lines[-1] += " | ".join(cells) + " |"
    for q, label in (("d_max", "max d"), ("crack_energy", "Gamma")):
        r = result.get(q)
        if r:
            order = f"{r['order']:.2f}" if r["order"] is not None else "not asymptotic"
            lines.append(f"\n{label}: observed order {order}, limit estimate "
                         f"{r['limit']:.5g}{'' if r['reliable'] else ' (the finest level)'}")
    return "\n".join(lines)
