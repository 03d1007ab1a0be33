"""Scene files: a whole run described in TOML (docs/scene-files.md).

:func:`load_scene` reads a scene file and returns a :class:`~ngcryo.cases.Case`, which
:func:`ngcryo.case_runner.run_case` runs (``ngcryo run my_scene.toml``). The file is
checked entry by entry before any mesh is built where the check does not need the mesh;
bad input raises ``ValueError`` with one line naming the file, the entry (e.g.
``boundary.top.temperature``), its value and what is allowed. Boundary names are checked
against the mesh once it is built (:func:`ngcryo.geometry.check_boundaries`). Relative
file paths are relative to the scene file.
"""

from __future__ import annotations

import ast
import csv
import dataclasses
import difflib
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from . import geometry
from .cases import CASE_MATERIAL, Case, PiecewiseLinear
from .parameters import Material, representative_cases, sent_validation, solidification_validation
from .scene import PHYSICS, Convection, DisplacementBC, Pin
from .user_scene import (
    RECIPES,
    SEED_KEYS,
    auto_pins,
    build_case,
    check_inside,
    check_instants,
    check_slices,
    output_instants,
    show_value,
)

__all__ = ["HISTORY_ENERGIES", "PRESETS", "RUN_OPTIONS", "SHAPES", "auto_pins", "check_scene",
           "load_scene", "material_parameters", "scenes_folder", "shipped_scenes"]

#: built-in shapes: their builder, dimension, keyword arguments and boundary names
SHAPES: dict[str, dict[str, Any]] = {
    "square": {"dim": 2, "keys": ("side", "n", "maxh", "quads", "grading", "quarter"),
               "boundaries": ("left", "right", "top", "bottom")},
    "square_annulus": {"dim": 2, "keys": ("side", "inner_side", "maxh", "quarter"),
                       "boundaries": ("outer", "inner"),
                       "quarter_boundaries": ("outer", "inner", "cut_x", "cut_y")},
    "kidney": {"dim": 2, "keys": ("side", "maxh", "curve_order"), "boundaries": ("outer",)},
    "kidney_solid": {"dim": 3, "keys": ("side", "maxh", "curve_order"),
                     "boundaries": ("outer",)},
    "cryovial": {"dim": 3, "keys": ("radius", "height", "maxh", "curve_order"),
                 "boundaries": ("bottom", "top", "wall")},
    "box": {"dim": 3, "keys": ("size", "maxh"),
            "boundaries": ("left", "right", "front", "back", "bottom", "top")},
}

#: material presets: a name -> the Material it gives (before the file's overrides)
PRESETS = {
    "representative_cases": representative_cases,
    "solidification_validation": solidification_validation,
    "sent_validation": sent_validation,
    **{name: (lambda name=name: representative_cases(**CASE_MATERIAL[name]))
       for name in CASE_MATERIAL},
}

_TOP = ("name", "description", "physics", "geometry", "material", "boundary", "initial",
        "pins", "timing", "outputs", "solver", "whole")
#: the tables a ``[whole]`` table may give (they replace the quarter's for ``quarter = false``)
_WHOLE = ("boundary", "initial", "pins", "outputs")
_GEOMETRY_FILE = ("file", "maxh", "local_maxh", "curve_order")
_GEOMETRY_COMMON = ("shape", "refine")
_BOUNDARY = ("temperature", "convection", "heat_flux", "displacement")
_INITIAL = ("T", "phi", "d", "seed")
_SEED = SEED_KEYS
_TIMING = ("end_time", "end_tau", "dt", "output_times", "output_tau", "reference_length")
_OUTPUTS = ("line", "probe", "lines", "probes", "vtk_times", "slices")
_SOLVER = ("recipe", "substep", "damage_increment", "front_increment", "history_energy",
           "linear_solver")
#: the values of ``solver.history_energy`` (``Scene.history_energy``)
HISTORY_ENERGIES = ("pressure", "displacement")
_CAD = (".step", ".stp", ".iges", ".igs", ".brep")
_AXES = ("x", "y", "z")
#: functions and names an expression may use (``x``, ``y``, ``z``: the coordinates [m])
_FUNCTIONS = ("min", "max", "abs", "exp", "sqrt", "sin", "cos", "log", "atan2")


def scenes_folder() -> Path:
    """The folder of the scene files shipped with ngcryo."""
    return Path(__file__).resolve().parent / "scenes"


def shipped_scenes() -> dict[str, Path]:
    """Name -> path of the shipped scene files (``ngcryo/scenes/*.toml``)."""
    return {p.stem: p for p in sorted(scenes_folder().glob("*.toml"))}


_NOTHING = object()  # an entry that is absent


class _Reader:
    """Checks of one file's entries; every error names ``<file>: <entry> = <value>``."""

    def __init__(self, path: Path):
        self.path = path
        self.base = path.parent
        self.files: dict[str, Path] = {}  # every file read: as the scene names it -> path

    def fail(self, entry: str, value, allowed: str):
        shown = "" if value is _NOTHING else f" = {show_value(value)}"
        raise ValueError(f"{self.path.name}: {entry}{shown}: {allowed}")

    def keys(self, table, allowed, entry: str) -> dict:
        if not isinstance(table, dict):
            self.fail(entry, table, f"must be a table with keys from {list(allowed)}")
        for key in table:
            if key not in allowed:
                close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                self.fail(f"{entry}.{key}" if entry else key, table[key],
                          f"unknown key{hint}; allowed: {', '.join(allowed)}")
        return table

    def number(self, table, key, entry, *, default=None,
               required=False, low=None, low_open=False, integer=False, high=None):
        """A finite number (int or float, not a bool) from ``table[key]``, or ``default``;
        ``low`` (exclusive with ``low_open``) and ``high`` (inclusive) bound it."""
        where = f"{entry}.{key}" if entry else key
        if key not in table:
            if required:
                self.fail(where, _NOTHING, "missing; must be given")
            return default
        v = table[key]
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if integer:
            ok = isinstance(v, int) and not isinstance(v, bool)
        if ok and low is not None:
            ok = v > low if low_open else v >= low
        if ok and high is not None:
            ok = v <= high
        if not ok:
            what = "an integer" if integer else "a finite number"
            bound = "" if low is None else f" {'>' if low_open else '>='} {low:g}"
            if low is not None and high is not None:
                bound = f" in {'(' if low_open else '['}{low:g}, {high:g}]"
            self.fail(where, v, f"must be {what}{bound}")
        return v

    def point(self, value, entry, dim=None):
        ok = isinstance(value, list) and len(value) in ((dim,) if dim else (2, 3)) and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
            for c in value)
        if not ok:
            self.fail(entry, value, f"must be a point [x, y{', z' if dim != 2 else ''}] of "
                      "finite coordinates [m]" + (f" ({dim}D geometry)" if dim else ""))
        return tuple(float(c) for c in value)

    def file(self, value, entry, suffixes=None) -> Path:
        if not isinstance(value, str) or not value:
            self.fail(entry, value, "must be a file path (relative to the scene file)")
        p = Path(value)
        p = p if p.is_absolute() else self.base / p
        if suffixes and p.suffix.lower() not in suffixes:
            self.fail(entry, value, f"file type not known; allowed: {', '.join(suffixes)}")
        if not p.is_file():
            self.fail(entry, value, f"file not found (looked for {str(p)!r})")
        self.files[value] = p
        return p

    # -- values of time ------------------------------------------------------------------
    def time_function(self, value, entry: str, kind: str):
        """A number, an inline table ``[[t, v], ...]``, ``{csv = "file"}``, a ramp
        ``{from, to, rate, start}`` or an expression of x, y, z (constant in time): a
        float, a :class:`PiecewiseLinear` or a CoefficientFunction."""
        if isinstance(value, str):
            return _expression(value, entry, self)()
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            self._check_values(np.array([float(value)]), value, entry, kind)
            return float(value)
        if isinstance(value, list):
            return self._table(value, entry, kind, value)
        if isinstance(value, dict):
            if "csv" in value:
                self.keys(value, ("csv",), entry)
                return self._table(self._read_csv(value["csv"], f"{entry}.csv"),
                                   f"{entry}.csv", kind, value["csv"])
            self.keys(value, ("from", "to", "rate", "start"), entry)
            start = self.number(value, "start", entry, default=0.0, low=0.0)
            a = self.number(value, "from", entry, required=True)
            b = self.number(value, "to", entry, required=True)
            rate = self.number(value, "rate", entry, required=True, low=0.0, low_open=True)
            self._check_values(np.array([a, b], dtype=float), value, entry, kind)
            return PiecewiseLinear((float(start), float(start) + abs(b - a) / rate),
                                   (float(a), float(b)))
        self.fail(entry, value, f"must be a number, a table [[t, value], ...], {{csv = "
                  f"\"file.csv\"}}, a ramp {{from, to, rate, start}} or an expression of x, "
                  f"y, z ({_UNITS[kind]})")

    def _table(self, rows, entry, kind, shown):
        ok = isinstance(rows, list) and len(rows) >= 1 and all(
            isinstance(r, list) and len(r) == 2 and all(
                isinstance(c, (int, float)) and not isinstance(c, bool) for c in r)
            for r in rows)
        if not ok:
            self.fail(entry, shown, "must be a table of rows [t, value] of numbers")
        t = np.array([float(r[0]) for r in rows])
        v = np.array([float(r[1]) for r in rows])
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            self.fail(entry, shown, "must hold finite numbers only")
        if np.any(np.diff(t) <= 0):
            k = int(np.flatnonzero(np.diff(t) <= 0)[0])
            self.fail(entry, shown, f"times must increase: row {k + 2} (t = {t[k + 1]:g}) "
                      f"does not follow row {k + 1} (t = {t[k]:g})")
        if t[0] < 0:
            self.fail(entry, shown, "times must be >= 0 s")
        self._check_values(v, shown, entry, kind)
        return PiecewiseLinear(tuple(t.tolist()), tuple(v.tolist()))

    def _check_values(self, v, shown, entry, kind):
        if kind == "temperature" and np.any(v <= 0):
            self.fail(entry, shown, "must be a temperature > 0 [K]")
        if not np.all(np.isfinite(v)):
            self.fail(entry, shown, f"must be finite ({_UNITS[kind]})")

    def _read_csv(self, value, entry):
        """Rows of two numbers t, value; '#' comments, empty lines and one header line
        before the first row are skipped."""
        path = self.file(value, entry, (".csv", ".txt"))
        rows, header = [], False
        with open(path, newline="") as fh:
            for k, line in enumerate(csv.reader(fh), start=1):
                cells = [c.strip() for c in line]
                if not any(cells) or cells[0].startswith("#"):
                    continue
                try:
                    rows.append([float(cells[0]), float(cells[1])])
                except (ValueError, IndexError):
                    if rows or header:
                        self.fail(entry, value, f"line {k} ({','.join(cells)!r}) is not "
                                  "two numbers t, value")
                    header = True
        if not rows:
            self.fail(entry, value, "has no rows of two numbers t, value")
        return rows


_UNITS = {"temperature": "K", "h": "W/(m^2 K)", "heat flux": "W/m^2", "displacement": "m"}


# -- expressions -------------------------------------------------------------------------
def _expression(text: str, entry: str, reader: _Reader):
    """A CoefficientFunction from an arithmetic expression of x, y, z (checked now,
    built later by calling the returned function)."""
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as err:
        reader.fail(entry, text, f"not an expression ({err.msg}); allowed: numbers, x, y, z, "
                    f"+ - * / **, pi and {', '.join(_FUNCTIONS)}")
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id not in (*_AXES, "pi", *_FUNCTIONS):
            close = difflib.get_close_matches(node.id, (*_AXES, "pi", *_FUNCTIONS), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            reader.fail(entry, text, f"unknown name {node.id!r}{hint}; allowed: x, y, z, pi, "
                        f"{', '.join(_FUNCTIONS)}")
        allowed = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Call, ast.Name, ast.Load,
                   ast.Constant, ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.USub,
                   ast.UAdd)
        if not isinstance(node, allowed) or isinstance(node, ast.Constant) and not isinstance(
                node.value, (int, float)) or isinstance(node, ast.Call) and (
                not isinstance(node.func, ast.Name) or node.func.id not in _FUNCTIONS
                or node.keywords):
            reader.fail(entry, text, "allowed: numbers, x, y, z, + - * / **, pi and "
                        f"{', '.join(_FUNCTIONS)}(...)")
    return lambda: _evaluate(tree.body)


def _evaluate(node):
    import ngsolve as ng

    if isinstance(node, ast.Constant):
        return float(node.value)
    if isinstance(node, ast.Name):
        return {"x": ng.x, "y": ng.y, "z": ng.z, "pi": math.pi}[node.id]
    if isinstance(node, ast.UnaryOp):
        v = _evaluate(node.operand)
        return -v if isinstance(node.op, ast.USub) else v
    if isinstance(node, ast.BinOp):
        a, b = _evaluate(node.left), _evaluate(node.right)
        op = type(node.op)
        return {ast.Add: lambda: a + b, ast.Sub: lambda: a - b, ast.Mult: lambda: a * b,
                ast.Div: lambda: a / b, ast.Pow: lambda: a ** b}[op]()
    args = [_evaluate(a) for a in node.args]
    name = node.func.id
    if name in ("min", "max"):
        out = args[0]
        for b in args[1:]:  # min(a, b) = IfPos(a - b, b, a): exact, as the cases' distance
            out = ng.IfPos(out - b, b, out) if name == "min" else ng.IfPos(out - b, out, b)
        return out
    if name == "abs":
        return ng.IfPos(args[0], args[0], -args[0])
    return getattr(ng, name)(*args)


# -- the loader ----------------------------------------------------------------------------
#: run options :func:`load_scene` replaces in a file (besides the material parameters)
RUN_OPTIONS = ("mesh_size", "dt", "end_time", "substep", "damage_increment", "front_increment",
               "refine", "grading", "quarter", "history_energy")


def load_scene(path: str | Path, *, end_time: float | None = None, dt: float | None = None,
               overrides: dict | None = None, mesh_size: float | None = None,
               substep: float | None = None, damage_increment: float | None = None,
               refine: int | None = None, grading: float | None = None,
               quarter: bool | None = None, history_energy: str | None = None,
               front_increment: float | None = None) -> Case:
    """Read the scene file ``path`` (TOML) into a :class:`~ngcryo.cases.Case`.

    Args:
        path: the scene file; relative paths inside it are relative to its folder.
        end_time: replaces the file's ``timing.end_time`` (output instants after it are
            dropped).
        dt: replaces the file's ``timing.dt``.
        overrides: material parameters replacing the file's (``--set``).
        mesh_size: replaces the file's mesh size: ``geometry.n`` of a square given by its
            cells per side, else ``geometry.maxh`` (not for a Gmsh mesh, read as meshed).
        substep: replaces ``solver.substep`` (``solver.recipe = "cases"`` only).
        damage_increment: replaces ``solver.damage_increment`` (the same): the wanted
            largest change of d per mechanics/damage step, in (0, 1].
        front_increment: replaces ``solver.front_increment`` (the same): the wanted
            largest change of phi per mechanics/damage step, in (0, 1].
        refine: replaces ``geometry.refine``: every cell split that many times (h / 2^refine,
            the grading kept, a curved boundary re-curved); an int >= 0. The step controls
            are not scaled with it (:func:`ngcryo.case_runner.make_case` does that).
        grading: replaces ``geometry.grading`` (shape = "square" only).
        quarter: replaces ``geometry.quarter`` (shape = "square" or "square_annulus").
            False on a file whose ``geometry.quarter = true`` needs its ``[whole]`` table
            (the whole shape's boundary, initial, pins and outputs tables); True needs a
            file of the quarter. False on a shape without a quarter keeps it whole.
        history_energy: replaces ``solver.history_energy`` (``Scene.history_energy``:
            "pressure" or "displacement").

    Returns:
        A Case whose ``scene`` is validated (``Scene.validate``) and whose ``extra``
        holds ``scene_file`` (the resolved path).

    Raises:
        ValueError: one line naming the file, the entry, its value and what is allowed.
    """
    return _assemble(_parse(path, end_time=end_time, dt=dt, overrides=overrides,
                            mesh_size=mesh_size, substep=substep,
                            damage_increment=damage_increment, refine=refine,
                            grading=grading, quarter=quarter,
                            history_energy=history_energy,
                            front_increment=front_increment))


def check_scene(path: str | Path, **options) -> dict:
    """Check the scene file ``path`` with the :func:`load_scene` keywords ``options``
    without building its mesh (the checks that need no mesh, as :func:`load_scene` makes
    them first).

    Returns:
        ``material`` (the resolved :class:`~ngcryo.parameters.Material`), ``size_key``
        (the geometry entry ``mesh_size`` replaces: ``"n"``, ``"maxh"`` or None when the
        file has none) and ``files``: name -> SHA-256 of the scene file (under its own
        name) and of every file it reads (as the scene names them).

    Raises:
        ValueError: as :func:`load_scene`.
    """
    p = _parse(path, **options)
    return {"material": p["material"], "size_key": p["size_key"], "files": p["files"]}


def _digest(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _parse(path, *, end_time=None, dt=None, overrides=None, mesh_size=None, substep=None,
           damage_increment=None, refine=None, grading=None, quarter=None,
           history_energy=None, front_increment=None) -> dict:
    """Every check that needs no mesh; the parts :func:`_assemble` builds the case of."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"scene file {str(path)!r} not found")
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path.name}: not valid TOML: {err}") from err
    r = _Reader(path)
    r.keys(data, _TOP, "")
    size_key = _options(r, data, mesh_size, substep, damage_increment, front_increment)
    _geometry_options(r, data, refine, grading, quarter)
    if history_energy is not None:
        solver = data.get("solver", {})
        data["solver"] = {**solver, "history_energy": history_energy} if isinstance(
            solver, dict) else solver
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        r.fail("name", name, "must be a non-empty string")
    description = data.get("description", "")
    if not isinstance(description, str):
        r.fail("description", description, "must be a string")
    physics = _physics(r, data.get("physics", list(PHYSICS)))
    build_mesh, dim, known, outline = _geometry(r, data.get("geometry", _NOTHING))
    material = _material(r, data.get("material", {}), overrides)
    boundary = _boundaries(r, data.get("boundary", {}), dim, known)
    pins = _pins(r, data.get("pins", "auto"), dim)
    initial = _initial(r, data.get("initial", {}), known, outline is not None)
    timing = _timing(r, data.get("timing", _NOTHING), end_time, dt, material)
    outputs = _outputs(r, data.get("outputs", {}), dim, timing, end_time)
    solver = _solver(r, data.get("solver", {}))
    files = {path.name: _digest(path)}
    files.update({shown: _digest(f) for shown, f in r.files.items()})
    return {"r": r, "path": path, "name": name, "description": description,
            "physics": physics, "build_mesh": build_mesh, "dim": dim, "outline": outline,
            "material": material, "boundary": boundary, "pins": pins, "initial": initial,
            "timing": timing, "outputs": outputs, "solver": solver, "end_time": end_time,
            "size_key": size_key, "files": files}


def _options(r, data, mesh_size, substep, damage_increment, front_increment):
    """Put the run options into the file's tables (checked there as the file's own
    entries); returns the geometry entry ``mesh_size`` replaces, or None."""
    g = data.get("geometry")
    key = None
    if isinstance(g, dict) and "shape" in g and g["shape"] in SHAPES:
        key = "n" if g["shape"] == "square" and "n" in g else "maxh"
    elif isinstance(g, dict) and isinstance(g.get("file"), str):
        key = None if g["file"].lower().endswith(".msh") else "maxh"
    if mesh_size is not None:
        if key is None:
            r.fail("mesh_size", mesh_size, "the geometry has no mesh size to replace (a "
                   "Gmsh mesh is read as meshed); allowed: a built-in shape or a CAD file")
        data["geometry"] = {**g, key: mesh_size}
    solver = data.get("solver", {})
    for option, value in (("substep", substep), ("damage_increment", damage_increment),
                          ("front_increment", front_increment)):
        if value is None:
            continue
        if not isinstance(solver, dict) or solver.get("recipe", "cases") != "cases":
            r.fail(option, value, "replaces solver.substep / solver.damage_increment / "
                   "solver.front_increment of solver.recipe = 'cases' only; the file has "
                   f"recipe = {solver.get('recipe') if isinstance(solver, dict) else solver!r}")
        solver = {**solver, option: value}
        data["solver"] = solver
    return key


def _geometry_options(r, data, refine, grading, quarter):
    """Put ``refine``, ``grading`` and ``quarter`` into ``[geometry]`` (checked there as the
    file's own entries) and, for the whole shape of a quarter's file, its ``[whole]``
    tables in place of the quarter's. Options the geometry has no entry for are refused."""
    g = data.get("geometry")
    g = dict(g) if isinstance(g, dict) else g
    shape = g.get("shape") if isinstance(g, dict) else None
    keys = SHAPES[shape]["keys"] if shape in SHAPES else ()
    what = f"the {shape}" if shape in SHAPES else "a geometry file"
    if refine is not None:
        if isinstance(refine, bool) or not isinstance(refine, int) or refine < 0:
            r.fail("refine", refine, "must be an int >= 0 (cells split 2^refine times per "
                   "direction)")
        if isinstance(g, dict):
            g["refine"] = refine
    if grading is not None:
        if "grading" not in keys:
            r.fail("grading", grading, f"{what} has no geometry.grading; allowed only for "
                   "shape = 'square'")
        g["grading"] = grading
    whole = data.pop("whole", _NOTHING)
    quartered = isinstance(g, dict) and g.get("quarter") is True  # the file's own
    if whole is not _NOTHING:
        r.keys(whole, _WHOLE, "whole")
        if not quartered:
            r.fail("whole", _NOTHING, "only in a file of a symmetric quarter (geometry.quarter "
                   "= true): the tables of the whole shape, used for quarter = false")
    if quarter is not None:
        if not isinstance(quarter, bool):
            r.fail("quarter", quarter, "must be True or False")
        if "quarter" not in keys:
            if quarter:
                r.fail("quarter", quarter, f"{what} has no symmetric quarter (geometry."
                       "quarter); allowed for shape = 'square' or 'square_annulus'")
        elif quarter and not quartered:
            r.fail("quarter", quarter, "the file describes the whole shape (geometry.quarter "
                   "is not true): the conditions on the quarter's cuts are not in it")
        elif not quarter and quartered:
            if whole is _NOTHING:
                r.fail("quarter", quarter, "the file gives the quarter's conditions only; the "
                       "whole shape needs a [whole] table (its boundary, initial, pins and "
                       "outputs)")
            g["quarter"] = False
            data.update(whole)  # each table given replaces the quarter's of that name
    if isinstance(g, dict):
        data["geometry"] = g


def _outputs(r, outputs, dim, timing, end_time) -> dict:
    """The lines, probes and VTK instants of ``[outputs]``."""
    outputs = r.keys(outputs, _OUTPUTS, "outputs")

    def line(v, entry):
        if not (isinstance(v, list) and len(v) == 2):
            r.fail(entry, v, "must be two points [[x0, y0], [x1, y1]]")
        return tuple(r.point(p, entry, dim) for p in v)

    def named(key, read):
        table = outputs.get(key, {})
        if not isinstance(table, dict):
            r.fail(f"outputs.{key}", table, f"must be a table [outputs.{key}] of name = "
                   + ("[[x0, y0], [x1, y1]]" if key == "lines" else "[x, y]"))
        for name in table:
            if not re.fullmatch(r"[A-Za-z0-9_-]+", name):
                r.fail(f"outputs.{key}.{name}", table[name], "the name must be letters, "
                       "digits, _ or - (it names a file)")
        return {name: read(v, f"outputs.{key}.{name}") for name, v in table.items()}

    out = {"line": line(outputs["line"], "outputs.line") if "line" in outputs else None,
           "probe": r.point(outputs["probe"], "outputs.probe", dim)
           if "probe" in outputs else None,
           "lines": named("lines", line),
           "probes": named("probes", lambda v, entry: r.point(v, entry, dim)),
           "vtk_times": None, "slices": _slices(r, outputs.get("slices"), dim)}
    if "vtk_times" in outputs:
        v = outputs["vtk_times"]
        if not (isinstance(v, list) and all(isinstance(c, (int, float)) and not isinstance(
                c, bool) and math.isfinite(c) and c >= 0 for c in v)):
            r.fail("outputs.vtk_times", v, "must be a list of numbers >= 0 [s]")
        times = tuple(sorted(float(c) for c in v))
        if end_time is None:
            check_instants(r.fail, "outputs.vtk_times", times, timing["end_time"])
        out["vtk_times"] = tuple(t for t in times if t <= timing["end_time"])
    return out


def _slices(r, v, dim):
    """The contour planes of a 3D mesh, ((normal, at), ...), or None (the default)."""
    if v is None:
        return None
    allowed = 'a list of planes {normal = "x", "y" or "z", at = X [m]}'
    if dim == 2:
        r.fail("outputs.slices", v, "only for a 3D geometry (a 2D mesh's contours cover "
               "it whole)")
    if not isinstance(v, list) or not v:
        r.fail("outputs.slices", v, f"must be {allowed}")
    out = []
    for i, plane in enumerate(v):
        entry = f"outputs.slices[{i}]"
        r.keys(plane, ("normal", "at"), entry)
        if plane.get("normal") not in _AXES:
            r.fail(f"{entry}.normal", plane.get("normal", _NOTHING), "allowed: x, y, z")
        out.append((plane["normal"], float(r.number(plane, "at", entry, required=True))))
    return tuple(out)


def _points(p) -> list:
    """(entry, points) of every line (its two ends) and probe (one) of the parsed outputs."""
    o = p["outputs"]
    out = [("outputs.line", o["line"])] if o["line"] is not None else []
    out += [("outputs.probe", (o["probe"],))] if o["probe"] is not None else []
    out += [(f"outputs.lines.{n}", ends) for n, ends in o["lines"].items()]
    out += [(f"outputs.probes.{n}", (q,)) for n, q in o["probes"].items()]
    return out


def _assemble(p: dict) -> Case:
    """Build the mesh and everything that needs it: the Case of a parsed file."""
    r, path = p["r"], p["path"]
    physics, material, boundary = p["physics"], p["material"], p["boundary"]
    pins, initial, timing, outline = p["pins"], p["initial"], p["timing"], p["outline"]
    line, probe = p["outputs"]["line"], p["outputs"]["probe"]
    dim, end_time, name = p["dim"], p["end_time"], p["name"]
    try:
        mesh = p["build_mesh"]()
    except ValueError as err:
        if str(err).startswith(f"{path.name}: "):
            raise
        raise ValueError(f"{path.name}: geometry: {' '.join(str(err).split())}") from err
    if dim is None:
        for label, ends in _points(p):
            if len(ends[0]) != mesh.dim:
                r.fail(label, list(ends[0]), f"must have {mesh.dim} coordinates ({mesh.dim}D "
                       "mesh)")
    check_inside(r.fail, mesh, _points(p))
    check_slices(r.fail, mesh, p["outputs"]["slices"], "outputs.slices")
    for label, regex in boundary["regions"] + initial["regions"]:
        try:
            geometry.check_boundaries(mesh, regex)
        except ValueError as err:
            r.fail(label, regex, f"matches no boundary; the mesh has "
                   f"{sorted(set(geometry.boundary_names(mesh)) - {''})}" if "matches" in
                   str(err) else str(err))
    if dim is None:
        dim = mesh.dim
        for i, pin in enumerate(pins if pins != "auto" else []):
            if len(pin.point) != dim:
                r.fail(f"pins[{i}].point", list(pin.point), f"must have {dim} coordinates")
        for label, comp in boundary["components"]:
            if comp >= dim:
                r.fail(label, _AXES[comp], f"the mesh is {dim}D: allowed {', '.join(_AXES[:dim])}")
    init = dict(initial["values"])
    for key, make in initial["expressions"].items():
        init[key] = make()
    seed = None
    if initial["seed"] is not None:
        s = initial["seed"]
        seed = {"boundaries": s["regex"], "thickness": s["thickness"],
                "steepness": s["steepness"],
                "distance": s["distance"]() if s["distance"] else None,
                "outline": outline() if s["outline"] else None}
    output_times, t_R = output_instants(mesh, material, timing["times"], timing["tau"],
                                        timing["reference_length"], timing["end_time"])
    if end_time is not None:
        output_times = tuple(t for t in output_times if t <= timing["end_time"])
    else:
        check_instants(r.fail, "timing.output_tau", output_times, timing["end_time"])
    solver = p["solver"]
    case = build_case(
        mesh=mesh, material=material, physics=physics, end_time=timing["end_time"],
        dt=timing["dt"], temperature=boundary["temperature"],
        convection=boundary["convection"], heat_flux=boundary["heat_flux"],
        displacement=boundary["displacement"], pins=pins, initial=init, seed=seed,
        output_times=output_times, t_R=t_R, name=name, description=p["description"],
        recipe=solver["recipe"], substep=solver["substep"],
        damage_increment=solver["damage_increment"],
        front_increment=solver["front_increment"], line=line, probe=probe,
        lines=p["outputs"]["lines"], probes=p["outputs"]["probes"],
        vtk_times=p["outputs"]["vtk_times"], slices=p["outputs"]["slices"],
        extra={"scene_file": str(path.resolve())},
        where=lambda message: f"{path.name}: {message}")
    if solver["history_energy"] is not None:  # (checked in _solver)
        case.scene = dataclasses.replace(case.scene, history_energy=solver["history_energy"])
    case.scene = _with_linear_solvers(case.scene, solver["linear_solver"], r.fail)
    return case


def _physics(r, value):
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value:
        r.fail("physics", value, f"must be a non-empty list from {list(PHYSICS)}")
    for p in value:
        if p not in PHYSICS:
            close = difflib.get_close_matches(str(p), PHYSICS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            r.fail("physics", value, f"{p!r} unknown{hint}; allowed: {', '.join(PHYSICS)}")
    return tuple(value) if sorted(value) != sorted(PHYSICS) else PHYSICS


def _geometry(r, g):
    """(build() -> mesh, dim or None, known boundary names or None, outline() -> the
    shape's exact outline polygon or None), checked now."""
    if g is _NOTHING:
        r.fail("geometry", _NOTHING, "missing; give [geometry] with shape = ... or file = ...")
    if not isinstance(g, dict) or ("shape" in g) == ("file" in g):
        r.fail("geometry", g, "must give exactly one of shape (one of "
               f"{', '.join(SHAPES)}) or file (.msh, {', '.join(_CAD)})")
    refine = r.number(g, "refine", "geometry", default=0, low=0, integer=True)
    if "shape" in g:
        shape = g["shape"]
        if shape not in SHAPES:
            close = difflib.get_close_matches(str(shape), SHAPES, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            r.fail("geometry.shape", shape, f"unknown shape{hint}; allowed: {', '.join(SHAPES)}")
        spec = SHAPES[shape]
        r.keys(g, (*_GEOMETRY_COMMON, *spec["keys"]), "geometry")
        kw = {}
        for key in spec["keys"]:
            if key not in g:
                continue
            if key in ("quads", "quarter"):
                if not isinstance(g[key], bool):
                    r.fail(f"geometry.{key}", g[key], "must be true or false")
                kw[key] = g[key]
            elif key == "size":
                v = g[key]
                if not (isinstance(v, list) and len(v) == 3 and all(
                        isinstance(c, (int, float)) and not isinstance(c, bool)
                        and math.isfinite(c) and c > 0 for c in v)):
                    r.fail("geometry.size", v, "must be [lx, ly, lz], three lengths > 0 [m]")
                kw[key] = tuple(float(c) for c in v)
            elif key in ("n", "curve_order"):
                kw[key] = r.number(g, key, "geometry", low=1, integer=True)
            elif key == "grading":
                kw[key] = r.number(g, key, "geometry", low=0)
            else:
                kw[key] = r.number(g, key, "geometry", low=0, low_open=True)
        if shape == "square" and ("n" in kw) == ("maxh" in kw):
            r.fail("geometry", {k: g[k] for k in ("n", "maxh") if k in g},
                   "a square needs exactly one of n (cells per side) or maxh")
        if shape in ("square", "square_annulus", "kidney", "kidney_solid") and "side" not in kw:
            r.fail("geometry.side", _NOTHING, f"missing; the {shape} needs its side [m]")
        if shape == "box" and "size" not in kw:
            r.fail("geometry.size", _NOTHING, "missing; the box needs [lx, ly, lz] [m]")

        curve = kw.get("curve_order", 2) if "curve_order" in spec["keys"] else None

        def build():
            return geometry.refine_uniformly(_BUILDERS[shape](**kw), refine, curve)

        outline = None
        if shape == "kidney":  # the analytic outline as a fine polygon
            from .cases import _kidney_outline

            def outline():
                return _kidney_outline(kw["side"])

        names = spec.get("quarter_boundaries", spec["boundaries"]) if kw.get(
            "quarter") else spec["boundaries"]
        return build, spec["dim"], names, outline
    r.keys(g, (*_GEOMETRY_COMMON, *_GEOMETRY_FILE), "geometry")
    f = r.file(g["file"], "geometry.file", (".msh", *_CAD))
    if f.suffix.lower() == ".msh":
        for key in ("maxh", "local_maxh", "curve_order"):
            if key in g:
                r.fail(f"geometry.{key}", g[key], "only for CAD files (a .msh is read as "
                       "meshed)")

        def build():
            return geometry.refine_uniformly(geometry.read_gmsh(f), refine)

        return build, None, None, None
    maxh = r.number(g, "maxh", "geometry", required=True, low=0, low_open=True)
    local = g.get("local_maxh", {})
    if not isinstance(local, dict):
        r.fail("geometry.local_maxh", local, "must be a table {face or edge name = maxh}")
    for key in local:
        r.number(local, key, "geometry.local_maxh", low=0, low_open=True)
    curve = r.number(g, "curve_order", "geometry", default=1, low=1, integer=True)

    def build():
        return geometry.refine_uniformly(_cad_mesh(r, f, maxh, local, curve), refine, curve)

    return build, None, None, None


def _box(size, maxh=None):
    from netgen import occ
    from ngsolve import Mesh

    lx, ly, lz = size
    shape = occ.Box(occ.Pnt(0, 0, 0), occ.Pnt(lx, ly, lz))
    for axis, lo, hi in ((occ.X, "left", "right"), (occ.Y, "front", "back"),
                         (occ.Z, "bottom", "top")):
        shape.faces.Min(axis).name = lo
        shape.faces.Max(axis).name = hi
    shape.solids.name = geometry.MATERIAL
    return Mesh(occ.OCCGeometry(shape).GenerateMesh(maxh=maxh or min(size) / 4))


_BUILDERS = {"square": geometry.square_mesh, "square_annulus": geometry.square_annulus_mesh,
             "kidney": geometry.kidney_mesh, "kidney_solid": geometry.kidney_solid_mesh,
             "cryovial": geometry.cryovial_mesh, "box": _box}


def _cad_mesh(r, path: Path, maxh, local, curve_order):
    """A STEP / IGES / BREP file meshed by Netgen; named faces and edges get their
    ``local_maxh``. 3D if the file has solids, else 2D (planar faces)."""
    from netgen import occ
    from ngsolve import Mesh

    try:
        shape = occ.OCCGeometry(str(path)).shape
    except Exception as err:  # noqa: BLE001 - OCC's reader errors
        r.fail("geometry.file", str(path.name), f"cannot be read by Netgen OCC ({err})")
    if not len(shape.faces):
        r.fail("geometry.file", path.name, "has no faces or solids that Netgen OCC can read")
    names = {f.name for f in shape.faces} | {e.name for e in shape.edges}
    for key, h in local.items():
        hits = [f for f in shape.faces if f.name == key] + [e for e in shape.edges
                                                          if e.name == key]
        if not hits:
            r.fail(f"geometry.local_maxh.{key}", h, f"no face or edge of {path.name} has "
                   f"this name; named: {sorted(n for n in names if n)}")
        for item in hits:
            item.maxh = h
    dim = 3 if len(shape.solids) else 2
    mesh = Mesh(occ.OCCGeometry(shape, dim=dim).GenerateMesh(maxh=maxh))
    if curve_order > 1:
        mesh.Curve(curve_order)
    return mesh


def material_parameters(material: Material | None = None) -> list[str]:
    """The names a ``[material]`` table (and ``overrides``) may set: every field of the
    thermal, freezing, elastic and damage parameters (of ``material``, default the
    representative cases'), sorted."""
    base = representative_cases() if material is None else material
    return sorted({f for g in ("thermal", "freezing", "elastic", "damage")
                   for f in type(getattr(base, g)).__dataclass_fields__})


def _material(r, m, overrides) -> Material:
    if not isinstance(m, dict):
        r.fail("material", m, "must be a table: preset = ..., then parameter = value")
    preset = m.get("preset", "representative_cases")
    if preset not in PRESETS:
        close = difflib.get_close_matches(str(preset), PRESETS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        r.fail("material.preset", preset, f"unknown preset{hint}; allowed: {', '.join(PRESETS)}")
    values = {k: v for k, v in m.items() if k != "preset"}
    values.update(overrides or {})
    base = PRESETS[preset]()
    r.keys(values, material_parameters(base), "material")
    if preset in CASE_MATERIAL or preset == "representative_cases":
        try:  # (representative_cases keeps the table's K = 10^3 mu when mu alone is given)
            return representative_cases(**{**CASE_MATERIAL.get(preset, {}), **values})
        except ValueError as err:
            _material_error(r, values, err)
    try:
        return base.with_values(**values)
    except ValueError as err:
        _material_error(r, values, err)


def _material_error(r, values, err):
    text = " ".join(str(err).split())
    key = next((k for k in values if re.search(rf"\b{re.escape(k)}\b", text)), None)
    if key is None:
        raise ValueError(f"{r.path.name}: material: {text}") from err
    raise ValueError(f"{r.path.name}: material.{key} = {show_value(values[key])}: {text}") from err


def _boundaries(r, b, dim, known):
    if not isinstance(b, dict):
        r.fail("boundary", b, "must be a table of boundaries: [boundary.NAME]")
    out = {"temperature": {}, "convection": {}, "heat_flux": {}, "displacement": [],
           "regions": [], "components": []}
    for regex, entries in b.items():
        entry = f"boundary.{regex}" if re.fullmatch(r"\w+", regex) else f"boundary.{regex!r}"
        r.keys(entries, _BOUNDARY, entry)
        _known_boundary(r, entry, regex, known)
        out["regions"].append((entry, regex))
        thermal = [k for k in ("temperature", "convection", "heat_flux") if k in entries]
        if len(thermal) > 1:
            r.fail(entry, {k: entries[k] for k in thermal}, "a boundary takes one thermal "
                   "condition: temperature, convection or heat_flux")
        if "temperature" in entries:
            out["temperature"][regex] = r.time_function(
                entries["temperature"], f"{entry}.temperature", "temperature")
        if "heat_flux" in entries:
            out["heat_flux"][regex] = r.time_function(
                entries["heat_flux"], f"{entry}.heat_flux", "heat flux")
        if "convection" in entries:
            c = r.keys(entries["convection"], ("h", "T_bath"), f"{entry}.convection")
            h = r.number(c, "h", f"{entry}.convection", required=True, low=0)
            if "T_bath" not in c:
                r.fail(f"{entry}.convection.T_bath", _NOTHING, "missing; the bath "
                       "temperature [K] (a number, table, csv or ramp)")
            bath = r.time_function(c["T_bath"], f"{entry}.convection.T_bath", "temperature")
            out["convection"][regex] = Convection(h=float(h), T_bath=bath)
        if "displacement" in entries:
            axes = _AXES[:dim] if dim else _AXES
            d = r.keys(entries["displacement"], axes, f"{entry}.displacement")
            for axis, value in d.items():
                label = f"{entry}.displacement.{axis}"
                v = r.time_function(value, label, "displacement")
                out["displacement"].append(DisplacementBC(regex, _AXES.index(axis), v))
                out["components"].append((label, _AXES.index(axis)))
    return out


def _known_boundary(r, entry, regex, known):
    """Check a boundary regex against a built-in shape's names (before meshing)."""
    try:
        pattern = re.compile(regex)
    except re.error as err:
        r.fail(entry, regex, f"not a valid boundary name or regex ({err})")
    if known is not None and not any(pattern.fullmatch(n) for n in known):
        close = difflib.get_close_matches(regex, known, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        r.fail(entry, regex, f"unknown boundary{hint}; the shape has {', '.join(known)}")


def _pins(r, pins, dim):
    if pins == "auto":
        return pins
    if not isinstance(pins, list):
        r.fail("pins", pins, "must be \"auto\" or an array of tables [[pins]] point = "
               "[...], components = [...]")
    out = []
    for i, p in enumerate(pins):
        entry = f"pins[{i}]"
        r.keys(p, ("point", "components"), entry)
        if "point" not in p:
            r.fail(f"{entry}.point", _NOTHING, "missing")
        point = r.point(p["point"], f"{entry}.point", dim)
        comps = p.get("components", list(_AXES[:len(point)]))
        axes = _AXES[:len(point)]
        if not (isinstance(comps, list) and comps and all(c in axes for c in comps)):
            r.fail(f"{entry}.components", comps, f"must be a non-empty list from "
                   f"{list(axes)}")
        out.append(Pin(point, tuple(axes.index(c) for c in comps)))
    return out


def _initial(r, ini, known, has_outline):
    r.keys(ini, _INITIAL, "initial")
    out = {"values": {}, "expressions": {}, "seed": None, "regions": []}
    for key in ("T", "phi", "d"):
        if key not in ini:
            continue
        v = ini[key]
        if isinstance(v, str):
            out["expressions"][key] = _expression(v, f"initial.{key}", r)
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            from .physics import field_classes

            lo, hi = next(c.initial_range[key] for c in field_classes()
                          if key in c.initial_range)
            if not lo <= v <= hi:
                r.fail(f"initial.{key}", v, f"must lie in [{lo:g}, {hi:g}]")
            out["values"][key] = float(v)
        else:
            r.fail(f"initial.{key}", v, "must be a number or an expression of x, y, z")
    if "seed" in ini:
        s = r.keys(ini["seed"], _SEED, "initial.seed")
        if "phi" in ini:
            r.fail("initial.seed", s, "give either initial.phi or initial.seed, not both")
        bounds = s.get("boundaries", ".*")
        if isinstance(bounds, list) and bounds and all(isinstance(b, str) for b in bounds):
            regex = "|".join(bounds)
        elif isinstance(bounds, str):
            regex = bounds
        else:
            r.fail("initial.seed.boundaries", bounds, "must be a boundary name, a regex or "
                   "a list of names")
        _known_boundary(r, "initial.seed.boundaries", regex, known)
        out["regions"].append(("initial.seed.boundaries", regex))
        thickness = r.number(s, "thickness", "initial.seed", required=True, low=0,
                             low_open=True)
        steep = r.number(s, "steepness", "initial.seed", low=0, low_open=True)
        dist = s.get("distance")
        if dist is not None and not isinstance(dist, str):
            r.fail("initial.seed.distance", dist, "must be an expression of x, y, z [m]")
        use_outline = s.get("outline", False)
        if not isinstance(use_outline, bool) or use_outline and (not has_outline or dist):
            r.fail("initial.seed.outline", use_outline, "true only for shape = 'kidney' "
                   "(the distance to its exact outline) and without initial.seed.distance")
        out["seed"] = {"regex": regex, "thickness": float(thickness), "outline": use_outline,
                       "steepness": None if steep is None else float(steep),
                       "distance": _expression(dist, "initial.seed.distance", r)
                       if dist else None}
    return out


def _timing(r, t, end_time, dt, material):
    if t is _NOTHING:
        r.fail("timing", _NOTHING, "missing; give [timing] with end_time")
    r.keys(t, _TIMING, "timing")
    if "end_tau" in t:  # in units of t_R = C_v L^2 / K_R: it follows the material
        if "end_time" in t:
            r.fail("timing", {"end_time": t["end_time"], "end_tau": t["end_tau"]},
                   "give end_time [s] or end_tau (in units of the reference time), not both")
        tau = r.number(t, "end_tau", "timing", low=0, low_open=True)
        if "reference_length" not in t:
            r.fail("timing.end_tau", tau, "needs timing.reference_length (t_R = C_v L^2 / K_R)")
        length = r.number(t, "reference_length", "timing", low=0, low_open=True)
        end = tau * material.thermal.reference_time(length)
    else:
        end = r.number(t, "end_time", "timing", required=True, low=0, low_open=True)
    end = float(end if end_time is None else end_time)
    step = r.number(t, "dt", "timing", default=min(0.25, end), low=0, low_open=True)
    step = float(step if dt is None else dt)
    if dt is None and (end_time is not None or "end_tau" in t):
        step = min(step, end)  # a shorter run (or one of the material's length): its steps
    if step > end:
        r.fail("timing.dt", step, f"must not exceed end_time = {end:g}")
    if "output_times" in t and "output_tau" in t:
        r.fail("timing", {"output_times": t["output_times"]}, "give output_times [s] or "
               "output_tau (in units of the reference time), not both")
    times = tau = None
    for key in ("output_times", "output_tau"):
        if key in t:
            v = t[key]
            if not (isinstance(v, list) and all(isinstance(c, (int, float)) and not
                                                isinstance(c, bool) and math.isfinite(c)
                                                and c >= 0 for c in v)):
                r.fail(f"timing.{key}", v, "must be a list of numbers >= 0")
            if key == "output_times":
                times = tuple(float(c) for c in v)
            else:
                tau = tuple(float(c) for c in v)
    if times is None and tau is None:
        times = (0.0, end)
    elif times is not None and end_time is None:
        check_instants(r.fail, "timing.output_times", times, end)
    length = r.number(t, "reference_length", "timing", low=0, low_open=True)
    return {"end_time": end, "dt": step, "times": times, "tau": tau,
            "reference_length": length}


def _linear_solver(r, table):
    """``solver.linear_solver``: field -> a value of ``NewtonOptions.linear_solver`` for the
    block that solves the field (``"direct"``, ``"direct-gmres"``, ``"gmres-jacobi"``,
    ``"cg-jacobi"``, ``"gmres-bddc"``, ``"cg-bddc"``)."""
    from .solvers.newton import LINEAR_SOLVERS

    r.keys(table, PHYSICS, "solver.linear_solver")
    for f, choice in table.items():
        if choice not in LINEAR_SOLVERS:
            r.fail(f"solver.linear_solver.{f}", choice,
                   f"allowed: {', '.join(LINEAR_SOLVERS)}")
        if choice in ("cg-jacobi", "cg-bddc") and f not in ("mechanics", "damage"):
            r.fail(f"solver.linear_solver.{f}", choice, f"{choice} needs a symmetric "
                   "tangent (mechanics, damage); use gmres-jacobi or direct")
    return dict(table)


def _with_linear_solvers(scene, table, fail):
    """``scene`` with ``NewtonOptions.linear_solver`` per block from ``solver.linear_solver``
    (in ``Scene.newton_by_field``, on top of the block's options so far)."""
    if not table:
        return scene
    by_field = dict(scene.newton_by_field)
    for group in scene.resolved_groups():
        named = {f: table[f] for f in group if f in table}
        if len(set(named.values())) > 1:
            fail("solver.linear_solver", table, f"fields {list(named)} are solved in one "
                 "block: give them one solver")
        if named:
            options = dataclasses.replace(scene.newton_options(group),
                                          linear_solver=next(iter(named.values())))
            by_field.update({f: options for f in group if f in by_field or f in named})
    for f in table:
        if f not in scene.physics:
            fail(f"solver.linear_solver.{f}", table[f], "not an active field (physics)")
    return dataclasses.replace(scene, newton_by_field=by_field)


def _solver(r, s):
    r.keys(s, _SOLVER, "solver")
    recipe = s.get("recipe", "cases")
    if recipe not in RECIPES:
        r.fail("solver.recipe", recipe, f"allowed: {', '.join(RECIPES)}")
    history = s.get("history_energy")
    if history is not None and history not in HISTORY_ENERGIES:
        r.fail("solver.history_energy", history, f"allowed: {', '.join(HISTORY_ENERGIES)}")
    return {"recipe": recipe, "history_energy": history,
            "linear_solver": _linear_solver(r, s.get("linear_solver", {})),
            "substep": r.number(s, "substep", "solver", low=0, low_open=True),
            "damage_increment": r.number(s, "damage_increment", "solver", low=0,
                                         low_open=True, high=1),
            "front_increment": r.number(s, "front_increment", "solver", low=0,
                                        low_open=True, high=1)}
