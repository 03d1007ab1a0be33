"""Plots of a study's results table: a metric against an axis, and a threshold search.

Kept apart from :mod:`ngcryo.study` so that the workers never import matplotlib; this
module imports nothing of the study (it reads the table through :mod:`ngcryo.io.table`).
The figures are pyplot-free (:func:`ngcryo.io.plots.figure`): they leave the user's pyplot
state and backend alone; pass ``ax`` to draw into a figure of your own.
"""

from __future__ import annotations

import json
from pathlib import Path

from .io import figure, save_figure
from .io.table import latest_results, load_results

#: the columns plotting needs as text (the others are parsed as numbers where they are)
_TEXT = {"hash": str, "status": str, "error": str, "case": str}

__all__ = ["plot_metric", "plot_search"]

LABELS = {"cooling_rate": "cooling rate [K/s]", "d_max": r"max $d$ [-]",
          "damaged_fraction": "damaged area fraction [-]", "freeze_time": "freezing time [s]",
          "P11_abs_max": r"peak $|P_{11}|$ [Pa]", "P22_abs_max": r"peak $|P_{22}|$ [Pa]",
          "P12_abs_max": r"peak $|P_{12}|$ [Pa]", "G_c": r"$G_c$ [N/m]", "mu": r"$\mu$ [Pa]",
          "eps0": r"$\varepsilon_0$ [-]", "mesh_size": "mesh size", "dt": r"$\Delta t$ [s]",
          "boundary_temperature": "boundary temperature [K]", "wall_time": "wall time [s]"}


def _rows(results):
    if isinstance(results, (str, Path)):
        return latest_results(load_results(results, _TEXT))
    return latest_results(list(results))


def plot_metric(results, x: str, y: str = "d_max", hue: str | None = None, *, ax=None,
                path=None, logx: bool | None = None, threshold: float | None = None,
                title: str | None = None):
    """Plot ``y`` against ``x`` for the ok runs, one line per value of ``hue``.

    Parameters
    ----------
    results : study output folder, results.csv path or a list of rows (``load_results``).
    x, y : column names (an axis and a metric).
    hue : optional column whose values get one line each.
    path : write the figure there (PNG, atomically).
    logx : log x axis; default when all x > 0 and they span more than a factor 10.
    threshold : draw a horizontal line at this y.

    Returns the matplotlib Figure.
    """
    rows = _rows(results)
    ok = [r for r in rows if r.get("status") == "ok" and r.get(x) is not None
          and r.get(y) is not None]
    failed = [r for r in rows if r.get("status") != "ok"]
    if not ok:
        raise ValueError(f"plot_metric: no ok run has both {x!r} and {y!r}")
    fig = None
    if ax is None:
        fig, ax = figure((5.0, 3.6))
    groups: dict = {}
    for r in ok:
        groups.setdefault(r.get(hue) if hue else None, []).append(r)
    for key in sorted(groups, key=lambda k: (k is None, str(k) if isinstance(k, str) else k)):
        pts = sorted((r[x], r[y]) for r in groups[key])
        label = f"{hue} = {key}" if hue else None
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", mfc="none", label=label)
    xs = [r[x] for r in ok]
    if logx is None:
        logx = all(isinstance(v, (int, float)) and v > 0 for v in xs) and max(xs) > 10 * min(xs)
    if logx:
        ax.set_xscale("log")
    if threshold is not None:
        ax.axhline(threshold, color="k", ls=":", lw=1, label=f"{y} = {threshold:g}")
    ax.set_xlabel(LABELS.get(x, x))
    ax.set_ylabel(LABELS.get(y, y))
    ax.set_title(title or (f"{y} vs {x}" + (f" ({len(failed)} failed run(s) not shown)"
                                             if failed else "")), fontsize=9)
    if hue or threshold is not None:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig = fig or ax.figure
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_search(out, path=None, title: str | None = None):
    """The threshold search of ``OUT/search.json``: the metric at every evaluated value,
    the threshold, and the bracket [answer, first failing] it ends with."""
    out = Path(out)
    s = json.loads((out / "search.json").read_text())
    pts = sorted((v, m) for v, m in s["points"] if m is not None)
    fig, ax = figure((5.2, 3.6))
    searched = {v for r in s["rounds"] for v in r["points"]}
    sweep = [(v, m) for v, m in pts if v not in searched]
    ax.plot([p[0] for p in pts], [p[1] for p in pts], "-", color="0.6", lw=1)
    ax.plot([p[0] for p in sweep], [p[1] for p in sweep], "o", mfc="none", color="C0",
            label="sweep")
    for r in s["rounds"]:
        vals = [(v, m) for v, m in zip(r["points"], r["values"]) if m is not None]
        ax.plot([p[0] for p in vals], [p[1] for p in vals], "s", ms=5, color="C1",
                alpha=0.4 + 0.6 * r["round"] / max(1, len(s["rounds"])),
                label="search" if r["round"] == 1 else None)
    ax.axhline(s["below"], color="k", ls=":", lw=1, label=f"{s['metric']} = {s['below']:g}")
    if s.get("answer") is not None:
        ax.axvspan(s["answer"], s["first_failing"], color="C2", alpha=0.25,
                   label=f"answer {s['answer']:.4g} ({s['axis']})")
    xs = [p[0] for p in pts]
    if xs and min(xs) > 0 and max(xs) > 10 * min(xs):
        ax.set_xscale("log")
    ax.set_xlabel(LABELS.get(s["axis"], s["axis"]))
    ax.set_ylabel(LABELS.get(s["metric"], s["metric"]))
    ax.set_title(title or f"largest {s['axis']} with {s['metric']} < {s['below']:g}",
                 fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    if path is not None:
        save_figure(fig, path)
    return fig
