"""Uniaxial plane-strain loading of a neo-Hookean square (paper §4.2, its P11 and P22).

Unit square (side ``side``), u_2 = 0 on the bottom, u_2 = (lambda_2 - 1) side on the top,
the bottom-left corner pinned in X_1 (translation), left and right edges traction-free.
Mechanics only (no thermal, freezing or damage field is built), mixed u--p Taylor--Hood.

Truth: with lambda_1 from P11(lambda_1, lambda_2) = 0,

    P11 = mu/(l1 l2)^(2/3) [2 l1/3 - l2^2/(3 l1) - 1/(3 l1)] + K ln(l1 l2)/l1 = 0,
    P22 = mu/(l1 l2)^(2/3) [-l1^2/(3 l2) + 2 l2/3 - 1/(3 l2)] + K ln(l1 l2)/l2.

The deformation is homogeneous and lies in the finite-element space, so the numerical
stress must match to solver tolerance.
"""

from __future__ import annotations

import math

import numpy as np
from ngsolve import Integrate
from ngsolve.meshes import MakeStructured2DMesh
from scipy.optimize import brentq

from ..parameters import ElasticParameters, Material, representative_cases
from ..scene import DisplacementBC, Pin, Scene
from ..pipeline import Callback, RunLoop
from ..simulation import Simulation

__all__ = ["analytical_stretch", "analytical_P22", "uniaxial_scene", "run_uniaxial"]


def _P11(l1, l2, mu, K):
    J = l1 * l2
    return mu / J ** (2 / 3) * (2 * l1 / 3 - l2**2 / (3 * l1) - 1 / (3 * l1)) + K * math.log(J) / l1


def _P22(l1, l2, mu, K):
    J = l1 * l2
    return mu / J ** (2 / 3) * (-(l1**2) / (3 * l2) + 2 * l2 / 3 - 1 / (3 * l2)) + K * math.log(
        J) / l2


def analytical_stretch(lambda2: float, elastic: ElasticParameters) -> float:
    """lambda_1 solving P11 = 0 (paper eq. P11)."""
    return brentq(lambda l1: _P11(l1, lambda2, elastic.mu, elastic.K), 1e-3, 10.0, xtol=1e-15)


def analytical_P22(lambda2: float, elastic: ElasticParameters) -> float:
    """P22 of paper eq. P22 at the traction-free lambda_1 [Pa]."""
    return _P22(analytical_stretch(lambda2, elastic), lambda2, elastic.mu, elastic.K)


def uniaxial_scene(n: int = 8, lambda2_max: float = 1.5, steps: int = 10, side: float = 1.0,
                   material: Material | None = None) -> Scene:
    """Pseudo-time t in [0, 1] maps to lambda_2 = 1 + t (lambda2_max - 1)."""
    material = material or representative_cases()
    mesh = MakeStructured2DMesh(quads=True, nx=n, ny=n, mapping=lambda a, b: (side * a, side * b))
    stretch = lambda t: t * (lambda2_max - 1.0) * side
    return Scene(mesh=mesh, material=material, physics=("mechanics",), end_time=1.0,
                 dt=1.0 / steps,
                 displacement=[DisplacementBC("bottom", 1, 0.0), DisplacementBC("top", 1, stretch)],
                 pins=[Pin((0.0, 0.0), (0,))], name="uniaxial")


def run_uniaxial(scene: Scene | None = None, lambda2_max: float = 1.5) -> dict:
    """Run; per step return lambda_2, mean P22, analytical P22, max |P11|, lambda_1."""
    scene = scene or uniaxial_scene(lambda2_max=lambda2_max)
    sim = Simulation(scene)
    mesh = scene.mesh
    area = Integrate(1.0, mesh)
    pts = np.array([v.point for v in mesh.vertices])
    side = pts[:, 0].max() - pts[:, 0].min()
    el = scene.material.elastic
    out = {k: [] for k in ("lambda2", "P22", "P22_exact", "P11_max", "lambda1", "lambda1_exact",
                           "newton")}
    def record(loop, info):
        lam2 = 1.0 + info.time * (lambda2_max - 1.0)
        P = sim.quantity("P")
        u = sim.store.gf["u"]
        xs = np.linspace(pts[:, 0].min(), pts[:, 0].max(), 21)
        ys = np.linspace(pts[:, 1].min(), pts[:, 1].max(), 21)
        X, Y = (a.ravel() for a in np.meshgrid(xs, ys))
        Pv = np.asarray(P(mesh(X, Y)))
        right = u(mesh(np.full(1, pts[:, 0].max()), np.full(1, 0.5 * side)))[0][0]
        left = u(mesh(np.full(1, pts[:, 0].min()), np.full(1, 0.5 * side)))[0][0]
        out["lambda2"].append(lam2)
        out["P22"].append(Integrate(P[3], mesh) / area)
        out["P22_exact"].append(analytical_P22(lam2, el))
        out["P11_max"].append(float(np.max(np.abs(Pv[:, 0]))))
        out["lambda1"].append(1.0 + (right - left) / side)
        out["lambda1_exact"].append(analytical_stretch(lam2, el))
        out["newton"].append(info.report.newton_iterations.get("mechanics", 0))

    loop = RunLoop(sim, [Callback(record)]).run()
    if loop.failure is not None:
        raise loop.failure
    return out
