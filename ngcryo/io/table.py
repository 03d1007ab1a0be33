"""An append-only results table (CSV): one line per finished run, typed on reading, locked
while one writer has it.

Each row is appended with one ``write`` and ``fsync``-ed, so a killed writer loses no
finished row (a line torn by a kill during its own write is dropped on the next open); a
change of columns rewrites the file atomically. The lock is a ``filelock.FileLock`` on
``.<name>.lock`` beside the table (``fcntl`` on POSIX, ``msvcrt`` on Windows). Cells are
read back with the column's type (``types``: column -> ``str``, ``int``, ``float``,
``bool``); a column without a type is parsed as a number where it is one. An empty cell is
None.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable
from pathlib import Path

from .files import atomic_path

__all__ = ["ResultsTable", "TableLocked", "latest_results", "load_results", "parse_cell"]


class TableLocked(ValueError):
    """The table is being written by another process."""


def format_cell(v) -> str:
    """A value as its CSV cell: '' for None and non-finite floats, repr for floats."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(v)
    return str(v)


def parse_cell(text: str, kind=None):
    """The value of a cell: None if empty, else ``kind(text)`` (``bool``: true/false);
    without ``kind`` an int, a float or the text, whichever parses first."""
    if text == "":
        return None
    if kind is str:
        return text
    if kind is bool or (kind is None and text in ("true", "false")):
        return text == "true"
    if kind is not None:
        return kind(text)
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def _read(text: str, types: dict) -> tuple[list | None, list[dict], bool]:
    """(header, rows, torn): the rows of complete lines of the table's text."""
    torn = False
    if text and not text.endswith("\n"):  # a write torn by a kill: drop that line
        text = text[: text.rfind("\n") + 1]
        torn = True
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    rows = []
    for values in reader:
        if header and len(values) == len(header):
            rows.append({k: parse_cell(v, types.get(k)) for k, v in zip(header, values)})
        else:
            torn = True
    return header, rows, torn


class ResultsTable:
    """``path`` (CSV) opened for appending rows of ``columns``; a context manager that
    holds the table's lock (a second writer gets :class:`TableLocked`)."""

    def __init__(self, path: str | Path, columns: Iterable[str], types: dict | None = None):
        self.path = Path(path)
        self.columns = list(columns)
        self.types = dict(types or {})
        self.rows: list[dict] = []
        self._fd = None
        self._lock = None

    def __enter__(self) -> ResultsTable:
        from filelock import FileLock, Timeout

        self.path.parent.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(self.path.with_name(f".{self.path.name}.lock")), timeout=0)
        try:
            lock.acquire()
        except Timeout:
            raise TableLocked(f"{str(self.path)!r} is being written by another running "
                              "study; wait for it or choose another --out") from None
        self._lock = lock
        try:
            self._open()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def _open(self) -> None:
        header, rows, rewrite = None, [], False
        if self.path.exists():
            header, rows, rewrite = _read(self.path.read_text(), self.types)
        if header:
            extra = [c for c in self.columns if c not in header]
            self.columns = list(header) + extra
            rewrite = rewrite or bool(extra)
        if header is None or rewrite:
            with atomic_path(self.path) as tmp, open(tmp, "w", newline="") as fh:
                w = csv.writer(fh, lineterminator="\n")
                w.writerow(self.columns)
                for r in rows:
                    w.writerow([format_cell(r.get(c)) for c in self.columns])
        self.rows = rows
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)

    def append(self, row: dict) -> None:
        """Append one row: one ``write`` of the whole line, then ``fsync``."""
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(
            [format_cell(row.get(c)) for c in self.columns])
        os.write(self._fd, buf.getvalue().encode())
        os.fsync(self._fd)
        self.rows.append({c: row.get(c) for c in self.columns})

    def status(self) -> dict[str, str]:
        """hash -> "ok" if any row of it is ok, else its last status."""
        out: dict[str, str] = {}
        for r in self.rows:
            if out.get(r["hash"]) != "ok":
                out[r["hash"]] = r["status"]
        return out


def load_results(path: str | Path, types: dict | None = None) -> list[dict]:
    """All complete rows of the table ``path`` (or ``path/results.csv`` for a folder),
    each cell parsed with its column's type (:func:`parse_cell`)."""
    path = Path(path)
    if path.is_dir():
        path = path / "results.csv"
    return _read(path.read_text(), dict(types or {}))[1]


def latest_results(rows: list[dict]) -> list[dict]:
    """One row per hash: its ok row if there is one, else the last one."""
    best: dict[str, dict] = {}
    for r in rows:
        if best.get(r["hash"], {}).get("status") != "ok":
            best[r["hash"]] = r
    return list(best.values())
