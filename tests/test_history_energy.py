"""The damage-driving energy psi_0 of the mixed u--p formulation against an exact solution.

Requirement: ngcryo shall drive damage (paper §3.2, eq. history_var) with an elastic energy
whose discrete value converges to the exact psi_0 when the eigenstrain varies within one
cell, as the freezing front and the initial frozen strip of the cases do.

Independent truth: a strip frozen across a sharp front, free in X_1 and held in X_2 (and
X_3 by plane strain), deforms by uniaxial stretch, F = diag(lambda(X_1), 1, 1), with the
traction P_11 = 0 at every X_1; lambda then minimizes psi_0(lambda; eps^T(X_1)) point by
point, and psi_0 is a function of the local eigenstrain only. Its largest value is that of
pure ice, eps^T = eps0.
"""

import numpy as np
import pytest
from ngsolve.meshes import MakeStructured2DMesh
from scipy.optimize import minimize_scalar

import ngcryo as nc
from ngcryo.cases import _tanh

LX, LY = 4e-3, 0.5e-3
MAT = nc.representative_cases(M=1e-18)  # phi frozen in time: the eigenstrain is prescribed


def exact_psi0(eps_T, el=MAT.elastic):
    """psi_0 of uniaxial strain at traction-free P_11 (plane strain, F = diag(lam, 1, 1))."""
    lp = 1.0 + eps_T

    def psi(lam):
        Je = lam / lp**3
        Ibar = Je ** (-2.0 / 3.0) * (lam**2 + 2.0) / lp**2
        return 0.5 * el.mu * (Ibar - 3.0) + 0.5 * el.K * np.log(Je) ** 2

    return minimize_scalar(psi, bounds=(0.5 * lp**3, 2.0 * lp**3), method="bounded",
                           options={"xatol": 1e-14}).fun


def strip_history(nx: int, history_energy: str) -> float:
    """Largest H after one step of a strip whose front (width LX/400) sits inside a cell."""
    from ngsolve import x

    mesh = MakeStructured2DMesh(quads=True, nx=nx, ny=2,
                                mapping=lambda a, b: (LX * a, LY * b))
    front = 0.5 * LX + 0.37 * LX / nx  # not on a vertex
    phi0 = 0.5 * (1.0 + _tanh((x - front) / (LX / 400)))
    scene = nc.Scene(mesh=mesh, material=MAT, physics=["freezing", "mechanics", "damage"],
                     end_time=1e-3, dt=1e-3, initial={"phi": phi0},
                     displacement=[nc.DisplacementBC("bottom", 1, 0.0),
                                   nc.DisplacementBC("top", 1, 0.0)],
                     pins=[nc.Pin((0.0, 0.0), (0,))], history_energy=history_energy)
    sim = nc.Simulation(scene)
    for _ in sim.steps():
        pass
    return float(np.max(sim.fields["damage"].history.vec.FV().NumPy()))


def test_pressure_history_energy_is_bounded_by_the_exact_psi0_at_every_resolution():
    """Largest H is within 10 % of the exact psi_0 of ice whether the front (10 um) lies
    inside a 250 um cell or is nearly resolved (16 um cells). What is left is the P1
    pressure's overshoot at the front, where the exact p jumps: 8.7 % at 16 and 64 cells,
    3 % at 256 (measured)."""
    exact = exact_psi0(MAT.elastic.eps0)
    assert 10.0 < exact < 200.0  # mu eps0^2 scale: the strip is held in X_2 and X_3
    errors = [strip_history(nx, "pressure") / exact - 1.0 for nx in (16, 64, 256)]
    assert all(0.0 <= e < 0.10 for e in errors), errors
    assert errors[-1] < 0.04, errors


def test_pointwise_volumetric_energy_overshoots_where_the_front_is_unresolved():
    """K/2 (ln J^e)^2 from the P2 displacement carries K = 1000 mu times the pointwise error
    of J^e in the front's cell: its largest H is many times the exact psi_0, and falls only
    as the cells shrink (the mesh-dependent damage of the displacement evaluation)."""
    exact = exact_psi0(MAT.elastic.eps0)
    coarse, fine = strip_history(16, "displacement"), strip_history(64, "displacement")
    assert coarse > 5.0 * exact
    assert fine > 2.0 * exact
