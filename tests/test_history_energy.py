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

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.accuracy import exact_psi0, strip_history, strip_material  # noqa: E402

MAT = strip_material()


def test_pressure_history_energy_is_bounded_by_the_exact_psi0_at_every_resolution():
    """Largest H is within 10 % of the exact psi_0 of ice whether the front (10 um) lies
    inside a 250 um cell or is nearly resolved (16 um cells). What is left is the P1
    pressure's overshoot at the front, where the exact p jumps: 8.7 % at 16 and 64 cells,
    3 % at 256 (python -m benchmarks.accuracy strip)."""
    exact = exact_psi0(MAT.elastic.eps0, MAT.elastic)
    assert 10.0 < exact < 200.0  # mu eps0^2 scale: the strip is held in X_2 and X_3
    errors = [strip_history(nx, "pressure") / exact - 1.0 for nx in (16, 64, 256)]
    assert all(0.0 <= e < 0.10 for e in errors), errors
    assert errors[-1] < 0.04, errors


def test_pointwise_volumetric_energy_overshoots_where_the_front_is_unresolved():
    """K/2 (ln J^e)^2 from the P2 displacement carries K = 1000 mu times the pointwise error
    of J^e in the front's cell: its largest H is many times the exact psi_0, and falls only
    as the cells shrink (the mesh-dependent damage of the displacement evaluation)."""
    exact = exact_psi0(MAT.elastic.eps0, MAT.elastic)
    coarse, fine = strip_history(16, "displacement"), strip_history(64, "displacement")
    assert coarse > 5.0 * exact
    assert fine > 2.0 * exact
