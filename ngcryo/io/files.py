"""Files that appear complete or not at all: atomic writes, CSV and JSON tables.

Every output of ngcryo (run folders, checkpoints, study tables, validation curves) is
written through :class:`atomic_path`.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

__all__ = ["TEMP_GLOB", "atomic_path", "write_csv", "write_json"]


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


def write_json(path: str | Path, data) -> Path:
    """Write ``data`` as indented, strict JSON (no NaN: ValueError), atomically."""
    text = json.dumps(data, indent=2, allow_nan=False, sort_keys=False)
    with atomic_path(path) as tmp:
        tmp.write_text(text + "\n")
    return Path(path)
