"""A ParaView time series on disk: ``.vtu`` files and a ``.pvd`` index, each file complete
or absent.

:class:`VTUSeriesWriter` knows nothing of simulations: it is given the points and cells of
the mesh once and a dict of point data per write. :class:`ngcryo.output.VTKSeries` samples
a simulation's fields and writes them through it.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .files import atomic_path

__all__ = ["STAGING", "VTUSeriesWriter", "as_point_data"]

#: hidden folder of a series where a file is written before its rename into place
STAGING = ".partial"


class VTUSeriesWriter:
    """``<folder>/<basename>.vtu``, ``<basename>_step00001.vtu``, ... and ``<basename>.pvd``.

    Parameters
    ----------
    folder : path-like
        Output folder (created).
    points : (npoints, 3) float array
        Point coordinates [m].
    cells : list of (meshio cell type, (ncells, nvertices) int array)
        Cell blocks (meshio's format).
    basename : str
        File stem.

    Each file is written into the hidden staging folder ``<folder>/.partial/`` and renamed
    into ``<folder>`` when finished; the ``.pvd`` (all written times, relative file names)
    is rewritten atomically after every write. Files are binary, zlib-compressed VTU
    (meshio). :meth:`state` / :meth:`restore` carry the list of written files through a
    checkpoint (a resumed run continues the numbering).
    """

    def __init__(self, folder, points, cells, basename: str = "fields"):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.points = points
        self.cells = cells
        self.basename = basename
        self._staging = self.folder / STAGING
        self._staging.mkdir(exist_ok=True)
        self.series: list[tuple[float, str]] = []

    @property
    def pvd(self) -> Path:
        return self.folder / f"{self.basename}.pvd"

    def _expected_file(self) -> str:
        k = len(self.series)
        return f"{self.basename}.vtu" if k == 0 else f"{self.basename}_step{k:05d}.vtu"

    def write(self, time: float, write_file=None, point_data: dict | None = None) -> Path:
        """Write the next file at ``time`` [s]; returns its path.

        Either ``point_data`` (name -> (npoints,) or (npoints, 3) array, see
        :func:`as_point_data`) or ``write_file(path)``, a callable that writes the VTU file
        at ``path`` (the staged name)."""
        self._staging.mkdir(exist_ok=True)
        self._clear_staging()  # an earlier write killed mid-way
        name = self._expected_file()
        try:
            staged = self._staging / name
            if write_file is not None:
                write_file(staged)
            else:
                self.write_vtu(staged, point_data)
            os.replace(staged, self.folder / name)
        finally:
            self._clear_staging()  # a partial file of a failed write
        self.series.append((float(time), name))
        self._write_pvd()
        return self.folder / name

    def write_vtu(self, path, point_data: dict) -> None:
        """One binary, zlib-compressed VTU file of ``point_data`` on the series' mesh."""
        import meshio

        meshio.write(str(path), meshio.Mesh(self.points, self.cells, point_data=point_data),
                     file_format="vtu", binary=True, compression="zlib")

    def state(self) -> list:
        """The written (time [s], file name) pairs, JSON-serializable (for a checkpoint)."""
        return [[float(t), str(name)] for t, name in self.series]

    def restore(self, series) -> None:
        """Continue the series of a checkpoint: ``series`` as returned by :meth:`state`.

        .vtu files of this series not listed (written after the checkpoint by a run that was
        then killed) are removed; the .pvd is rewritten.
        """
        self.series = [(float(t), str(name)) for t, name in series]
        keep = {name for _, name in self.series}
        for path in self.folder.glob(f"{self.basename}*.vtu"):
            if path.name not in keep:
                path.unlink()
        missing = [name for name in keep if not (self.folder / name).is_file()]
        if missing:
            raise ValueError(f"VTKSeries.restore: files {sorted(missing)} of the checkpoint are "
                             f"missing in {self.folder}")
        if self.series:
            self._write_pvd()
        elif self.pvd.exists():
            self.pvd.unlink()

    def _clear_staging(self) -> None:
        for stale in self._staging.iterdir():
            stale.unlink()

    def close(self) -> None:
        """Remove the staging folder (a later :meth:`write` makes it again)."""
        if self._staging.is_dir():
            self._clear_staging()
            self._staging.rmdir()

    def _write_pvd(self) -> None:
        root = ET.Element("VTKFile", type="Collection", version="1.0",
                          byte_order="LittleEndian")
        coll = ET.SubElement(root, "Collection")
        for t, name in self.series:
            ET.SubElement(coll, "DataSet", timestep=repr(t), group="", part="0", file=name)
        with atomic_path(self.pvd) as tmp:
            ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)


def as_point_data(values: dict) -> dict:
    """Point data for :meth:`VTUSeriesWriter.write`: float32, vectors padded to 3
    components (ParaView's vectors have 3)."""
    data = {}
    for name, v in values.items():
        if v.ndim == 2 and v.shape[1] < 3:
            v = np.hstack([v, np.zeros((v.shape[0], 3 - v.shape[1]))])
        data[name] = np.ascontiguousarray(v, dtype=np.float32)
    return data
