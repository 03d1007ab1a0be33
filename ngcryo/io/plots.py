"""Pyplot-free matplotlib figures: an Agg canvas per figure, so that writing a PNG never
switches or touches the backend of a user's session (e.g. a Jupyter kernel)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .files import atomic_path

__all__ = ["figure", "panels", "save_figure"]


def figure(size=(5.0, 3.6)):
    """(fig, ax): one-axes matplotlib figure on an Agg canvas, without pyplot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    return fig, fig.subplots()


def panels(npanels: int, ncols: int, size):
    """(fig, axes): a pyplot-free Agg figure with ``npanels`` axes of ``size`` (inches)
    each, ``ncols`` per row, constrained layout; ``axes`` is a flat list (hide the extra
    ones of the last row)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    nrows = -(-npanels // ncols)
    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = list(np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel())
    return fig, axes


def save_figure(fig, path: str | Path) -> Path:
    """Save a matplotlib figure atomically as PNG."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, bbox_inches="tight", format="png")
    return Path(path)
