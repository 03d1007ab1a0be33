"""A user's own freezing scene from Python objects, with the cases' solver recipe.

:func:`freezing_scene` turns a mesh with named boundaries, a material, the boundary
conditions of the heat equation and of mechanics per boundary, a frozen seed layer and the
timing into a :class:`~ngcryo.cases.Case` (``case.scene`` is the
:class:`~ngcryo.scene.Scene`; :func:`ngcryo.case_runner.run_case` runs it with all the
outputs of ``ngcryo run``). Scene files are read into the same construction
(:func:`ngcryo.scene_file.load_scene` calls :func:`build_case`), so a file and the
equivalent call give the same scene.

The model is that of Saeedi, Devireddy & Kothari (2026): the seed layer is eq. (ic_c) of
§5 (:func:`ngcryo.seed.seed_layer`); convection to a bath, q . n = h (T - T_bath(t)), is a
Robin condition of the heat equation (docs/modelling-choices.md). ``recipe="cases"`` takes the step control and solver options
of the representative cases (:data:`ngcryo.cases.DEFAULTS`: multirate (T, phi) substeps,
damage-driven steps, the cases' Newton and staggered options), so a user's scene runs as
fast as a case.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from . import geometry
from .cases import DEFAULTS, Case
from .parameters import Material, representative_cases
from .scene import PHYSICS, Pin, Scene, _finite, _is_cf, _is_list

if TYPE_CHECKING:
    from ngsolve import Mesh

__all__ = ["DEFAULT_DT", "RECIPES", "SEED_KEYS", "auto_pins", "build_case",
           "freezing_scene"]

#: the largest step [s] when none is given (at most the end time)
DEFAULT_DT = 0.25
#: solver recipes: the representative cases' (:data:`ngcryo.cases.DEFAULTS`) or the plain
#: defaults of :class:`~ngcryo.scene.Scene`
RECIPES = ("cases", "default")
#: keys of a seed layer (``seed=``, a scene file's ``[initial.seed]``)
SEED_KEYS = ("boundaries", "thickness", "steepness", "distance", "outline")
_AXES = ("x", "y", "z")
_NAME = "freezing_scene"


def show_value(value) -> str:
    """``repr(value)``, cut to 80 characters (for one-line messages)."""
    s = repr(value)
    return s if len(s) <= 80 else s[:77] + "..."


def _fail(argument: str, value, allowed: str):
    raise ValueError(f"{_NAME}: {argument} = {show_value(value)}: {allowed}")


def freezing_scene(mesh: Mesh, *, end_time: float, material: Material | None = None,
                   physics: tuple | list = PHYSICS, temperature: dict | None = None,
                   convection: dict | None = None, heat_flux: dict | None = None,
                   displacement: tuple | list = (), pins: str | tuple | list = "auto",
                   initial: dict | None = None, seed: dict | None = None,
                   dt: float | None = None, output_times: tuple | list | None = None,
                   output_tau: tuple | list | None = None,
                   reference_length: float | None = None, name: str = "scene",
                   description: str = "", recipe: str = "cases",
                   substep: float | None = None, damage_increment: float | None = None,
                   front_increment: float | None = None,
                   line: tuple | None = None, probe: tuple | None = None,
                   lines: dict | None = None, probes: dict | None = None,
                   vtk_times: tuple | list | None = None,
                   slices: tuple | list | None = None) -> Case:
    """A freezing scene of your own sample, as a :class:`~ngcryo.cases.Case`.

    Args:
        mesh: a 2D or 3D ``ngsolve.Mesh`` with named boundaries (e.g. from
            :func:`ngcryo.geometry.read_gmsh` or a Netgen OCC geometry).
        end_time: the run's end [s].
        material: a :class:`~ngcryo.parameters.Material`; default the Table of the
            representative cases (:func:`ngcryo.representative_cases`).
        physics: the active fields, a subset of ``ngcryo.PHYSICS`` (default all four).
        temperature: boundary regex -> value [K] (a number, a CoefficientFunction of the
            place, ``f(t)`` or a :class:`~ngcryo.cases.PiecewiseLinear` table).
        heat_flux: boundary regex -> value [W/m^2], the same forms.
        convection: boundary regex -> :class:`~ngcryo.scene.Convection`,
            q . n = h (T - T_bath(t)).
        displacement: a list of :class:`~ngcryo.scene.DisplacementBC`.
        pins: ``"auto"`` (default): with mechanics and no displacement, the statically
            determinate support of :func:`auto_pins`, else none; or a list of
            :class:`~ngcryo.scene.Pin`.
        initial: initial ``T``, ``phi``, ``d`` (numbers or CoefficientFunctions); default
            T = T_m, phi = 1, d = 0.
        seed: a frozen seed layer (eq. ic_c), a dict: ``boundaries`` (a name, regex or list
            of names; default every boundary), ``thickness`` delta [m] (required),
            ``steepness`` gamma [1/m] (default 1.6 / thickness), ``distance`` (a
            CoefficientFunction of the distance to the boundary [m], instead of the exact
            distance to the mesh's facets) or ``outline`` (a finer boundary, see
            :func:`ngcryo.seed.boundary_distance`). Excludes ``initial["phi"]``.
        dt: the largest step [s]; default min(0.25, end_time).
        output_times: instants [s] of profiles, contour panels and VTK files; or
            ``output_tau``: the same in units of t_R = C_v L^2 / K_R, L the
            ``reference_length`` or else the mesh's largest extent. Default: start and end.
        name: the run's name.
        description: a line for its summary.
        recipe: ``"cases"`` (default): the representative cases' step control and solvers;
            ``"default"``: the plain defaults of :class:`~ngcryo.scene.Scene`.
        substep: the cases' largest (T, phi) substep [s] (``recipe="cases"`` only;
            default ``ngcryo.cases.DEFAULTS.substep``, 0.04 s, at most ``dt``).
        damage_increment: the wanted largest change of d per mechanics/damage step, in
            (0, 1] (the same; default ``DEFAULTS.damage_increment``, 0.005).
        front_increment: the wanted largest change of phi per mechanics/damage step, in
            (0, 1] (the same; default ``DEFAULTS.front_increment``, 0.2): it controls the
            time error of the damage (docs/accuracy.md, "Time convergence"). Without
            damage among the physics there is no such step control to set.
        line: the profile line (two points; default along X_1 through the middle of the
            bounding box).
        lines: named further lines, name -> (p0, p1).
        probe: a probe point.
        probes: named further probes, name -> point.
        vtk_times: VTK instants [s] besides the final state; default the output instants.
        slices: the contour planes of a 3D mesh, ((normal, at), ...), normal "x", "y" or
            "z"; default the bounding box's mid-planes.

    Returns:
        A Case whose ``scene`` is validated (``Scene.validate``): the step control lands on
        the output and VTK instants and on every row time (kink) of the tables.

    Raises:
        ValueError: one line ``freezing_scene: <argument> = <value>: <what is allowed>``,
            before anything is assembled.
    """
    if mesh is None or not all(hasattr(mesh, a) for a in ("ne", "dim", "GetBoundaries")):
        _fail("mesh", mesh, "must be an ngsolve.Mesh with named boundaries")
    if mesh.dim not in (2, 3):
        _fail("mesh.dim", mesh.dim, "must be 2 or 3")
    if material is None:
        material = representative_cases()
    elif not isinstance(material, Material):
        _fail("material", material, "must be a ngcryo Material (e.g. "
              "ngcryo.representative_cases(G_c=1.0))")
    if not _finite(end_time) or end_time <= 0:
        _fail("end_time", end_time, "must be a finite number of seconds > 0")
    end_time = float(end_time)
    if dt is None:
        dt = min(DEFAULT_DT, end_time)
    elif not (_finite(dt) and 0 < dt <= end_time):
        _fail("dt", dt, f"must be a number of seconds in (0, end_time = {end_time:g}]")
    if recipe not in RECIPES:
        _fail("recipe", recipe, f"allowed: {', '.join(map(repr, RECIPES))}")
    for label, value, top, what in (
            ("substep", substep, dt, "dt"),
            ("damage_increment", damage_increment, 1.0, "a change of d"),
            ("front_increment", front_increment, 1.0, "a change of phi")):
        if value is None:
            continue
        if recipe != "cases":
            _fail(label, value, "only with recipe = 'cases'")
        if not (_finite(value) and 0 < value <= top):
            _fail(label, value, f"must be a number in (0, {top:g}] ({what})")
    for label, value in (("temperature", temperature), ("convection", convection),
                         ("heat_flux", heat_flux), ("initial", initial),
                         ("lines", lines), ("probes", probes)):
        if value is not None and not isinstance(value, dict):
            _fail(label, value, "must be a dict" + (
                " {name: ...}" if label in ("lines", "probes") else
                " {symbol: value}" if label == "initial" else " {boundary regex: value}"))
    if not (pins == "auto" or _is_list(pins)):
        _fail("pins", pins, "must be 'auto' or a list of ngcryo.Pin")
    if not isinstance(name, str) or not name:
        _fail("name", name, "must be a non-empty string")
    if not isinstance(description, str):
        _fail("description", description, "must be a string")
    physics = tuple(physics) if _is_list(physics) else physics
    initial = dict(initial or {})
    seed = _seed(mesh, seed, initial, physics)
    times = _instants("output_times", output_times, end_time)
    tau = _instants("output_tau", output_tau, None)
    if times is not None and tau is not None:
        _fail("output_tau", list(tau), "give output_times [s] or output_tau, not both")
    if reference_length is not None and not (_finite(reference_length)
                                             and reference_length > 0):
        _fail("reference_length", reference_length, "must be a length > 0 [m]")
    times, t_R = output_instants(mesh, material, times, tau, reference_length, end_time)
    if tau is not None and max(times, default=0.0) > end_time * (1 + 1e-12):
        _fail("output_tau", list(tau), f"must lie in [0, end_time / t_R = "
              f"{end_time / t_R:g}] (t_R = {t_R:g} s)")
    vtk = _instants("vtk_times", vtk_times, end_time)
    outputs = _outputs(line, probe, lines or {}, probes or {}, mesh.dim)
    check_inside(_fail, mesh, outputs["points"])
    slices = None if slices is None else tuple(_slice(i, s) for i, s in enumerate(slices))
    check_slices(_fail, mesh, slices)
    return build_case(
        mesh=mesh, material=material, physics=physics, end_time=end_time, dt=float(dt),
        temperature=temperature, convection=convection, heat_flux=heat_flux,
        displacement=displacement, pins=pins, initial=initial, seed=seed,
        output_times=times, t_R=t_R, name=name, description=description, recipe=recipe,
        substep=substep, damage_increment=damage_increment,
        front_increment=front_increment, line=outputs["line"], probe=outputs["probe"], lines=outputs["lines"],
        probes=outputs["probes"],
        vtk_times=None if vtk is None else tuple(sorted(vtk)), slices=slices,
        where=lambda message: f"{_NAME}: {message.removeprefix('Scene.')}")


def _seed(mesh, seed, initial, physics) -> dict | None:
    """The checked seed layer: {"boundaries": regex, "thickness", "steepness",
    "distance", "outline"}."""
    if seed is None:
        return None
    if not isinstance(seed, dict):
        _fail("seed", seed, f"must be a dict with keys from {list(SEED_KEYS)}, e.g. "
              "{'boundaries': ['wall', 'bottom'], 'thickness': 2e-4}")
    for key in seed:
        if key not in SEED_KEYS:
            close = difflib.get_close_matches(str(key), SEED_KEYS, n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            _fail(f"seed[{key!r}]", seed[key], f"unknown key{hint}; allowed: "
                  f"{', '.join(SEED_KEYS)}")
    if "freezing" not in physics:
        _fail("seed", seed, f"needs 'freezing' in physics = {list(physics)}")
    if "phi" in initial:
        _fail("seed", seed, "give either initial['phi'] or seed, not both")
    bounds = seed.get("boundaries", ".*")
    if _is_list(bounds) and bounds and all(isinstance(b, str) for b in bounds):
        regex = "|".join(bounds)
    elif isinstance(bounds, str) and bounds:
        regex = bounds
    else:
        _fail("seed['boundaries']", bounds, "must be a boundary name, a regex or a list of "
              "names")
    try:
        geometry.check_boundaries(mesh, regex)
    except ValueError:
        _fail("seed['boundaries']", bounds, "matches no boundary; the mesh has "
              f"{sorted(set(geometry.boundary_names(mesh)) - {''})}")
    if "thickness" not in seed:
        _fail("seed", seed, "needs 'thickness', the layer's delta [m]")
    out = {"boundaries": regex}
    for key, unit in (("thickness", "m"), ("steepness", "1/m")):
        v = seed.get(key)
        if v is None and key == "steepness":
            out[key] = None
            continue
        if not (_finite(v) and v > 0):
            _fail(f"seed[{key!r}]", v, f"must be a finite number > 0 [{unit}]")
        out[key] = float(v)
    distance, outline = seed.get("distance"), seed.get("outline")
    if distance is not None and not _is_cf(distance):
        _fail("seed['distance']", distance, "must be a CoefficientFunction of the distance "
              "to the boundary [m]")
    if distance is not None and outline is not None:
        _fail("seed['outline']", "...", "give seed['distance'] or seed['outline'], not both")
    out["distance"], out["outline"] = distance, outline
    return out


def _instants(label, values, end):
    """A tuple of numbers >= 0 (at most ``end`` when given), or None."""
    if values is None:
        return None
    if not (_is_list(values) and all(_finite(t) and t >= 0 for t in values)):
        _fail(label, values, "must be a list of numbers >= 0" + (" [s]" if end else ""))
    out = tuple(float(t) for t in values)
    if end is not None:
        check_instants(_fail, label, out, end)
    return out


def check_instants(fail, label, times, end) -> None:
    for t in times:
        if not 0 <= t <= end * (1 + 1e-12):
            fail(label, list(times), f"must lie in [0, end_time = {end:g}]")


def output_instants(mesh, material, times, tau, reference_length, end_time):
    """(output instants [s], t_R): ``times``, or ``tau`` in units of t_R = C_v L^2 / K_R
    (L the ``reference_length`` or else the mesh's largest extent), or (0, end_time)."""
    t_R = material.thermal.reference_time(reference_length or _extent(mesh))
    if times is None:
        times = (0.0, end_time) if tau is None else tuple(t * t_R for t in tau)
    return tuple(times), t_R


def _outputs(line, probe, lines, probes, dim) -> dict:
    """The checked line, probe, named lines and probes (tuples of float coordinates), and
    ``points``: (argument, points) of every line (its two ends) and probe."""
    def point(p, label):
        ok = _is_list(p) and len(p) == dim and all(_finite(c) for c in p)
        if not ok:
            _fail(label, p, f"must be a point of {dim} finite coordinates [m] ({dim}D mesh)")
        return tuple(float(c) for c in p)

    def ends(v, label):
        if not (_is_list(v) and len(v) == 2):
            _fail(label, v, "must be two points (p0, p1)")
        return tuple(point(p, label) for p in v)

    def named(label, table, read):
        for key, v in table.items():
            if not (isinstance(key, str) and re.fullmatch(r"[A-Za-z0-9_-]+", key)):
                _fail(f"{label}[{key!r}]", v, "the name must be letters, digits, _ or - "
                      "(it names a file)")
        return {key: read(v, f"{label}[{key!r}]") for key, v in table.items()}

    out = {"line": None if line is None else ends(line, "line"),
           "probe": None if probe is None else point(probe, "probe"),
           "lines": named("lines", lines, ends), "probes": named("probes", probes, point)}
    out["points"] = ([("line", out["line"])] if line is not None else []) + (
        [("probe", (out["probe"],))] if probe is not None else []) + [
        (f"lines[{k!r}]", v) for k, v in out["lines"].items()] + [
        (f"probes[{k!r}]", (v,)) for k, v in out["probes"].items()]
    return out


def _slice(i, plane):
    if not (_is_list(plane) and len(plane) == 2 and plane[0] in _AXES and _finite(plane[1])):
        _fail(f"slices[{i}]", plane, "must be a plane (normal, at): normal 'x', 'y' or 'z', "
              "at a coordinate [m]")
    return plane[0], float(plane[1])


def check_inside(fail, mesh, points) -> None:
    """Every probe lies in the mesh (``mesh(x, y[, z])`` finds its element), every line
    passes through it (it may leave it, e.g. across a hole: NaN there); ``fail(label,
    value, allowed)`` raises for the first that does not."""
    for label, ends in points:
        a = np.linspace(0.0, 1.0, 401 if len(ends) == 2 else 1)
        p0, p1 = np.array(ends[0]), np.array(ends[-1])
        pts = p0[None, :] + a[:, None] * (p1 - p0)[None, :]
        mp = mesh(*(np.ascontiguousarray(pts[:, k]) for k in range(pts.shape[1])))
        if not np.any(np.asarray(mp["nr"]) >= 0):
            box = np.array([v.point for v in mesh.vertices])[:, :mesh.dim]
            box = " x ".join(f"[{lo:g}, {hi:g}]" for lo, hi in zip(box.min(axis=0),
                                                                    box.max(axis=0)))
            shown = [list(q) for q in ends] if len(ends) == 2 else list(ends[0])
            fail(label, shown, f"{'lies' if len(ends) == 1 else 'runs'} outside the mesh "
                 f"(its bounding box is {box} m)")


def check_slices(fail, mesh, slices, label="slices") -> None:
    """Every contour plane ``(normal, at)`` cuts the bounding box of a 3D mesh."""
    if slices is None:
        return
    if mesh.dim != 3:
        fail(label, [{"normal": a, "at": b} for a, b in slices], "only for a 3D mesh (a 2D "
             "mesh's contours cover it whole)")
    pts = np.array([v.point for v in mesh.vertices])
    for i, (normal, at) in enumerate(slices):
        k = _AXES.index(normal)
        lo, hi = float(pts[:, k].min()), float(pts[:, k].max())
        if not lo <= at <= hi:
            fail(f"{label}[{i}].at", at, f"outside the mesh: its {normal} lies in "
                 f"[{lo:g}, {hi:g}] m")


def auto_pins(mesh) -> list[Pin]:
    """Pins that remove the rigid motion of a free body and nothing else (a statically
    determinate support): the vertex nearest to the vertices' centroid fully; the vertex
    farthest from it in X_1 in X_2 (and X_3); in 3D the vertex farthest from it in X_2 in
    X_3."""
    dim = mesh.dim
    pts = np.array([v.point for v in mesh.vertices])[:, :dim]
    p0 = pts[np.argmin(np.linalg.norm(pts - pts.mean(axis=0), axis=1))]
    p1 = pts[np.argmax(np.abs(pts[:, 0] - p0[0]))]
    pins = [Pin(tuple(map(float, p0)), tuple(range(dim))),
            Pin(tuple(map(float, p1)), tuple(range(1, dim)))]
    if dim == 3:
        p2 = pts[np.argmax(np.abs(pts[:, 1] - p0[1]))]
        pins.append(Pin(tuple(map(float, p2)), (2,)))
    return pins


def recipe_keywords(recipe, physics, dt, substep=None, damage_increment=None,
                    front_increment=None) -> dict:
    """Scene keywords of the solver recipe: the representative cases'
    (:data:`ngcryo.cases.DEFAULTS`, multirate (T, phi) substeps where mechanics or damage
    follow; ``substep``, ``damage_increment`` and ``front_increment`` replace its values,
    None keeps them) or, for ``"default"``, none (the Scene defaults)."""
    if recipe == "default":
        return {}
    d = replace(DEFAULTS, **{key: float(value) for key, value in (
        ("substep", substep), ("damage_increment", damage_increment),
        ("front_increment", front_increment)) if value is not None})
    kw = {"groups": d.groups, "newton": d.newton, "staggered": d.staggered}
    if "mechanics" in physics:
        kw["newton_by_field"] = {"mechanics": d.mechanics_newton}
    groups = [[f for f in g if f in physics] for g in d.groups]
    groups = [g for g in groups if g]
    multirate = len(groups) >= 2 and not {"mechanics", "damage"} & set(groups[0])
    if multirate:
        kw["substep"] = min(d.substep, dt)
    ts = d.time_step()
    if not multirate:
        ts = replace(ts, substep_tolerance={}, sample_history=False)
    if "damage" not in physics:
        ts = replace(ts, target_change={}, first_step_fraction=1.0)
    kw["time_step"] = ts
    return kw


def _extent(mesh) -> float:
    pts = np.array([v.point for v in mesh.vertices])
    return float(np.max(pts.max(axis=0) - pts.min(axis=0)))


def _default_line(mesh):
    """Along X_1 through the middle of the bounding box, 0.1 % inside its ends."""
    pts = np.array([v.point for v in mesh.vertices])[:, :mesh.dim]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid = (lo + hi) / 2
    a, b = mid.copy(), mid.copy()
    a[0], b[0] = lo[0] + 1e-3 * (hi[0] - lo[0]), hi[0] - 1e-3 * (hi[0] - lo[0])
    return tuple(float(c) for c in a), tuple(float(c) for c in b)


def _with_kinks(times, values, end, vtk_times=()) -> tuple:
    """The output instants, the VTK instants and the kinks (``f.kinks``: the row times of
    a table, the ends of a ramp) of the boundary ``values`` inside (0, end): the step
    control lands on all of them (``Scene.output_times``), profiles and contours are
    written at the output instants only (``Case.instants``)."""
    out = list(times)
    for t in [*vtk_times, *(t for f in values for t in getattr(f, "kinks", ()))]:
        if 0 < t < end and not any(abs(t - s) <= 1e-9 * max(abs(s), t) for s in out):
            out.append(t)
    return tuple(sorted(out))


def build_case(*, mesh, material, physics, end_time, dt, temperature, convection, heat_flux,
               displacement, pins, initial, seed, output_times, t_R, name, description,
               recipe, substep, damage_increment, line, probe, lines, probes, vtk_times,
               slices, front_increment=None, extra: dict | None = None,
               where=lambda message: message) -> Case:
    """The Case of checked arguments (:func:`freezing_scene`, a scene file's entries):
    automatic pins, the seed layer, T = T_m by default, the landing times, the solver
    recipe, the validated Scene (a ``ValueError`` of ``Scene.validate`` re-raised with
    ``where(message)``), the default line."""
    temperature, convection = dict(temperature or {}), dict(convection or {})
    heat_flux, displacement = dict(heat_flux or {}), tuple(displacement)
    if pins == "auto":
        pins = auto_pins(mesh) if "mechanics" in physics and not displacement else []
    init = dict(initial)
    if seed is not None:
        from .seed import SEED_STEEPNESS_THICKNESS, seed_layer, seed_phi

        if seed["distance"] is not None:
            steep = seed["steepness"] or SEED_STEEPNESS_THICKNESS / seed["thickness"]
            init["phi"] = seed_phi(seed["distance"], seed["thickness"], steep)
        else:
            init["phi"] = seed_layer(mesh, seed["boundaries"], seed["thickness"],
                                     seed["steepness"], outline=seed["outline"])
    if "T" not in init and "thermal" in physics:
        init["T"] = material.thermal.T_m
    values = [*temperature.values(), *heat_flux.values(),
              *(getattr(c, "T_bath", None) for c in convection.values()),
              *(getattr(bc, "value", None) for bc in displacement)]
    landing = _with_kinks(output_times, values, end_time, vtk_times or ())
    scene = Scene(mesh=mesh, material=material, physics=physics, end_time=end_time, dt=dt,
                  temperature=temperature, convection=convection, heat_flux=heat_flux,
                  displacement=displacement, pins=tuple(pins), initial=init,
                  output_times=landing, name=name,
                  **recipe_keywords(recipe, physics if _is_list(physics) else (), dt,
                                    substep, damage_increment, front_increment))
    try:
        scene.validate()
    except ValueError as err:
        raise ValueError(where(" ".join(str(err).split()))) from err
    extra = {**(extra or {}), "lines": dict(lines or {}), "probes": dict(probes or {}),
             "vtk_times": vtk_times, "slices": slices}
    if seed is not None and seed["distance"] is None:  # vertex values of this mesh: rebuilt
        extra["seed"] = {k: seed[k] for k in ("boundaries", "thickness", "steepness",
                                              "outline")}  # on a distributed one

    return Case(name, scene, line if line is not None else _default_line(mesh),
                tuple(output_times), t_R, probe=probe, description=description,
                extra=extra)
