"""Files that appear complete or not at all: atomic writes, CSV tables, PNG figures.

Every output of ngcryo (run folders, checkpoints, study tables, validation curves) is
written through :class:`atomic_path`; figures are made with :func:`figure`, a pyplot-free
matplotlib figure that leaves the backend of a user's session (e.g. a Jupyter kernel) alone.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

__all__ = ["write_csv", "save_figure", "figure", "atomic_path", "TEMP_GLOB"]


#: pattern of the temporary files of :class:`atomic_path` (a killed writer may leave one)
TEMP_GLOB = ".*.tmp*"


class atomic_path:
    """Context manager yielding a temporary path that is renamed to ``path`` on success.

    The one way ngcryo writes a file (CSV, PNG, JSON, .pvd, checkpoints). The temporary
    file ``.<name>.tmp<pid>`` lies in the same folder (so the rename is atomic); on success
    it is flushed to disk (``fsync``) and renamed over ``path``; on an exception it is
    removed. An interrupted write leaves the previous file (or none), never a partial one;
    a process killed mid-write may leave the hidden temporary file (``TEMP_GLOB``), which
    ``ngcryo run --resume/--overwrite`` removes.
    """

    def __init__(self, path: str | Path, fsync: bool = True):
        self.path = Path(path)
        self.tmp = self.path.with_name(f".{self.path.name}.tmp{os.getpid()}")
        self.fsync = fsync

    def __enter__(self) -> Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            if self.fsync:
                with open(self.tmp, "rb+") as fh:
                    os.fsync(fh.fileno())
            os.replace(self.tmp, self.path)
        elif self.tmp.exists():
            self.tmp.unlink()
        return False


def write_csv(path: str | Path, columns: dict, header: str = "") -> Path:
    """Write equal-length columns to CSV; ``header`` lines are written as ``# ...``."""
    names = list(columns)
    rows = zip(*(columns[n] for n in names))
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            for line in header.splitlines():
                fh.write(f"# {line}\n")
            w = csv.writer(fh)
            w.writerow(names)
            for row in rows:
                w.writerow([f"{v:.10g}" if isinstance(v, float) else v for v in row])
    return Path(path)


def figure(size=(5.0, 3.6)):
    """(fig, ax): one-axes matplotlib figure on an Agg canvas, without pyplot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    return fig, fig.subplots()


def save_figure(fig, path: str | Path) -> Path:
    """Save a matplotlib figure atomically as PNG."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, bbox_inches="tight", format="png")
    return Path(path)
