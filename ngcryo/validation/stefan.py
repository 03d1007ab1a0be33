"""Stefan planar freezing front (paper §4.3) against the one-phase Neumann solution.

Setup (Table "Parameters for Solidification Validation Problem"): L_R = 5 mm, the sample at
T_m, the left edge held at 0.99 T_m, natural conditions elsewhere, thermal and freezing
fields only (no mechanics, no damage are built). Two readings of the table:

* C_v = 1.71e6 is a volumetric heat capacity, J/(m^3 K) (the table prints J/(kg K); only
  the volumetric reading gives the paper's t_R = C_v L_R^2/K_R = 85.5 s).
* the initial frozen layer "phi(X_1 in [0.04, L_R]) = 1" is read as 0.04 **mm** (the table
  gives L_R in mm and the grid spacing as 0.0125 mm): phi = 0 for X_1 < 0.04 mm, a smooth
  tanh step of the mesh's own width joining it to phi = 1. (0.04 L_R = 0.2 mm would put the
  front ahead of the sharp-interface solution by ~0.04 L_R at all times; the paper's figure
  shows the simulation approaching the Neumann curve from below as M grows.)

The front is planar, so by symmetry the square may be replaced by a strip of the same
length with the same (natural) top and bottom conditions; ``stefan_scene(strip=True)``
does so, ``strip=False`` meshes the full square as the paper did. ``dim=3`` runs the same
problem on a bar of one hexahedral cell per section, each cell split into six tetrahedra
(``MakeStructured3DMesh``): the planar front of the paper's 1D problem in 3D.

Truth: one-phase Neumann solution s(t) = 2 lambda sqrt(alpha t), alpha = K_R / C_v,
lambda exp(lambda^2) erf(lambda) = St / sqrt(pi), St = C_v (T_m - T_left) / L, i.e.
s / L_R = 2 lambda sqrt(tau), tau = t / t_R.
"""

from __future__ import annotations

import math

import numpy as np
from ngsolve import CoefficientFunction, exp, x
from ngsolve.meshes import MakeStructured2DMesh, MakeStructured3DMesh
from scipy.optimize import brentq
from scipy.special import erf

from ..parameters import Material, solidification_validation
from ..scene import Scene
from ..pipeline import Callback, RunLoop
from ..simulation import Simulation

__all__ = ["L_R", "INITIAL_FROZEN", "neumann_lambda", "neumann_front", "stefan_scene",
           "front_position", "run_stefan"]

L_R = 5e-3  #: sample size [m]
INITIAL_FROZEN = 0.04e-3  #: initial frozen layer [m] (table's "0.04", read as mm)
T_LEFT_RATIO = 0.99  #: T(left) / T_m


def neumann_lambda(stefan_number: float) -> float:
    """Root of lambda exp(lambda^2) erf(lambda) = St / sqrt(pi)."""
    if not stefan_number > 0:
        raise ValueError(f"stefan_number = {stefan_number!r}: must be > 0")
    f = lambda lam: lam * math.exp(lam**2) * erf(lam) - stefan_number / math.sqrt(math.pi)
    return brentq(f, 1e-12, 5.0, xtol=1e-15)


def neumann_front(t, material: Material, T_left: float):
    """Sharp-interface front position s(t) [m] of the one-phase Stefan problem."""
    th = material.thermal
    St = th.C_v * (th.T_m - T_left) / th.L
    lam = neumann_lambda(St)
    return 2.0 * lam * np.sqrt(th.K_R / th.C_v * np.asarray(t, dtype=float))


def stefan_scene(M: float = 1e-6, n: int = 400, dt: float = 0.1, end_time: float | None = None,
                 strip: bool = True, output_times=(), dim: int = 2) -> Scene:
    """The §4.3 scene on an n x n (or n x 1 strip) structured quadrilateral mesh, or with
    ``dim=3`` on an n x 1 x 1 bar of hexahedra split into 6 n tetrahedra (a strip only).

    ``n = 400`` is the paper's spacing (12.5 um); ``end_time`` defaults to t_R (tau = 1).
    The cold face X_1 = 0 is ``left`` in 2D and ``back`` in 3D (the meshers' names).
    """
    if dim not in (2, 3):
        raise ValueError(f"stefan_scene: dim = {dim!r}: allowed 2, 3")
    if dim == 3 and not strip:
        raise ValueError("stefan_scene: dim = 3 needs strip = True (a bar of one cell per "
                         "section; the planar front does not need more)")
    material = solidification_validation(M)
    th = material.thermal
    ny = 1 if strip else n
    height = L_R / n if strip else L_R
    if dim == 2:
        mesh = MakeStructured2DMesh(quads=True, nx=n, ny=ny,
                                    mapping=lambda a, b: (L_R * a, height * b))
        cold = "left"
    else:
        mesh = MakeStructured3DMesh(hexes=False, nx=n, ny=1, nz=1,
                                    mapping=lambda a, b, c: (L_R * a, height * b, height * c))
        cold = "back"
    h = L_R / n
    # phi = 0 up to the frozen layer, a tanh step of width ~ h to phi = 1 beyond it
    z = (x - INITIAL_FROZEN) / h
    phi0 = 1.0 / (1.0 + exp(-4.0 * z))
    t_R = th.reference_time(L_R)
    return Scene(mesh=mesh, material=material, physics=("thermal", "freezing"),
                 end_time=end_time or t_R, dt=dt,
                 temperature={cold: T_LEFT_RATIO * th.T_m},
                 initial={"T": th.T_m, "phi": CoefficientFunction(phi0)},
                 output_times=tuple(output_times), groups=[["thermal", "freezing"]],
                 name=f"stefan_M{M:g}" + ("" if dim == 2 else "_3d"))


def front_position(sim: Simulation, y: float | None = None, samples: int = 4001) -> float:
    """X_1 where phi = 0.5 along the line X_2 = y (default: the middle), in 3D at the middle
    of X_3 (linear interpolation between samples)."""
    phi = sim.store.gf["phi"]
    pts = np.array([v.point for v in sim.mesh.vertices])
    y = 0.5 * (pts[:, 1].min() + pts[:, 1].max()) if y is None else y
    xs = np.linspace(pts[:, 0].min(), pts[:, 0].max(), samples)
    line = [xs, np.full_like(xs, y)]
    if sim.mesh.dim == 3:
        line.append(np.full_like(xs, 0.5 * (pts[:, 2].min() + pts[:, 2].max())))
    vals = phi(sim.mesh(*line)).ravel()
    above = np.nonzero(vals >= 0.5)[0]
    if above.size == 0:
        return float(xs[-1])
    i = above[0]
    if i == 0:
        return float(xs[0])
    return float(xs[i - 1] + (0.5 - vals[i - 1]) * (xs[i] - xs[i - 1]) / (vals[i] - vals[i - 1]))


def run_stefan(M: float = 1e-6, n: int = 400, dt: float = 0.1, taus=(0.25, 0.5, 0.75, 1.0),
               strip: bool = True, dim: int = 2) -> dict:
    """Run the scene (``dim`` 2 or 3, see :func:`stefan_scene`); return tau, simulated and
    Neumann front positions (in L_R units)."""
    scene0 = stefan_scene(M, n, dt, strip=strip, dim=dim)
    t_R = scene0.material.thermal.reference_time(L_R)
    times = [tau * t_R for tau in taus]
    scene = stefan_scene(M, n, dt, end_time=max(times), strip=strip, output_times=times,
                         dim=dim)
    sim = Simulation(scene)
    out = {"tau": [], "front": [], "neumann": [], "steps": 0}
    T_left = T_LEFT_RATIO * scene.material.thermal.T_m

    def record(loop, info):
        out["tau"].append(info.time / t_R)
        out["front"].append(front_position(sim) / L_R)
        out["neumann"].append(float(neumann_front(info.time, scene.material, T_left)) / L_R)

    loop = RunLoop(sim, [Callback(record, at_output_only=True)], instants=times).run()
    if loop.failure is not None:
        raise loop.failure
    out["steps"] = sim.step_count
    out["newton_iterations"] = sum(sum(h.report.newton_iterations.values()) for h in sim.history)
    return out
