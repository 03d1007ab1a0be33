"""Files: atomic writes, CSV and JSON tables, figures, ParaView series, study tables.

* :mod:`ngcryo.io.files` -- :class:`atomic_path` (every ngcryo file appears complete or not
  at all), :func:`write_csv`, :func:`write_json`;
* :mod:`ngcryo.io.plots` -- pyplot-free matplotlib figures (:func:`figure`,
  :func:`panels`, :func:`save_figure`) that leave the backend of a user's session alone;
* :mod:`ngcryo.io.vtk` -- :class:`VTUSeriesWriter`, a ParaView ``.vtu`` + ``.pvd`` series
  written file by file through a staging folder;
* :mod:`ngcryo.io.table` -- the append-only, locked results table of a study
  (:class:`ResultsTable`, :func:`load_results`, :func:`latest_results`).
"""

from __future__ import annotations

from .files import TEMP_GLOB, atomic_path, write_csv, write_json
from .plots import figure, panels, save_figure

__all__ = ["TEMP_GLOB", "atomic_path", "figure", "panels", "save_figure", "write_csv",
           "write_json"]
