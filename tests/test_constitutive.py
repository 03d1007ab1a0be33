"""Constitutive laws (``ngcryo.constitutive``) against closed-form truths of paper §3 and §4.2.

The functions take NGSolve coefficient functions (or floats); here they are fed constant
matrices built from ``Parameter`` objects and evaluated at one point of a tiny mesh, and
derivatives come from NGSolve's ``.Diff`` (automatic differentiation) or from complex-step
differentiation of the float version (exact to rounding, independent of NGSolve).
"""

from __future__ import annotations

import numpy as np
import pytest
from ngsolve import CoefficientFunction, Parameter
from ngsolve.meshes import MakeStructured2DMesh

from ngcryo.constitutive import (degradation, double_well, elastic_energy, interpolation,
                                 linear_elastic_energy, neo_hooke_energy,
                                 transformation_strain)
from ngcryo.parameters import DamageParameters, ElasticParameters

MESH = MakeStructured2DMesh(nx=1, ny=1)
MIP = MESH(0.3, 0.6)
EL = ElasticParameters(mu=10e3, K=10e6, eps0=0.03, alpha_water=50e-6, alpha_ice=50e-6)
PHI = np.linspace(-0.2, 1.2, 29)


def value(cf):
    """Evaluate a (constant) coefficient function; matrices as numpy arrays."""
    out = np.array(CoefficientFunction(cf)(MIP), dtype=float)
    dims = CoefficientFunction(cf).dims
    return out.reshape(dims) if len(dims) == 2 else out.reshape(-1)[0] if out.size == 1 else out


def matrix_cf(A):
    """Constant matrix CF whose entries are Parameters (so that .Diff w.r.t. it works)."""
    A = np.asarray(A, dtype=float)
    params = [Parameter(float(a)) for a in A.ravel()]
    return CoefficientFunction(tuple(params), dims=A.shape), params


# ------------------------------------------------------------------ freezing functions
def test_interpolation_endpoints_and_double_well_zeros():
    """ngcryo shall use p(0) = 0, p(1) = 1 and g(0) = g(1) = 0 (paper §3.3).

    p is the phase-change interpolation, g the double well; the values are exact.
    """
    assert interpolation(0.0) == 0.0
    assert interpolation(1.0) == 1.0
    assert double_well(0.0) == 0.0
    assert double_well(1.0) == 0.0
    assert double_well(0.5) == pytest.approx(1.0 / 16.0, rel=1e-15)
    assert interpolation(0.5) == pytest.approx(0.5, rel=1e-15)  # symmetric about 1/2


@pytest.mark.parametrize("phi", PHI)
def test_interpolation_derivative_is_thirty_double_well_complex_step(phi):
    """ngcryo's p(phi) shall satisfy p'(phi) = 30 g(phi) (paper §3.3), complex-step check.

    Im p(phi + i h) / h with h = 1e-30 is p'(phi) to rounding, with no NGSolve involved.
    """
    h = 1e-30
    dp = interpolation(complex(phi, h)).imag / h
    assert dp == pytest.approx(30.0 * phi**2 * (1.0 - phi) ** 2, rel=1e-13, abs=1e-14)
    assert dp == pytest.approx(30.0 * double_well(phi), rel=1e-13, abs=1e-14)


@pytest.mark.parametrize("phi", PHI[::4])
def test_interpolation_derivative_is_thirty_double_well_ngsolve_diff(phi):
    """ngcryo's p(phi), differentiated by NGSolve (.Diff on a Parameter), shall equal 30 g(phi)."""
    par = Parameter(phi)
    dp = value(interpolation(par).Diff(par))
    assert dp == pytest.approx(30.0 * phi**2 * (1.0 - phi) ** 2, rel=1e-12, abs=1e-14)


def test_transformation_strain_values():
    """ngcryo shall use eps^T = eps0 (1 - p(phi)) + alpha (T - T_m) (paper §3.3).

    Water (phi = 1) at T_m: 0; ice (phi = 0) at T_m: eps0; water 10 K below T_m: -10 alpha.
    Overshoots of phi are clamped to [0, 1].
    """
    Tm = 273.0
    assert value(transformation_strain(1.0, Tm, EL, Tm)) == pytest.approx(0.0, abs=1e-16)
    assert value(transformation_strain(0.0, Tm, EL, Tm)) == pytest.approx(0.03, rel=1e-14)
    assert value(transformation_strain(1.0, Tm - 10, EL, Tm)) == pytest.approx(-5e-4, rel=1e-12)
    assert value(transformation_strain(-0.3, Tm, EL, Tm)) == pytest.approx(0.03, rel=1e-14)
    assert value(transformation_strain(1.4, Tm, EL, Tm)) == pytest.approx(0.0, abs=1e-16)


# ------------------------------------------------------------------ neo-Hooke
@pytest.mark.parametrize("dim, eps_T", [(2, 0.0), (3, 0.0), (3, 0.03), (3, -5e-4)])
def test_neo_hooke_stress_free_at_thermal_expansion(dim, eps_T):
    """ngcryo's neo-Hookean energy shall vanish, with zero stress, at F = (1 + eps_T) 1.

    Kröner--Lee split F^e = F / (1 + eps_T) (paper eq. kroner-lee): the pure eigenstrain
    deformation is stress-free. (In 2D plane strain the out-of-plane F_33 = 1 is *not*
    1 + eps_T, so only the 3D case is stress-free for eps_T != 0; 2D is checked at eps_T = 0.)
    """
    F, _ = matrix_cf((1.0 + eps_T) * np.eye(dim))
    psi = neo_hooke_energy(F, eps_T, EL)
    assert abs(value(psi)) < 1e-12 * EL.mu
    P = value(psi.Diff(F))
    assert np.max(np.abs(P)) < 1e-9 * EL.mu


def paper_P11_P22(l1, l2, mu, K):
    """Paper §4.2 eqs. (P11), (P22): plane-strain uniaxial neo-Hookean, F = diag(l1, l2, 1).

    P11 = mu/(l1 l2)^{2/3} [2 l1/3 - l2^2/(3 l1) - 1/(3 l1)] + K ln(l1 l2)/l1
    P22 = mu/(l1 l2)^{2/3} [-l1^2/(3 l2) + 2 l2/3 - 1/(3 l2)] + K ln(l1 l2)/l2
    """
    J = l1 * l2
    P11 = mu / J ** (2 / 3) * (2 * l1 / 3 - l2**2 / (3 * l1) - 1 / (3 * l1)) + K * np.log(J) / l1
    P22 = mu / J ** (2 / 3) * (-l1**2 / (3 * l2) + 2 * l2 / 3 - 1 / (3 * l2)) + K * np.log(J) / l2
    return P11, P22


@pytest.mark.parametrize("l1, l2", [(0.97, 1.1), (1.0, 1.0), (1.02, 0.9), (0.999, 1.5)])
def test_neo_hooke_pure_stretch_matches_paper_P11_P22(l1, l2):
    """ngcryo's plane-strain neo-Hookean P = d psi/dF shall equal the paper's P11, P22 (§4.2).

    F = diag(l1, l2), eps_T = 0; shear stresses vanish.
    """
    F, _ = matrix_cf(np.diag([l1, l2]))
    P = value(neo_hooke_energy(F, 0.0, EL).Diff(F))
    P11, P22 = paper_P11_P22(l1, l2, EL.mu, EL.K)
    scale = max(abs(P11), abs(P22), EL.mu)
    assert P[0, 0] == pytest.approx(P11, rel=1e-10, abs=1e-10 * scale)
    assert P[1, 1] == pytest.approx(P22, rel=1e-10, abs=1e-10 * scale)
    assert abs(P[0, 1]) < 1e-12 * scale and abs(P[1, 0]) < 1e-12 * scale


def test_mixed_pressure_at_stationary_point_recovers_energy():
    """ngcryo's perturbed-Lagrangian energy shall equal psi_0 at p = K ln J^e (paper §4.1)."""
    A = np.array([[1.05, 0.02], [-0.01, 0.96]])
    F, _ = matrix_cf(A)
    eps_T = 0.01
    Je = np.linalg.det(A) / (1 + eps_T) ** 3
    p = EL.K * np.log(Je)
    psi_mixed = value(neo_hooke_energy(F, eps_T, EL, pressure=p))
    psi0 = value(neo_hooke_energy(F, eps_T, EL))
    assert psi_mixed == pytest.approx(psi0, rel=1e-12)
    par = Parameter(p)  # and it is stationary in p there
    assert abs(value(neo_hooke_energy(F, eps_T, EL, pressure=par).Diff(par))) < 1e-9


# ------------------------------------------------------------------ linear elasticity
def numpy_linear_energy(H, eps_T, lam, mu):
    """lambda/2 tr(eps_e)^2 + mu eps_e:eps_e, eps_e = sym(H) - eps_T 1 in 3D (H is 3 x 3)."""
    eps = 0.5 * (H + H.T) - eps_T * np.eye(3)
    return 0.5 * lam * np.trace(eps) ** 2 + mu * np.sum(eps * eps)


@pytest.mark.parametrize("eps_T", [0.0, 2e-4])
def test_linear_elastic_energy_3d(eps_T):
    """ngcryo's small-strain energy shall be lambda/2 tr(eps)^2 + mu eps:eps (paper §4.4).

    For a non-symmetric displacement gradient only its symmetric part counts.
    """
    H = np.array([[1e-3, 4e-4, -2e-4], [1e-4, -5e-4, 3e-4], [6e-4, 0.0, 2e-4]])
    G, _ = matrix_cf(H)
    lam, mu = EL.lame_lambda, EL.mu
    assert value(linear_elastic_energy(G, eps_T, EL)) == pytest.approx(
        numpy_linear_energy(H, eps_T, lam, mu), rel=1e-12)
    # and by hand for eps_T = 0: eps = sym(H)
    eps = 0.5 * (H + H.T)
    by_hand = 0.5 * lam * (1e-3 - 5e-4 + 2e-4) ** 2 + mu * np.sum(eps**2)
    if eps_T == 0.0:
        assert value(linear_elastic_energy(G, 0.0, EL)) == pytest.approx(by_hand, rel=1e-12)


# ------------------------------------------------------------------ degradation
@pytest.mark.parametrize("k_res", [0.0, 1e-6, 1e-3])
def test_degradation_endpoints(k_res):
    """ngcryo's g_d shall give g_d(0) = 1 exactly and g_d(1) = k_res (paper §3.1)."""
    dmg = DamageParameters(k_res=k_res)
    assert degradation(0.0, dmg) == 1.0
    assert degradation(1.0, dmg) == pytest.approx(k_res, abs=1e-16)
    assert degradation(0.5, dmg) == pytest.approx(0.25 * (1 - k_res) + k_res, rel=1e-15)


# ------------------------------------------------------------------ 2D plane strain = 3D
PLANE_F = [np.array([[1.04, 0.03], [-0.02, 0.97]]), np.array([[0.9, 0.2], [0.0, 1.1]])]


@pytest.mark.parametrize("A", PLANE_F)
@pytest.mark.parametrize("eps_T", [0.0, 0.02, -3e-3])
def test_neo_hooke_2d_plane_strain_equals_3d(A, eps_T):
    """ngcryo's 2D neo-Hookean energy and stress shall equal the 3D ones with F_33 = 1.

    Plane strain: the 2D law is the 3D law restricted to F = [[F_2D, 0], [0, 1]].
    """
    F2, _ = matrix_cf(A)
    A3 = np.eye(3)
    A3[:2, :2] = A
    F3, _ = matrix_cf(A3)
    psi2, psi3 = neo_hooke_energy(F2, eps_T, EL), neo_hooke_energy(F3, eps_T, EL)
    assert value(psi2) == pytest.approx(value(psi3), rel=1e-12)
    P2, P3 = value(psi2.Diff(F2)), value(psi3.Diff(F3))
    np.testing.assert_allclose(P2, P3[:2, :2], rtol=1e-10, atol=1e-10 * EL.mu)


@pytest.mark.parametrize("eps_T", [0.0, 1e-4])
@pytest.mark.parametrize("model", ["linear", "neo-hookean"])
def test_elastic_energy_2d_equals_3d(model, eps_T):
    """ngcryo's ``elastic_energy`` (both models) shall agree in 2D and 3D with u_3 = 0."""
    el = ElasticParameters(mu=EL.mu, K=EL.K, model=model)
    H = np.array([[2e-3, 5e-4], [-1e-4, -1e-3]])
    H3 = np.zeros((3, 3))
    H3[:2, :2] = H
    G2, _ = matrix_cf(H)
    G3, _ = matrix_cf(H3)
    assert value(elastic_energy(G2, eps_T, el)) == pytest.approx(
        value(elastic_energy(G3, eps_T, el)), rel=1e-12)
    if model == "linear":  # and both equal the numpy formula
        assert value(elastic_energy(G2, eps_T, el)) == pytest.approx(
            numpy_linear_energy(H3, eps_T, el.lame_lambda, el.mu), rel=1e-12)


# ------------------------------------------------ damage under volumetric compression
@pytest.mark.parametrize("l1, l2, d", [(0.95, 0.97, 0.6), (1.04, 1.02, 0.6), (0.9, 1.08, 0.3)])
def test_intact_compression_degrades_only_isochoric_and_tensile_volume(l1, l2, d):
    """``DamageParameters.compression = "intact"``: P = g_d P_iso + g_v P_vol with g_v = 1 for
    J < 1 and g_d for J > 1, from the paper's closed-form pure-stretch stresses (§4.2) split
    into isochoric (mu) and volumetric (K) parts; "degraded" (the paper) is g_d P."""
    from ngcryo.constitutive import degraded_energy

    grad_u, _ = matrix_cf(np.diag([l1 - 1.0, l2 - 1.0]))
    iso = np.array(paper_P11_P22(l1, l2, EL.mu, 0.0))
    vol = np.array(paper_P11_P22(l1, l2, 0.0, EL.K))
    g = (1 - d) ** 2
    for mode, g_v in (("degraded", g), ("intact", 1.0 if l1 * l2 < 1 else g)):
        dmg = DamageParameters(k_res=0.0, compression=mode)
        P = value(degraded_energy(grad_u, 0.0, d, EL, dmg).Diff(grad_u))
        expected = g * iso + g_v * vol
        scale = np.max(np.abs(expected))
        assert np.diag(P) == pytest.approx(expected, rel=1e-10, abs=1e-12 * scale)


@pytest.mark.parametrize("A", [[[0.97, 0.01], [0.02, 0.98]], [[1.03, 0.01], [0.02, 1.04]]])
def test_intact_compression_mixed_form_recovers_split_energy(A):
    """Mixed intact form: stationary in p at p = g_v K ln J^e, where it equals
    g_d psi_iso + g_v K/2 (ln J^e)^2 (g_v = 1 compressed, g_d stretched), and C^1 in p at
    p = 0 (one-sided derivatives agree)."""
    from ngcryo.constitutive import degraded_energy, neo_hooke_parts

    A = np.array(A)
    grad_u, _ = matrix_cf(A - np.eye(2))
    eps_T, d = 0.01, 0.5
    g = (1 - d) ** 2
    Je = np.linalg.det(A) / (1 + eps_T) ** 3
    g_v = 1.0 if Je < 1 else g
    dmg = DamageParameters(k_res=0.0, compression="intact")
    p = Parameter(g_v * EL.K * np.log(Je))
    mixed = degraded_energy(grad_u, eps_T, d, EL, dmg, pressure=p)
    iso, vol, _ = neo_hooke_parts(CoefficientFunction(tuple(A.ravel()), dims=(2, 2)), eps_T, EL)
    expected = g * value(iso) + g_v * value(vol)
    assert value(mixed) == pytest.approx(expected, rel=1e-12)
    assert abs(value(mixed.Diff(p))) < 1e-12 * abs(np.log(Je))
    slopes = []
    for p0 in (-1e-6, 1e-6):
        p.Set(p0)
        slopes.append(value(mixed.Diff(p)))
    assert slopes[0] == pytest.approx(slopes[1], rel=1e-6)


def test_compression_option_refused_with_name():
    with pytest.raises(ValueError, match=r"DamageParameters.compression = 'crushed'"):
        DamageParameters(compression="crushed")
    from ngcryo.parameters import Material
    with pytest.raises(ValueError, match="compression = 'intact'.*neo-hookean"):
        Material(elastic=ElasticParameters(model="linear"),
                 damage=DamageParameters(compression="intact"))
