"""Output of a running :class:`ngcryo.Simulation`: line profiles, contour plots, VTK, summary.

The paper's §5 shows, for each representative case, (i) the fields T, phi, d, P11, P22 along
a horizontal line (X2 / L_R = 0.5 for Cases I-III, X2 / L_R = 0 for Case IV) at a few
instants tau = t / t_R, and (ii) contour plots of T, phi, d, P11, P22 and P12 over the
reference configuration at the final instant. This module writes both, plus a ParaView
series and a JSON summary of a run::

    from ngcryo import output
    rec = output.LineProfileRecorder((0, 0.5 * L), (L, 0.5 * L), times=[0, 0.1 * t_R, 0.2 * t_R])
    sim.initialise()
    rec.record(sim)                       # tau = 0: the callback only sees accepted steps
    sim.run(callback=rec)
    rec.write_csv("case1_profiles.csv", t_ref=t_R)
    rec.plot("case1_profiles.png", t_ref=t_R)
    output.contour_plot(sim, "case1_contour.png")
    output.write_summary("summary.json", output.summary(sim, wall_time))

All quantities are in SI units and on the reference (undeformed) configuration: X1, X2 and
the arc length s are in metres, T in K, stresses (first Piola--Kirchhoff, P_ij = P[i*dim + j])
in Pa, energy densities psi_el and H in J/m^3, phi and d dimensionless.

Design notes
------------
*History field H.* H lives on an ``IntegrationRuleSpace`` (one value per quadrature point of
the damage form). Evaluating such a GridFunction anywhere but at its own points is
silently wrong (point evaluation returns 0), and so are default-rule integrals. The
writers therefore never evaluate it directly: they use its L2 projection onto piecewise
constants integrated with the space's own rule, ``H_K = int_K H dx_irs / |K|_irs`` (the
element mean of the quadrature values; non-negative like H, but smoothing its peaks
within an element). The projection is a snapshot: :func:`scalar_fields` takes it when
called, :class:`VTKSeries` renews it before every write.

*Points outside the mesh.* ``mesh(xs, ys)`` locates a whole array of points at once and
marks a point it cannot find (outside the domain, e.g. in the hole of the square annulus,
or beyond a curved boundary by round-off) with element number ``nr = -1``; only evaluating
a coefficient function at such a point raises. :func:`line_profile` therefore evaluates
the located points in one vectorized call and returns NaN at the others (no per-point
``try``, no ``mesh.Contains`` loop): 401 points cost about a millisecond.

*Vertex values.* :func:`contour_plot` and :func:`summary` sample the fields at the mesh
vertices of every element (``mesh.MapToAllElements`` with the reference-vertex rule, so
no point search). Continuous fields (T, phi, d) give their nodal values; discontinuous
ones (P, psi_el, H) give one value per element and vertex. The contour plot shows the
average over the elements sharing a vertex with Gouraud shading (fine for plots, it smooths
stress jumps across elements); the summary's extrema are over all element--vertex samples,
i.e. the peaks of the sampled values (not the maximum over quadrature points).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from ngsolve import (HEX, L2, QUAD, TET, TRIG, VOL, CoefficientFunction, GridFunction,
                     IntegrationRule, LinearForm, dx)
from ngsolve import x as _X
from ngsolve import y as _Y
from ngsolve import z as _Z

from .io import atomic_path, panels, save_figure, write_csv, write_json
from .io.vtk import STAGING, VTUSeriesWriter, as_point_data

__all__ = ["DEFAULT_SCALARS", "LABELS", "PAPER_CONTOUR_FIELDS", "PAPER_PROFILE_FIELDS",
           "SCALAR_NAMES", "SERIES_COLUMNS", "STAGING", "UNITS", "LineProfileRecorder",
           "SeriesRecorder", "VTKSeries", "contour_plot", "default_slices",
           "line_profile", "project_history", "scalar_fields", "slice_values", "summary",
           "vertex_values", "write_summary"]

#: scalar output names, in plotting order, and the field each needs
SCALAR_NAMES = {"T": "thermal", "phi": "freezing", "d": "damage", "P11": "mechanics",
                "P22": "mechanics", "P12": "mechanics", "P21": "mechanics",
                "psi_el": "mechanics", "H": "damage", "u1": "mechanics", "u2": "mechanics",
                "p": "mechanics"}
#: the default set of :func:`scalar_fields` (P21, u1, u2, p only on request)
DEFAULT_SCALARS = ("T", "phi", "d", "P11", "P22", "P12", "psi_el", "H")
#: fields of the paper's line-profile figures (e.g. Fig. case1_plots (a)-(e))
PAPER_PROFILE_FIELDS = ("T", "phi", "d", "P11", "P22")
#: fields of the paper's contour figures (e.g. Fig. case1_contour (a)-(f))
PAPER_CONTOUR_FIELDS = ("T", "phi", "d", "P11", "P22", "P12")

UNITS = {"T": "K", "phi": "-", "d": "-", "P11": "Pa", "P22": "Pa", "P12": "Pa", "P21": "Pa",
         "psi_el": "J/m$^3$", "H": "J/m$^3$", "u1": "m", "u2": "m", "p": "Pa"}
LABELS = {"T": "$T$", "phi": r"$\phi$", "d": "$d$", "P11": "$P_{11}$", "P22": "$P_{22}$",
          "P12": "$P_{12}$", "P21": "$P_{21}$", "psi_el": r"$\psi_{el}$", "H": "$H$",
          "u1": "$u_1$", "u2": "$u_2$", "p": "$p$"}


def _label(name: str) -> str:
    return f"{LABELS.get(name, name)} [{UNITS.get(name, '-')}]"


# -- coefficient functions -------------------------------------------------------------------
class _HistoryProjection:
    """Piecewise-constant L2 projection of an IntegrationRuleSpace GridFunction.

    ``H_K = int_K H dx_irs / int_K 1 dx_irs`` with the space's own integration rule, i.e. the
    weighted mean of the quadrature-point values of each element.
    """

    def __init__(self, gf_irs, irs):
        mesh = irs.mesh
        self.source = gf_irs
        self.rule = dx(intrules=irs.GetIntegrationRules())
        self.space = L2(mesh, order=0)
        self.gf = GridFunction(self.space, name="H")
        v = self.space.TestFunction()
        self._lf = LinearForm(gf_irs * v * self.rule)
        volume = LinearForm(CoefficientFunction(1.0) * v * self.rule).Assemble()
        self._volume = volume.vec.FV().NumPy().copy()
        self.update()

    def update(self):
        """Re-project the current values; returns the projected GridFunction."""
        self._lf.Assemble()
        self.gf.vec.FV().NumPy()[:] = self._lf.vec.FV().NumPy() / self._volume
        return self.gf


def project_history(gf_irs, irs=None):
    """L2 projection of an ``IntegrationRuleSpace`` GridFunction onto piecewise constants.

    Parameters
    ----------
    gf_irs : ngsolve.GridFunction
        GridFunction on an ``IntegrationRuleSpace`` (e.g. the damage history H [J/m^3]).
    irs : ngsolve.comp.IntegrationRuleSpace, optional
        Its space (default ``gf_irs.space``).

    Returns
    -------
    ngsolve.GridFunction
        On ``L2(mesh, order=0)``: per element the mean of the quadrature-point values,
        integrated with the IRS rule (so it can be evaluated anywhere, unlike ``gf_irs``).
    """
    return _HistoryProjection(gf_irs, irs if irs is not None else gf_irs.space).gf


def _history_projection(sim) -> _HistoryProjection:
    damage = sim.fields["damage"]
    return _HistoryProjection(damage.history, damage._irs)


def _available(sim, name: str) -> bool:
    field = SCALAR_NAMES.get(name)
    if field is None:
        return False
    if name == "p":
        return "p" in sim.store.gf
    return field in sim.fields


def _scalar_cf(sim, name: str, history=None):
    dim = sim.mesh.dim
    if name in ("T", "phi", "d"):
        return sim.quantity(name)
    if name in ("P11", "P22", "P12", "P21"):
        i, j = int(name[1]) - 1, int(name[2]) - 1
        return sim.quantity("P")[i * dim + j]
    if name in ("u1", "u2"):
        return sim.quantity("u")[int(name[1]) - 1]
    if name == "p":
        return sim.quantity("p")
    if name == "psi_el":
        return sim.quantity("psi_el")
    if name == "H":
        return (history or _history_projection(sim)).gf
    raise ValueError(name)


def _resolve(sim, names, default=DEFAULT_SCALARS) -> list:
    if names is None:
        return [n for n in default if _available(sim, n)]
    names = list(names)
    for n in names:
        if n not in SCALAR_NAMES:
            raise ValueError(f"output name {n!r}: allowed {list(SCALAR_NAMES)}")
        if not _available(sim, n):
            raise ValueError(f"output name {n!r} needs the inactive field {SCALAR_NAMES[n]!r}; "
                             f"active: {list(sim.fields)}")
    return names


def scalar_fields(sim, names=None) -> dict:
    """Scalar coefficient functions of the active output quantities.

    Parameters
    ----------
    sim : ngcryo.Simulation
    names : sequence of str, optional
        Subset of ``SCALAR_NAMES``. Default: the active ones among T [K], phi [-], d [-],
        P11, P22, P12 [Pa] (first Piola--Kirchhoff, reference configuration),
        psi_el [J/m^3] and H [J/m^3].

    Returns
    -------
    dict
        name -> scalar ``CoefficientFunction``. T, phi, d, P_ij and psi_el are live (they
        follow the simulation); H is the piecewise-constant L2 projection of the history
        field taken at call time (see the module notes: the IRS GridFunction itself must not
        be evaluated pointwise).

    Raises
    ------
    ValueError
        For an unknown name or one whose field is inactive.
    """
    names = _resolve(sim, names)
    history = _history_projection(sim) if "H" in names else None
    return {n: _scalar_cf(sim, n, history) for n in names}


# -- line profiles ---------------------------------------------------------------------------
def _locate(mesh, coords):
    """Mesh points of ``coords`` (one array per dimension) and the mask of located ones."""
    mp = mesh(*coords)
    inside = np.asarray(mp["nr"]) >= 0
    return mp, inside


def _values(cfs: dict, mp) -> dict:
    """Values of named coefficient functions at mapped points ``mp``, in one evaluation of
    their compiled tuple: subexpressions they share (F, its eigenstrain, J, ...) are computed
    once, and compiled evaluation is vectorized. The stress outputs at the 160k element
    vertices of a 200^2 mesh thereby cost about 0.1 s instead of about 2 s per field.

    Returns name -> array, (npoints,) for a scalar and (npoints, dim) for a vector CF."""
    names = list(cfs)
    if not names:
        return {}
    dims = [int(cfs[n].dim) for n in names]
    combined = CoefficientFunction(tuple(cfs[n] for n in names)).Compile()
    flat = np.asarray(combined(mp), dtype=float).reshape(-1, sum(dims))
    out, k = {}, 0
    for name, m in zip(names, dims):
        out[name] = flat[:, k] if m == 1 else flat[:, k:k + m]
        k += m
    return out


def _evaluate(cfs: dict, mp, inside, mesh=None) -> dict:
    """Values of the scalar CFs ``cfs`` at the located points, NaN elsewhere. MPI
    (``mesh`` distributed): each rank evaluates the points in its elements; the values are
    averaged over the ranks that found a point (on every rank); ``inside`` is updated in
    place to the points found by any rank."""
    from .parallel import gsum, is_parallel

    out = {name: np.full(inside.shape, np.nan) for name in cfs}
    if inside.any():
        sub = mp if inside.all() else np.ascontiguousarray(mp[inside])
        for name, values in _values(cfs, sub).items():
            out[name][inside] = values
    if mesh is not None and is_parallel(mesh):
        count = gsum(mesh, inside.astype(float))
        for name in out:
            out[name] = gsum(mesh, np.where(inside, out[name], 0.0))
            with np.errstate(invalid="ignore", divide="ignore"):
                out[name] = np.where(count > 0, out[name] / np.maximum(count, 1), np.nan)
        inside[:] = count > 0
    return out


def line_profile(sim, p0, p1, n: int = 401, names=None) -> dict:
    """Fields along the straight segment from ``p0`` to ``p1`` (reference configuration).

    Parameters
    ----------
    sim : ngcryo.Simulation
    p0, p1 : sequence of float
        End points [m], ``mesh.dim`` coordinates each.
    n : int
        Number of equally spaced sample points (both ends included), >= 2.
    names : sequence of str, optional
        Scalar names (see :func:`scalar_fields`); default all active ones.

    Returns
    -------
    dict
        ``"s"`` arc length from p0 [m], ``"x"``, ``"y"`` (and ``"z"`` in 3D) coordinates [m],
        ``"inside"`` bool mask of the points located in the mesh, and one float array per
        field. Points outside the mesh (e.g. in a hole) are NaN.
    """
    mesh = sim.mesh
    dim = mesh.dim
    p0 = np.asarray(p0, dtype=float)
    p1 = np.asarray(p1, dtype=float)
    if p0.shape != (dim,) or p1.shape != (dim,):
        raise ValueError(f"line_profile: p0 = {p0.tolist()}, p1 = {p1.tolist()}: need {dim} "
                         "coordinates each")
    if not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"line_profile: n = {n!r}: must be an int >= 2")
    a = np.linspace(0.0, 1.0, int(n))
    pts = p0[None, :] + a[:, None] * (p1 - p0)[None, :]
    coords = [np.ascontiguousarray(pts[:, k]) for k in range(dim)]
    mp, inside = _locate(mesh, coords)
    out = {"s": a * float(np.linalg.norm(p1 - p0))}
    for k, key in enumerate("xyz"[:dim]):
        out[key] = coords[k]
    out["inside"] = inside
    out.update(_evaluate(scalar_fields(sim, names), mp, inside, mesh))
    return out


class LineProfileRecorder:
    """Record line profiles at chosen instants; a ``sim.run(callback=...)`` callback.

    Parameters
    ----------
    p0, p1 : sequence of float
        End points of the line [m].
    times : sequence of float
        Instants [s] to record. A step is recorded when its time equals one of them within
        a relative tolerance of 1e-9. Put them in ``scene.output_times`` so that the
        simulation lands on them exactly. The callback only sees accepted steps (t > 0):
        for t = 0 call :meth:`record` after ``sim.initialise()``.
    n : int
        Points per profile.
    names : sequence of str, optional
        Scalar names recorded (default all active ones, see :func:`scalar_fields`).

    Attributes
    ----------
    profiles : list of (float, dict)
        (time, profile) in recording order; see :func:`line_profile`.
    """

    rtol = 1e-9

    def __init__(self, p0, p1, times, n: int = 401, names=None):
        self.p0 = tuple(float(c) for c in p0)
        self.p1 = tuple(float(c) for c in p1)
        self.times = sorted(float(t) for t in times)
        if any(not math.isfinite(t) or t < 0 for t in self.times):
            raise ValueError(f"LineProfileRecorder.times = {times!r}: must be finite and >= 0")
        self.n = int(n)
        self.names = None if names is None else tuple(names)
        self.profiles: list[tuple[float, dict]] = []

    def _match(self, t: float):
        for target in self.times:
            if abs(t - target) <= self.rtol * max(abs(target), abs(t), 1e-300):
                return target
        return None

    @property
    def recorded_times(self) -> list:
        return [t for t, _ in self.profiles]

    @property
    def missing(self) -> list:
        """Requested times not recorded (yet)."""
        done = set(self.recorded_times)
        return [t for t in self.times if t not in done]

    def record(self, sim, time: float | None = None) -> dict:
        """Record the current state now, labelled ``time`` (default ``sim.t``)."""
        t = float(sim.t if time is None else time)
        target = self._match(t)
        label = target if target is not None else t
        prof = line_profile(sim, self.p0, self.p1, self.n, self.names)
        self.profiles = [(tt, pp) for tt, pp in self.profiles if tt != label]
        self.profiles.append((label, prof))
        self.profiles.sort(key=lambda item: item[0])
        return prof

    def __call__(self, sim, info) -> None:
        if self._match(float(info.time)) is not None:
            self.record(sim, info.time)

    def to_arrays(self) -> dict:
        """The recorded profiles as flat numpy arrays (for a checkpoint): ``times`` and
        ``<k>/<key>`` for the k-th profile; :meth:`load_arrays` reads them back."""
        out = {"times": np.array([t for t, _ in self.profiles], dtype=float)}
        for k, (_, prof) in enumerate(self.profiles):
            for key, values in prof.items():
                out[f"{k}/{key}"] = np.asarray(values)
        return out

    def load_arrays(self, arrays: dict) -> None:
        """Replace the recorded profiles by those of :meth:`to_arrays`."""
        times = np.asarray(arrays.get("times", []), dtype=float)
        profiles = []
        for k, t in enumerate(times):
            prefix = f"{k}/"
            profiles.append((float(t), {key[len(prefix):]: np.array(v) for key, v in
                                        arrays.items() if key.startswith(prefix)}))
        self.profiles = profiles

    def _field_names(self) -> list:
        names = []
        for _, prof in self.profiles:
            for k in prof:
                if k not in ("s", "x", "y", "z", "inside") and k not in names:
                    names.append(k)
        return names

    def write_csv(self, path, t_ref: float | None = None, header: str = "") -> Path:
        """Long-format CSV: one row per (instant, point).

        Columns: ``time`` [s], ``tau`` = time / t_ref (only if ``t_ref`` is given), ``s``,
        ``x``, ``y`` [m], then one column per field (NaN outside the mesh). Written
        atomically (``ngcryo.io.write_csv``).
        """
        if not self.profiles:
            raise ValueError("LineProfileRecorder.write_csv: nothing recorded")
        fields = self._field_names()
        coords = [k for k in ("s", "x", "y", "z") if k in self.profiles[0][1]]
        cols = {"time": []}
        if t_ref is not None:
            cols["tau"] = []
        for k in coords + fields:
            cols[k] = []
        for t, prof in self.profiles:
            m = len(prof["s"])
            cols["time"] += [float(t)] * m
            if t_ref is not None:
                cols["tau"] += [float(t) / t_ref] * m
            for k in coords + fields:
                cols[k] += [float(v) for v in prof.get(k, np.full(m, np.nan))]
        lines = [f"line profile from {self.p0} to {self.p1} [m]; units: time s, s/x/y m, "
                 + ", ".join(f"{k} {UNITS.get(k, '-').replace('$', '').replace('^', '')}"
                             for k in fields)]
        if header:
            lines.append(header)
        return write_csv(path, cols, header="\n".join(lines))

    def plot(self, path, t_ref: float | None = None, names=None, length_ref: float | None = None,
             title: str | None = None) -> Path:
        """PNG with one panel per field, one line per recorded instant.

        Parameters
        ----------
        path : path-like
        t_ref : float, optional
            Reference time [s]; the legend then reads tau = t / t_ref, else t [s].
        names : sequence of str, optional
            Panels; default the paper's T, phi, d, P11, P22 among the recorded fields.
        length_ref : float, optional
            Plot s / length_ref instead of s [m].
        title : str, optional
        """
        if not self.profiles:
            raise ValueError("LineProfileRecorder.plot: nothing recorded")
        recorded = self._field_names()
        names = [n for n in PAPER_PROFILE_FIELDS if n in recorded] if names is None else list(
            names)
        missing = [n for n in names if n not in recorded]
        if missing or not names:
            raise ValueError(f"LineProfileRecorder.plot: names {names!r}; recorded {recorded}")
        fig, axes = _figure(len(names), ncols=min(3, len(names)), size=(4.2, 3.2))
        for ax, name in zip(axes, names):
            for t, prof in self.profiles:
                s = prof["s"] / length_ref if length_ref else prof["s"]
                label = f"τ = {t / t_ref:.4g}" if t_ref else f"t = {t:.4g} s"
                ax.plot(s, prof[name], label=label)
            ax.set_xlabel("$s/L_R$" if length_ref else "$s$ [m]")
            ax.set_ylabel(_label(name))
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        for ax in axes[len(names):]:
            ax.set_visible(False)
        if title:
            fig.suptitle(title)
        return save_figure(fig, path)


_figure = panels  # (the name used below)


# -- vertex sampling and contour plots -------------------------------------------------------
_REF_VERTICES = {TRIG: [(1.0, 0.0), (0.0, 1.0), (0.0, 0.0)],
                 QUAD: [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)],
                 TET: [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)],
                 HEX: [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 0.0), (0.0, 1.0, 0.0),
                       (0.0, 0.0, 1.0), (1.0, 0.0, 1.0), (1.0, 1.0, 1.0), (0.0, 1.0, 1.0)]}
#: VTK cell type (meshio's name) of an element by its dimension and number of vertices
_VTK_CELLS = {(2, 3): "triangle", (2, 4): "quad", (3, 4): "tetra", (3, 8): "hexahedron"}


class _VertexSampling:
    """Mesh points at the vertices of every element, in ``mesh.Elements(VOL)`` order (2D and
    3D; the reference-vertex rule of each element type, else a point search)."""

    def __init__(self, mesh):
        self.mesh = mesh
        self.points = np.array([v.point for v in mesh.vertices], dtype=float)
        if self.points.size == 0:  # MPI: rank 0 of a distributed mesh
            self.points = np.zeros((0, mesh.dim))
        self.elements = [[v.nr for v in el.vertices] for el in mesh.Elements(VOL)]
        self.flat = np.fromiter((v for e in self.elements for v in e), dtype=np.int64)
        xy = None
        try:
            dim = mesh.dim
            rules = {et: IntegrationRule(p, [0.0] * len(p)) for et, p in _REF_VERTICES.items()
                     if len(p[0]) == dim}
            mp = mesh.MapToAllElements(rules, VOL)
            xy = np.asarray(CoefficientFunction((_X, _Y, _Z)[:dim])(mp)).reshape(-1, dim)
        except Exception:  # noqa: BLE001 - fall back to a point search below
            mp = None
        scale = max(float(np.ptp(self.points, axis=0).max()) if self.points.size else 0.0,
                    1e-300)
        if self.flat.size == 0:  # MPI: no elements on this rank
            self.mp, self.exact = np.zeros(0, dtype=mp.dtype) if mp is not None else None, True
        elif mp is not None and xy.shape[0] == self.flat.size and np.allclose(
                xy, self.points[self.flat], rtol=0, atol=1e-9 * scale):
            self.mp = mp
            self.exact = True
        else:  # one adjacent element per vertex, found by point search
            self.mp, found = _locate(mesh, [np.ascontiguousarray(self.points[self.flat, k])
                                            for k in range(mesh.dim)])
            if not found.all():
                raise RuntimeError("vertex sampling: some mesh vertices were not located")
            self.exact = False
        self.count = np.bincount(self.flat, minlength=mesh.nv).astype(float)

    def samples(self, cf) -> np.ndarray:
        """One value per (element, vertex), aligned with ``self.flat`` (a scalar CF)."""
        return _values({"cf": cf}, self.mp)["cf"]

    def evaluate(self, cfs: dict) -> dict:
        """name -> values per (element, vertex) of each CF of ``cfs``, in one compiled
        evaluation (:func:`_values`)."""
        return _values(cfs, self.mp)

    def averaged(self, cfs: dict) -> dict:
        """name -> per-vertex average over the elements sharing the vertex (scalar CFs)."""
        out = {}
        for name, values in self.evaluate(cfs).items():
            acc = np.zeros(self.mesh.nv)
            np.add.at(acc, self.flat, values)
            with np.errstate(invalid="ignore", divide="ignore"):
                out[name] = acc / self.count
        return out

    def cells(self) -> list:
        """meshio cell blocks over the element-vertex points (point k = ``self.flat[k]``'s
        sample): each element is its own cell, as in NGSolve's VTKOutput, so that the
        element-wise stresses stay discontinuous."""
        blocks, start = [], 0
        for e in self.elements:
            kind = _VTK_CELLS.get((self.mesh.dim, len(e)))
            if kind is None:
                raise ValueError(f"VTK output: element with {len(e)} vertices in "
                                 f"{self.mesh.dim}D")
            if not blocks or blocks[-1][0] != kind:
                blocks.append((kind, []))
            blocks[-1][1].append(range(start, start + len(e)))
            start += len(e)
        return [(kind, np.array(rows, dtype=np.int64)) for kind, rows in blocks]

    def triangles(self) -> np.ndarray:
        tris = []
        for e in self.elements:
            if len(e) == 3:
                tris.append(e)
            elif len(e) == 4:
                tris += [[e[0], e[1], e[2]], [e[0], e[2], e[3]]]
            else:
                raise ValueError(f"contour plot: element with {len(e)} vertices")
        return np.array(tris, dtype=np.int64)



class _GatheredVertexSampling:
    """MPI: the element-vertex samples of every rank gathered on rank 0, as one mesh whose
    vertices are the distinct element-vertex coordinates (a vertex on a subdomain interface
    once): ``points``, ``elements``, ``flat``, ``count``, :meth:`triangles` and
    :meth:`averaged` as :class:`_VertexSampling` (on rank 0; None on the others). The
    vertex order is not the serial mesh's; the averages at a vertex are the same."""

    def __init__(self, mesh):
        self.mesh = mesh
        self.local = _VertexSampling(mesh)
        self.comm = mesh.comm.mpi4py
        pts = self.local.points[self.local.flat] if self.local.flat.size else np.zeros(
            (0, mesh.dim))
        parts = self.comm.gather((pts, [len(e) for e in self.local.elements]), root=0)
        self.points = self.elements = self.flat = self.count = None
        if self.comm.rank != 0:
            return
        allpts = np.concatenate([p for p, _ in parts])
        scale = max(float(np.ptp(allpts, axis=0).max()), 1e-300)
        key = np.round(allpts / scale, 9)
        _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
        self.points = allpts[first]
        self.flat = inverse.ravel()
        sizes = [n for _, ns in parts for n in ns]
        bounds = np.cumsum([0] + sizes)
        self.elements = [list(self.flat[bounds[k]:bounds[k + 1]]) for k in range(len(sizes))]
        self.count = np.bincount(self.flat, minlength=len(first)).astype(float)

    def averaged(self, cfs: dict) -> dict | None:
        local = (self.local.evaluate(cfs) if self.local.flat.size
                 else {n: np.zeros(0) for n in cfs})
        parts = self.comm.gather(local, root=0)
        if self.comm.rank != 0:
            return None
        out = {}
        for name in cfs:
            values = np.concatenate([p[name] for p in parts])
            acc = np.zeros(self.points.shape[0])
            np.add.at(acc, self.flat, values)
            out[name] = acc / self.count
        return out

    triangles = _VertexSampling.triangles


def _vertex_sampling(mesh):
    """:class:`_VertexSampling`, or under MPI :class:`_GatheredVertexSampling`."""
    from .parallel import is_parallel

    return _GatheredVertexSampling(mesh) if is_parallel(mesh) else _VertexSampling(mesh)


def vertex_values(sim, names=None) -> dict:
    """Fields at the mesh vertices (2D), averaged over the elements sharing each vertex.

    Returns
    -------
    dict
        ``"points"`` (nv, 2) coordinates [m] and name -> (nv,) array. For continuous fields
        these are the nodal values; for P_ij, psi_el, H the element average at the vertex.
    """
    if sim.mesh.dim != 2:
        raise ValueError(f"vertex_values: needs a 2D mesh, got dim = {sim.mesh.dim}")
    sampling = _vertex_sampling(sim.mesh)
    averaged = sampling.averaged(scalar_fields(sim, names))
    if averaged is None:  # MPI: rank 0 has the values
        return None
    out = {"points": sampling.points}
    out.update(averaged)
    return out


def default_slices(mesh) -> tuple:
    """The three mid-planes of a 3D mesh's bounding box: ``(("x", at), ("y", at), ("z",
    at))``, ``at`` [m] the middle of the box in that direction (0 within 1e-6 of the
    box's extent)."""
    lo, hi = _bounds(mesh)
    mid = (lo + hi) / 2
    mid[np.abs(mid) <= 1e-6 * (hi - lo)] = 0.0  # a box centred at 0 up to its vertices' round-off
    return tuple((axis, float(mid[k])) for k, axis in enumerate("xyz"))


def _bounds(mesh):
    """The mesh's bounding box (lo, hi); MPI: over every rank's part (collective)."""
    from .parallel import gmax, gmin, vertex_points

    pts = vertex_points(mesh)[:, :mesh.dim]
    lo = [gmin(mesh, float(np.min(pts[:, k], initial=np.inf))) for k in range(mesh.dim)]
    hi = [gmax(mesh, float(np.max(pts[:, k], initial=-np.inf))) for k in range(mesh.dim)]
    return np.array(lo), np.array(hi)


def slice_values(sim, normal: str, at: float, n: int = 101, names=None) -> dict:
    """Fields on a regular grid of the plane X_normal = ``at`` through a 3D mesh.

    The grid spans the mesh's bounding box in the two other directions, ``n`` points
    along the longer side and proportionally many along the shorter; every point is
    located in the mesh at once (``mesh(x, y, z)``) and the fields evaluated there, NaN
    at the points outside the body.

    Returns
    -------
    dict
        ``"axes"`` (the in-plane directions, e.g. ``("x", "y")`` for ``normal = "z"``),
        ``"u"``, ``"v"`` their grid coordinates [m] (1D), ``"inside"`` (nv, nu) bool, and
        name -> (nv, nu) array of each field (``names``: :func:`scalar_fields`; default the
        paper's contour fields among the active ones).
    """
    mesh = sim.mesh
    if mesh.dim != 3:
        raise ValueError(f"slice_values: needs a 3D mesh, got dim = {mesh.dim}")
    if normal not in ("x", "y", "z"):
        raise ValueError(f"slice_values: normal = {normal!r}: allowed x, y, z")
    k = "xyz".index(normal)
    i, j = (a for a in range(3) if a != k)
    lo, hi = _bounds(mesh)
    span = hi - lo
    longest = max(span[i], span[j])
    u = np.linspace(lo[i], hi[i], max(2, round(n * span[i] / longest)))
    v = np.linspace(lo[j], hi[j], max(2, round(n * span[j] / longest)))
    U, V = np.meshgrid(u, v)
    coords = [None, None, None]
    coords[i], coords[j] = U.ravel(), V.ravel()
    coords[k] = np.full(U.size, float(at))
    mp, inside = _locate(mesh, coords)
    cfs = scalar_fields(sim, _resolve(sim, names, default=PAPER_CONTOUR_FIELDS))
    out = {"axes": ("xyz"[i], "xyz"[j]), "u": u, "v": v, "inside": inside.reshape(U.shape)}
    out.update({name: values.reshape(U.shape)
                for name, values in _evaluate(cfs, mp, inside, sim.mesh).items()})
    return out


def _colour_range(values) -> tuple[float, float]:
    """(lo, hi) of the finite values; a constant field gets a readable colour bar."""
    finite = values[np.isfinite(values)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1e-300):
        pad = max(abs(lo), 1.0) * 1e-6
        lo, hi = lo - pad, hi + pad
    return lo, hi


def _slice_plot(sim, path, names, title, length_ref, slices, n: int = 101) -> Path:
    """One ``contourf`` panel per slice plane (rows) and field (columns) of a 3D mesh."""
    names = _resolve(sim, names, default=PAPER_CONTOUR_FIELDS)
    if not names:
        raise ValueError("contour_plot: no field to plot")
    slices = default_slices(sim.mesh) if slices is None else tuple(slices)
    fig, axes = _figure(len(slices) * len(names), ncols=len(names), size=(4.4, 3.8))
    scale = length_ref or 1.0
    unit = "/L_R$" if length_ref else "$ [m]"
    for row, (normal, at) in enumerate(slices):
        data = slice_values(sim, normal, at, n, names)
        a, b = ("xyz".index(c) + 1 for c in data["axes"])
        for col, name in enumerate(names):
            ax = axes[row * len(names) + col]
            values = data[name]
            lo, hi = _colour_range(values)
            if np.isfinite(values).any():
                art = ax.contourf(data["u"] / scale, data["v"] / scale,
                                  np.ma.masked_invalid(values),
                                  levels=np.linspace(lo, hi, 21), cmap="viridis")
                fig.colorbar(art, ax=ax).set_label(_label(name))
            else:
                ax.text(0.5, 0.5, "the plane misses the body", ha="center",
                        transform=ax.transAxes)
            k = "xyz".index(normal) + 1
            ax.set_title(f"{LABELS.get(name, name)} at $X_{k}$ = {at:.4g} m")
            ax.set_aspect("equal")
            ax.locator_params(axis="x", nbins=4)
            ax.set_xlabel(f"$X_{a}{unit}")
            ax.set_ylabel(f"$X_{b}{unit}")
    fig.suptitle(title if title is not None else f"t = {sim.t:.6g} s")
    from .parallel import is_root

    if not is_root(sim.mesh):  # MPI: every rank sampled the planes, rank 0 writes
        import matplotlib.pyplot as plt

        plt.close(fig)
        return None
    return save_figure(fig, path)


def contour_plot(sim, path, names=None, title=None, length_ref: float | None = None,
                 ncols: int = 3, slices=None) -> Path:
    """PNG with one ``tripcolor`` panel per field over the reference configuration (2D),
    or, for a 3D mesh, one ``contourf`` panel per slice plane and field.

    Parameters
    ----------
    sim : ngcryo.Simulation
    path : path-like
    names : sequence of str, optional
        Panels; default the paper's six (T, phi, d, P11, P22, P12) among the active fields.
    title : str, optional
        Figure title (default: the current time).
    length_ref : float, optional
        Axes in X / length_ref instead of metres.
    ncols : int
        Panels per row (2D).
    slices : sequence of (normal, at), optional
        3D: the planes X_normal = at [m] (``normal`` x, y or z), one row of panels each;
        default the three mid-planes of the bounding box (:func:`default_slices`).

    Notes
    -----
    Quadrilaterals are split into two triangles; values are the vertex averages of
    :func:`vertex_values` with Gouraud shading, so element-wise discontinuous stresses are
    smoothed over one element (fine for plots, not for reading off peaks). In 3D the
    fields are evaluated on a regular grid of each plane (:func:`slice_values`), blank
    outside the body.
    """
    if sim.mesh.dim == 3:
        return _slice_plot(sim, path, names, title, length_ref, slices)
    if sim.mesh.dim != 2:
        raise ValueError(f"contour_plot: needs a 2D or 3D mesh, got dim = {sim.mesh.dim}")
    names = _resolve(sim, names, default=PAPER_CONTOUR_FIELDS)
    if not names:
        raise ValueError("contour_plot: no field to plot")
    sampling = _vertex_sampling(sim.mesh)
    averaged = sampling.averaged(scalar_fields(sim, names))
    if averaged is None:  # MPI: only rank 0 draws
        return None
    tris = sampling.triangles()
    import matplotlib.tri as mtri

    scale = length_ref or 1.0
    tri = mtri.Triangulation(sampling.points[:, 0] / scale, sampling.points[:, 1] / scale, tris)
    fig, axes = _figure(len(names), ncols=min(ncols, len(names)), size=(4.4, 3.8))
    for ax, name in zip(axes, names):
        values = averaged[name]
        lo, hi = _colour_range(values)
        art = ax.tripcolor(tri, values, shading="gouraud", cmap="viridis", vmin=lo, vmax=hi)
        cb = fig.colorbar(art, ax=ax)
        cb.set_label(_label(name))
        ax.set_title(LABELS.get(name, name))
        ax.set_aspect("equal")
        ax.locator_params(axis="x", nbins=4)  # wide samples: "-0.0050" labels overlapped
        ax.set_xlabel("$X_1/L_R$" if length_ref else "$X_1$ [m]")
        ax.set_ylabel("$X_2/L_R$" if length_ref else "$X_2$ [m]")
    for ax in axes[len(names):]:
        ax.set_visible(False)
    fig.suptitle(title if title is not None else f"t = {sim.t:.6g} s")
    return save_figure(fig, path)


# -- VTK -------------------------------------------------------------------------------------
class VTKSeries:
    """A ParaView time series of the fields: VTU files and a ``.pvd`` index.

    Parameters
    ----------
    sim : ngcryo.Simulation
    folder : path-like
        Output folder (created).
    names : sequence of str, optional
        Scalar names (see :func:`scalar_fields`); default all active ones. The displacement
        ``u`` [m] is added as a 3-component vector (for ParaView's "Warp by vector") when
        mechanics is active and ``with_displacement`` is true.
    basename : str
        File stem, default ``"fields"``.

    Notes
    -----
    The layout is that of NGSolve's ``VTKOutput`` at subdivision 0: every element is its own
    cell with its own copies of its vertices, which carry the fields' values at that
    element's vertices (continuous fields agree between neighbours, the element-wise
    stresses stay discontinuous). The values come from one compiled evaluation at all
    element vertices (:func:`_values`) and meshio writes the file (binary, zlib, single
    precision). ``VTKOutput`` evaluates each stress component point by point: 60 s per file
    at 200^2 (Case I's mesh) against about 1 s here.

    The files are ``<folder>/fields.vtu`` for the first write and ``fields_step00001.vtu``,
    ``fields_step00002.vtu``, ... after (NGSolve's names). Each file appears complete or not
    at all: it is written into the hidden staging folder ``<folder>/.partial/`` and the
    finished file is renamed into ``<folder>``. This class (re)writes ``fields.pvd``
    atomically after every write, listing all written times with relative file names, so
    the series is readable after any number of writes. H is written as its
    piecewise-constant projection, renewed before each write. :meth:`state` /
    :meth:`restore` carry the list of written files through a checkpoint (a resumed run
    continues the numbering).
    """

    def __init__(self, sim, folder, names=None, basename: str = "fields",
                 with_displacement: bool = True):
        self.sim = sim
        self.names = _resolve(sim, names)
        self._history = _history_projection(sim) if "H" in self.names else None
        self._coefs = {n: _scalar_cf(sim, n, self._history) for n in self.names}
        if with_displacement and "mechanics" in sim.fields:
            self._coefs["u"] = sim.quantity("u")
        self.labels = list(self._coefs)
        self._sampling = _VertexSampling(sim.mesh)
        points = np.zeros((self._sampling.flat.size, 3), dtype=np.float32)
        points[:, :sim.mesh.dim] = self._sampling.points[self._sampling.flat]
        cells = self._sampling.cells()
        from .parallel import is_parallel
        # MPI: every rank samples its own elements; rank 0 gathers the element-vertex
        # points, cells and values (each element is its own cell: plain concatenation)
        # and alone writes the files
        self._comm = sim.mesh.comm.mpi4py if is_parallel(sim.mesh) else None
        if self._comm is not None:
            parts = self._comm.gather((points, cells), root=0)
            if self._comm.rank == 0:
                offset, merged = 0, []
                for pts, blocks in parts:
                    merged += [(kind, rows + offset) for kind, rows in blocks]
                    offset += pts.shape[0]
                points = np.concatenate([pts for pts, _ in parts])
                cells = merged
        self.writer = (VTUSeriesWriter(folder, points, cells, basename)
                       if self._comm is None or self._comm.rank == 0 else None)

    folder = property(lambda self: self.writer.folder)
    basename = property(lambda self: self.writer.basename)
    pvd = property(lambda self: self.writer.pvd)
    _staging = property(lambda self: self.writer._staging)

    def _gathered(self) -> dict | None:
        """The point data of all ranks on rank 0 (None elsewhere); serial: this rank's."""
        if self._sampling.flat.size:
            local = as_point_data(self._sampling.evaluate(self._coefs))
        else:
            local = None
        if self._comm is None:
            return local
        parts = [p for p in self._comm.gather(local, root=0) or [] if p is not None]
        if self._comm.rank != 0:
            return None
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    @property
    def series(self) -> list:
        """The written (time [s], file name) pairs."""
        return self.writer.series if self.writer is not None else getattr(self, "_mirror", [])

    def _check_finite(self) -> None:
        vectors = dict(self.sim.store.gf)
        if "damage" in self.sim.fields:
            vectors["H"] = self.sim.fields["damage"].history
        for sym, gf in vectors.items():
            from .parallel import gsum
            values = gf.vec.FV().NumPy()
            bad = int(gsum(self.sim.mesh, float(np.count_nonzero(~np.isfinite(values)))))
            if bad:  # (MPI: on every rank)
                raise ValueError(f"VTKSeries.write: {sym} has {bad} non-finite value(s) at "
                                 f"t = {self.sim.t:.6g} s; refusing to write")

    def _write_file(self, path: Path) -> None:
        """Write the current fields to the VTU file ``path``."""
        self.writer.write_vtu(path, self._data)

    def write(self, time: float | None = None) -> Path:
        """Write the current fields at ``time`` [s] (default ``sim.t``); returns the .vtu.

        Raises
        ------
        ValueError
            If any unknown vector (or H) holds NaN or Inf; nothing is written then.
        """
        t = float(self.sim.t if time is None else time)
        self._check_finite()
        if self._history is not None:
            self._history.update()
        self._data = self._gathered()  # (collective under MPI)
        path = None if self.writer is None else self.writer.write(
            t, lambda path: self._write_file(path))
        if self._comm is not None:  # every rank knows what was written (pipeline.VTK
            # decides on it: the ranks must take the same branch)
            self._mirror = self._comm.bcast(self.series if self.writer else None, root=0)
        return path

    def state(self) -> list:
        """The written (time [s], file name) pairs, JSON-serializable (for a checkpoint)."""
        return self.writer.state() if self.writer is not None else []

    def restore(self, series) -> None:
        """Continue the series of a checkpoint (:meth:`VTUSeriesWriter.restore`)."""
        if self.writer is not None:
            self.writer.restore(series)

    def close(self) -> None:
        """Remove the staging folder (a later :meth:`write` makes it again)."""
        if self.writer is not None:
            self.writer.close()

    def __call__(self, sim, info) -> None:
        """Callback form: write every accepted step (filter with ``scene.output_times``)."""
        self.write(info.time)


# -- per-step series ------------------------------------------------------------------------
#: columns of :class:`SeriesRecorder` (``series.csv``), in order
SERIES_COLUMNS = ("time", "d_max", "crack_energy", "elastic_energy", "frozen_fraction",
                  "damaged_fraction")
#: the field each series column needs (an inactive field leaves its cells empty)
SERIES_FIELDS = {"d_max": "damage", "crack_energy": "damage", "elastic_energy": "mechanics",
                 "frozen_fraction": "freezing", "damaged_fraction": "damage"}
#: the threshold of ``damaged_fraction``: the volume fraction where d > DAMAGE_THRESHOLD
DAMAGE_THRESHOLD = 0.1
SERIES_LABELS = {"d_max": r"$\max\, d$", "crack_energy": r"$\Gamma$",
                 "elastic_energy": r"$\int \psi_{el}\, dV$",
                 "frozen_fraction": r"$\int (1-\phi)\, dV / V$",
                 "damaged_fraction": r"$|\{d > %g\}| / V$" % DAMAGE_THRESHOLD}


def series_units(dim: int) -> dict:
    """Units of the series columns on a ``dim``-dimensional mesh (energies per unit
    thickness in 2D)."""
    energy = "J/m" if dim == 2 else "J"
    return {"time": "s", "d_max": "-", "crack_energy": energy, "elastic_energy": energy,
            "frozen_fraction": "-", "damaged_fraction": "-"}


class SeriesRecorder:
    """Integral quantities of every accepted step: a ``sim.run(callback=...)`` callback that
    keeps one row per call and appends it to a CSV file (``series.csv`` of ``ngcryo run``).

    Columns (:data:`SERIES_COLUMNS`), on the reference configuration, V = int 1 dV:

    * ``time`` [s];
    * ``d_max`` [-]: the largest d over the element-vertex samples, the definition of
      ``summary()["d_max"]`` (for P1 d its largest nodal value);
    * ``crack_energy`` Gamma = int G_c (d^2 / (2 l) + l/2 |grad d|^2) dV [J/m in 2D, per unit
      thickness; J in 3D] (``constitutive.crack_density``; exact quadrature for P1/Q1 d on
      straight elements);
    * ``elastic_energy`` = int psi_el dV [J/m in 2D; J in 3D], the degraded stored energy of
      the mechanics field (``sim.quantity("psi_el")``). In the mixed u--p formulation this
      is the perturbed-Lagrangian density g_d (mu/2 (Ibar_1^e - 3) + p ln J^e - p^2/(2K))
      evaluated at the discrete (u, p): it equals g_d psi_0 where p = K ln J^e holds
      pointwise, and differs from int g_d psi_0 by the discrete pressure's mismatch
      (second order in it) elsewhere;
    * ``frozen_fraction`` = int (1 - phi) dV / V [-] (phi = 1 liquid, 0 ice);
    * ``damaged_fraction`` = |{d > 0.1}| / V [-]: the indicator ``IfPos(d - 0.1, 1, 0)``
      integrated with a Gauss rule of order 2 p_d + 6 (the same as the study's
      ``damaged_fraction``), exact on elements the level set d = 0.1 does not cross; on a
      crossed element the error is at most its volume.

    The integrals use ``ngsolve.Integrate`` with order 2 p + 2 (p the largest polynomial
    order of the fields involved), the indicator excepted. A column whose field is not
    active in the scene is empty (None in :attr:`rows`, an empty CSV cell).

    Parameters
    ----------
    sim : ngcryo.Simulation
    path : path-like, optional
        CSV file. :meth:`start` (re)writes it atomically with the rows so far, every
        :meth:`record` then appends its row and flushes: a killed run keeps the rows
        written (a resumed run rewrites the file from the checkpoint's rows,
        :meth:`restore`). Without a path the rows are only kept in memory.
    damage_threshold : float
        Threshold of ``damaged_fraction`` (default 0.1).
    """

    def __init__(self, sim, path=None, damage_threshold: float = DAMAGE_THRESHOLD):
        from ngsolve import IfPos, Integrate

        from .constitutive import crack_density

        self.sim = sim
        self.path = None if path is None else Path(path)
        self.threshold = float(damage_threshold)
        self.units = series_units(sim.mesh.dim)
        self.active = {c: SERIES_FIELDS[c] in sim.fields for c in SERIES_COLUMNS[1:]}
        self.rows: list[dict] = []
        self._integrate = Integrate
        mesh = sim.mesh
        self.volume = float(Integrate(CoefficientFunction(1.0), mesh, order=2))
        gf = sim.store.gf
        self._integrals = {}  # name -> (compiled CF, order)
        if "damage" in sim.fields:
            d = gf["d"]
            pd = d.space.globalorder
            dmg = sim.scene.material.damage
            from ngsolve import Grad

            self._integrals["crack_energy"] = (
                crack_density(d, Grad(d), dmg).Compile(), 2 * pd + 2)
            self._integrals["damaged_fraction"] = (
                IfPos(d - self.threshold, 1.0, 0.0).Compile(), 2 * pd + 6)
            self._sampling = _VertexSampling(mesh)
            self._d = d
        if "mechanics" in sim.fields:
            pu = max(g.space.globalorder for g in gf.values())  # psi_el reads them all
            self._integrals["elastic_energy"] = (
                CoefficientFunction(sim.quantity("psi_el")).Compile(), 2 * pu + 2)
        if "freezing" in sim.fields:
            phi = gf["phi"]
            self._integrals["frozen_fraction"] = (
                CoefficientFunction(1.0 - phi).Compile(), 2 * phi.space.globalorder + 2)

    # -- values -------------------------------------------------------------------------
    def values(self, time: float | None = None) -> dict:
        """The row of the current state (labelled ``time``, default ``sim.t``)."""
        sim = self.sim
        row = {c: None for c in SERIES_COLUMNS}
        row["time"] = float(sim.t if time is None else time)
        for name, (cf, order) in self._integrals.items():
            value = float(self._integrate(cf, sim.mesh, order=order))
            if name in ("frozen_fraction", "damaged_fraction"):
                value /= self.volume
            row[name] = value
        if "damage" in sim.fields:
            from .parallel import gmax
            s = self._sampling.samples(self._d) if self._sampling.flat.size else np.zeros(0)
            row["d_max"] = gmax(sim.mesh, float(np.max(s, initial=-np.inf)))
        return row

    def record(self, time: float | None = None) -> dict:
        """Compute, keep and (with a path) append the row of the current state."""
        row = self.values(time)
        self.rows.append(row)
        if self.path is not None:
            if not self.path.is_file():
                self.start()
            else:
                with open(self.path, "a", newline="") as fh:
                    fh.write(self._line(row))
                    fh.flush()
        return row

    def __call__(self, sim, info) -> None:
        """Callback form: one row per accepted step, at ``info.time``."""
        self.record(info.time)

    # -- file ---------------------------------------------------------------------------
    def _header(self) -> str:
        units = ", ".join(f"{c} {self.units[c]}" for c in SERIES_COLUMNS)
        inactive = [c for c in SERIES_COLUMNS[1:] if not self.active[c]]
        text = (f"# per accepted step; units: {units}; damaged_fraction: d > {self.threshold:g}"
                + (f"; empty (inactive field): {', '.join(inactive)}" if inactive else "")
                + "\n")
        return text + ",".join(SERIES_COLUMNS) + "\n"

    @staticmethod
    def _line(row: dict) -> str:
        cells = []
        for c in SERIES_COLUMNS:
            v = row.get(c)
            cells.append("" if v is None else repr(float(v)))
        return ",".join(cells) + "\n"

    def start(self) -> Path:
        """(Re)write the CSV atomically: header and the rows so far."""
        if self.path is None:
            raise ValueError("SeriesRecorder.start: no path")
        with atomic_path(self.path) as tmp:
            tmp.write_text(self._header() + "".join(self._line(r) for r in self.rows))
        return self.path

    # -- checkpoint ---------------------------------------------------------------------
    def to_arrays(self) -> dict:
        """The rows as one float array per column (NaN for an empty cell), for a
        checkpoint; :meth:`restore` reads them back exactly."""
        return {c: np.array([np.nan if r[c] is None else float(r[c]) for r in self.rows],
                            dtype=float) for c in SERIES_COLUMNS}

    def restore(self, arrays: dict) -> None:
        """Continue from the rows of a checkpoint (:meth:`to_arrays`): rows written after it
        (by a run killed later) are dropped; the CSV is rewritten (with a path)."""
        n = len(np.asarray(arrays.get("time", [])))
        rows = []
        for k in range(n):
            row = {}
            for c in SERIES_COLUMNS:
                col = np.asarray(arrays.get(c, np.full(n, np.nan)), dtype=float)
                v = float(col[k])
                row[c] = None if (c != "time" and not self.active[c]) or math.isnan(v) else v
            rows.append(row)
        self.rows = rows
        if self.path is not None:
            self.start()

    # -- digest and figure --------------------------------------------------------------
    def digest(self) -> dict:
        """``{name: {"end", "peak", "peak_time"}}`` of the active integral columns
        (crack_energy, elastic_energy, frozen_fraction, damaged_fraction): the last row's
        value, the largest row value and the time of its first occurrence [s]; None
        without rows."""
        out = {}
        for c in ("crack_energy", "elastic_energy", "frozen_fraction", "damaged_fraction"):
            if not self.active[c]:
                continue
            pairs = [(r["time"], r[c]) for r in self.rows
                     if r[c] is not None and math.isfinite(r[c])]
            if not pairs:
                out[c] = {"end": None, "peak": None, "peak_time": None}
                continue
            k = int(np.argmax([v for _, v in pairs]))
            end = self.rows[-1][c]
            out[c] = {"end": None if end is None else _finite_or_none(end),
                      "peak": float(pairs[k][1]), "peak_time": float(pairs[k][0])}
        return out

    def plot(self, path, title: str | None = None, t_ref: float | None = None) -> Path | None:
        """PNG with one small panel per active column against time; None without rows."""
        names = [c for c in SERIES_COLUMNS[1:] if self.active[c]]
        if not self.rows or not names:
            return None
        t = np.array([r["time"] for r in self.rows], dtype=float)
        fig, axes = _figure(len(names), ncols=min(3, len(names)), size=(3.6, 2.8))
        for ax, name in zip(axes, names):
            v = np.array([np.nan if r[name] is None else r[name] for r in self.rows])
            ax.plot(t / t_ref if t_ref else t, v, lw=1.2)
            ax.set_xlabel(r"$\tau = t/t_R$" if t_ref else "$t$ [s]")
            ax.set_ylabel(f"{SERIES_LABELS[name]} [{self.units[name]}]")
            ax.set_title(name, fontsize=9)
            ax.grid(alpha=0.3)
        for ax in axes[len(names):]:
            ax.set_visible(False)
        if title:
            fig.suptitle(title)
        return save_figure(fig, path)


# -- summary ---------------------------------------------------------------------------------
def _finite_or_none(v):
    v = float(v)
    return v if math.isfinite(v) else None


def summary(sim, wall_time: float | None = None, series: SeriesRecorder | None = None) -> dict:
    """JSON-serializable digest of a run.

    Field extrema are over the element-vertex samples of the current state (see module
    notes): ``d_max``, ``phi_min``/``phi_max``, ``T_min``/``T_max`` [K], ``P11_abs_max``,
    ``P22_abs_max``, ``P12_abs_max`` [Pa], ``psi_el_max`` and ``H_max`` [J/m^3] (H over its
    quadrature-point values, exact), present only when the field is active. Cost counters
    sum ``sim.history``: ``steps``, ``passes`` (staggered), ``newton_iterations`` (per
    block), ``factorizations`` (all blocks; per block in ``block_factorizations``),
    ``block_lagged_solves`` (per block: fresh tangents solved on a kept factorization),
    ``retries``, ``substeps`` (multirate (T, phi) substeps), ``substep_retries`` (failed
    (T, phi) substeps, cut back and redone), ``unconverged_steps``
    (steps accepted at the staggered pass limit), ``step_wall`` [s] (failed attempts
    included) and ``block_wall`` [s] (per block: its solves, the damage history's update
    included; the rest of ``step_wall`` is the step control, bounds checks and the
    staggered change norms); plus ``time`` (simulated, [s]) and ``wall_time`` [s] as given.
    With ``series``: ``crack_energy``, ``elastic_energy``, ``frozen_fraction`` and
    ``damaged_fraction``, each ``{"end", "peak", "peak_time"}`` over its rows
    (:meth:`SeriesRecorder.digest`; only the active ones).

    Parameters
    ----------
    sim : ngcryo.Simulation
    wall_time : float, optional
        Wall-clock time of the run [s] (e.g. including meshing and output).
    series : SeriesRecorder, optional
        The run's per-step series (its end values, peaks and peak times are added).

    Returns
    -------
    dict
        Plain Python numbers, strings, lists and dicts; non-finite values become None.
    """
    from .parallel import gmax, gmin, gsum, is_parallel
    par = is_parallel(sim.mesh)
    out = {"name": getattr(sim.scene, "name", ""), "physics": list(sim.fields),
           "dim": int(sim.mesh.dim), "elements": int(gsum(sim.mesh, sim.mesh.ne)),
           # MPI: each vertex once (the P1 dofs' global count)
           "vertices": int(_global_vertices(sim.mesh) if par else sim.mesh.nv),
           "ndof": {s: int(gf.space.ndofglobal if par else gf.space.ndof)
                    for s, gf in sim.store.gf.items()},
           "time": float(sim.t), "steps": int(sim.step_count)}
    names = [n for n in ("T", "phi", "d", "P11", "P22", "P12", "psi_el") if _available(sim, n)]
    if names:
        sampling = _VertexSampling(sim.mesh)
        cfs = scalar_fields(sim, names)
        values = (sampling.evaluate(cfs) if sampling.flat.size
                  else {n: np.zeros(0) for n in cfs})
        hi = lambda v: gmax(sim.mesh, float(np.max(v, initial=-np.inf)))  # noqa: E731
        lo = lambda v: gmin(sim.mesh, float(np.min(v, initial=np.inf)))  # noqa: E731
        for name, v in values.items():
            if name in ("T", "phi"):
                out[f"{name}_min"] = _finite_or_none(lo(v))
                out[f"{name}_max"] = _finite_or_none(hi(v))
            elif name in ("d", "psi_el"):
                out[f"{name}_max"] = _finite_or_none(hi(v))
            else:
                out[f"{name}_abs_max"] = _finite_or_none(hi(np.abs(v)))
    if "damage" in sim.fields:
        h = sim.fields["damage"].history.vec.FV().NumPy()
        h_max = gmax(sim.mesh, float(np.max(h, initial=-np.inf)))
        out["H_max"] = _finite_or_none(h_max) if h_max != -np.inf else 0.0
    newton: dict = {}
    block_wall: dict = {}
    block_factorizations: dict = {}
    block_lagged: dict = {}
    for info in sim.history:
        for block, its in info.report.newton_iterations.items():
            newton[block] = newton.get(block, 0) + int(its)
        for block, seconds in getattr(info.report, "block_wall", {}).items():
            block_wall[block] = block_wall.get(block, 0.0) + float(seconds)
        for block, count in getattr(info.report, "block_factorizations", {}).items():
            block_factorizations[block] = block_factorizations.get(block, 0) + int(count)
        for block, count in getattr(info.report, "block_lagged_solves", {}).items():
            block_lagged[block] = block_lagged.get(block, 0) + int(count)
    out.update({
        "passes": int(sum(i.report.passes for i in sim.history)),
        "newton_iterations": newton,
        "factorizations": int(sum(i.report.factorizations for i in sim.history)),
        "block_factorizations": block_factorizations,
        "block_lagged_solves": block_lagged,
        "retries": int(sum(i.retries for i in sim.history)),
        "substeps": int(sum(getattr(i.report, "substeps", 0) for i in sim.history)),
        "substep_retries": int(sum(getattr(i.report, "substep_retries", 0)
                                   for i in sim.history)),
        "unconverged_steps": int(sum(not i.report.converged for i in sim.history)),
        "step_wall": float(sum(i.wall for i in sim.history)),
        "block_wall": block_wall,
        "wall_time": None if wall_time is None else float(wall_time),
    })
    if series is not None:
        out.update(series.digest())
    return out


def _global_vertices(mesh) -> int:
    """Vertices of a distributed mesh, each once (a vertex on a subdomain interface is on
    every rank holding it): the global number of P1 dofs."""
    from ngsolve import H1

    return int(H1(mesh, order=1).ndofglobal)


def write_summary(path, data: dict) -> Path:
    """Write ``data`` as indented, strict JSON (no NaN), atomically; returns the path."""
    return write_json(path, data)
