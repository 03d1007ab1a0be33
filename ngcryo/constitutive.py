"""Constitutive laws as pure functions of NGSolve coefficient functions (paper §3).

Each function takes coefficient functions (or floats) and parameter objects and returns a
coefficient function; the same function serves the energy a field minimizes, the stress
written to output and the energy that drives damage -- never two copies.

The freezing field is called ``phi`` throughout (the paper writes both phi and c):
phi = 1 unfrozen (water), phi = 0 frozen (ice).
"""

from __future__ import annotations

from ngsolve import CoefficientFunction, Det, Id, IfPos, InnerProduct, Trace, log

from .parameters import DamageParameters, ElasticParameters, ThermalParameters

__all__ = [
    "clamp01",
    "double_well",
    "interpolation",
    "latent_driving_force",
    "expansion_coefficient",
    "transformation_strain",
    "degradation",
    "crack_density",
    "neo_hooke_energy",
    "neo_hooke_parts",
    "volumetric_degradation",
    "degraded_energy",
    "linear_elastic_energy",
    "elastic_energy",
    "pressure_history_energy",
    "entropy",
]


def clamp01(x):
    """min(max(x, 0), 1) built from IfPos (NGSolve has no Min/Max on coefficient functions)."""
    return IfPos(x, IfPos(x - 1.0, 1.0, x), 0.0)


def double_well(phi):
    """g(phi) = phi^2 (1 - phi)^2 (paper §3.3)."""
    return phi**2 * (1.0 - phi) ** 2


def interpolation(phi):
    """p(phi) = phi^3 (6 phi^2 - 15 phi + 10), with p'(phi) = 30 g(phi) (paper §3.3)."""
    return phi**3 * (6.0 * phi**2 - 15.0 * phi + 10.0)


def latent_driving_force(T, thermal: ThermalParameters):
    """Delta f(T) = L (T_m - T) / T_m [J/m^3] (paper §3.3)."""
    return thermal.L * (thermal.T_m - T) / thermal.T_m


def expansion_coefficient(phi, elastic: ElasticParameters):
    """alpha(phi) = phi alpha_water + (1 - phi) alpha_ice [1/K] (paper §3.3)."""
    return phi * elastic.alpha_water + (1.0 - phi) * elastic.alpha_ice


def transformation_strain(phi, T, elastic: ElasticParameters, T_m: float):
    """eps^T(phi, T) = eps0 (1 - p(phi)) + alpha(phi) (T - T_m) (paper §3.3).

    ``phi`` enters through ``clamp01`` so that a Galerkin over/undershoot of phi cannot
    produce a transformation strain beyond that of pure ice or water.
    """
    phi_c = clamp01(phi)
    return elastic.eps0 * (1.0 - interpolation(phi_c)) + expansion_coefficient(phi_c, elastic) * (
        T - T_m)


def degradation(d, damage: DamageParameters):
    """g_d(d) = (1 - k_res) (1 - d)^2 + k_res (paper §3.1 with a residual stiffness k_res).

    g_d(0) = 1 exactly (intact material is not stiffened); g_d(1) = k_res > 0 keeps the
    tangent of a fully damaged zone non-singular.
    """
    return (1.0 - damage.k_res) * (1.0 - d) ** 2 + damage.k_res


def crack_density(d, grad_d, damage: DamageParameters):
    """G_c gamma(d, grad d) = G_c (d^2 / (2 l) + l |grad d|^2 / 2) (AT2, paper §3.2)."""
    return damage.G_c * (d**2 / (2.0 * damage.l) + 0.5 * damage.l * (grad_d * grad_d))


def _embedded_invariants(F, eps_T):
    """tr C^e and J^e of F^e = F (F^ph)^-1, F^ph = (1 + eps_T) 1, in 3D.

    ``F`` is the in-plane (dim x dim) deformation gradient; for dim < 3 the missing
    directions are plane strain (F_33 = 1), so F^e_33 = 1 / (1 + eps_T). This makes the
    same formula hold in 2D plane strain and 3D.
    """
    dim = F.dims[0]
    lam_ph = 1.0 + eps_T
    trace_C = Trace(F.trans * F) + (3 - dim)
    J = Det(F)
    return trace_C / lam_ph**2, J / lam_ph**3


def neo_hooke_parts(F, eps_T, elastic: ElasticParameters, pressure=None):
    """(isochoric, volumetric, ln J^e) of :func:`neo_hooke_energy`, for degrading them apart."""
    trace_Ce, Je = _embedded_invariants(F, eps_T)
    isochoric = 0.5 * elastic.mu * (Je ** (-2.0 / 3.0) * trace_Ce - 3.0)
    ln_Je = log(Je)
    if pressure is None:
        return isochoric, 0.5 * elastic.K * ln_Je**2, ln_Je
    return isochoric, pressure * ln_Je - pressure**2 / (2.0 * elastic.K), ln_Je


def volumetric_degradation(d, volumetric_measure, damage: DamageParameters):
    """Factor of the volumetric energy: g_d(d), or -- with ``damage.compression ==
    "intact"`` -- 1 where ``volumetric_measure`` (ln J^e, or the pressure p of the mixed
    form, which has its sign at the solution) is negative: compressed volume keeps its
    stiffness (see DamageParameters)."""
    g = degradation(d, damage)
    if damage.compression == "degraded":
        return g
    return IfPos(volumetric_measure, g, 1.0)


def degraded_energy(grad_u, eps_T, d, elastic: ElasticParameters, damage: DamageParameters,
                    pressure=None):
    """psi_el: the energy with damage, g_d psi_0 (paper §3.1), or for
    ``damage.compression == "intact"`` g_d psi_iso + g_v K/2 (ln J^e)^2 with the factor g_v
    of :func:`volumetric_degradation`.

    The mixed form of the intact case is p ln J^e - p^2 / (2 g_v(p) K): stationary at
    p = g_v K ln J^e (p is the degraded pressure here), where it equals g_v K/2 (ln J^e)^2,
    and C^1 in (u, p) -- the switch on the sign of p multiplies p^2 -- whereas switching
    g_v (p ln J^e - p^2/(2K)) on ln J^e would make the energy jump where p != 0.
    """
    g = degradation(d, damage)
    if damage.compression == "degraded" or elastic.model == "linear":
        return g * elastic_energy(grad_u, eps_T, elastic, pressure)
    F = Id(grad_u.dims[0]) + grad_u
    isochoric, volumetric, ln_Je = neo_hooke_parts(F, eps_T, elastic)
    if pressure is None:
        return g * isochoric + volumetric_degradation(d, ln_Je, damage) * volumetric
    g_v = volumetric_degradation(d, pressure, damage)
    return g * isochoric + pressure * ln_Je - pressure**2 / (2.0 * elastic.K * g_v)


def neo_hooke_energy(F, eps_T, elastic: ElasticParameters, pressure=None):
    """Undegraded slightly compressible neo-Hookean energy psi_0 [J/m^3] (paper §3.1).

    psi_0 = mu/2 (Ibar_1 - 3) + K/2 (ln J^e)^2 with Ibar_1 = J^e^(-2/3) tr C^e and
    F^e = F / (1 + eps_T) (Kröner--Lee split, paper eq. kroner-lee).

    With ``pressure`` (the mixed u--p formulation of §4.1, perturbed Lagrangian) the
    volumetric part is replaced by ``p ln J^e - p^2 / (2K)``, whose stationary point in p is
    p = K ln J^e and recovers psi_0; this removes volumetric locking for K >> mu.
    """
    isochoric, volumetric, _ = neo_hooke_parts(F, eps_T, elastic, pressure)
    return isochoric + volumetric


def linear_elastic_energy(grad_u, eps_T, elastic: ElasticParameters):
    """Small-strain isotropic energy lambda/2 (tr eps_e)^2 + mu eps_e : eps_e (paper §4.4).

    eps_e = sym(grad u) - eps_T 1; for dim < 3 the plane-strain out-of-plane elastic strain
    is -eps_T (total strain zero), so the formula holds in 2D and 3D alike.
    """
    dim = grad_u.dims[0]
    eps = 0.5 * (grad_u + grad_u.trans) - eps_T * Id(dim)
    tr = Trace(eps) - (3 - dim) * eps_T
    return 0.5 * elastic.lame_lambda * tr**2 + elastic.mu * (
        InnerProduct(eps, eps) + (3 - dim) * eps_T**2)


def elastic_energy(grad_u, eps_T, elastic: ElasticParameters, pressure=None):
    """Undegraded elastic energy psi_0 for the chosen ``elastic.model``.

    ``grad_u`` is the displacement gradient; the finite-strain model uses F = 1 + grad u.
    """
    if elastic.model == "linear":
        return linear_elastic_energy(grad_u, eps_T, elastic)
    F = Id(grad_u.dims[0]) + grad_u
    return neo_hooke_energy(F, eps_T, elastic, pressure)


def pressure_history_energy(grad_u, eps_T, pressure, d, elastic: ElasticParameters,
                            damage: DamageParameters):
    """psi_0 of the mixed u--p formulation, its volumetric part taken from the pressure.

    psi_0 = mu/2 (Ibar_1^e - 3) + p^2 / (2 K g_v^2), with g_v = 1 for
    ``damage.compression == "degraded"`` (p = K ln J^e at the stationary point of the
    perturbed Lagrangian) and g_v of :func:`volumetric_degradation` for ``"intact"`` (there
    p = g_v K ln J^e). At the exact solution this is the paper's psi_0 = mu/2 (Ibar_1^e - 3)
    + K/2 (ln J^e)^2 (§3.1, eq. history_var drives damage with it). Discretely it differs:
    K/2 (ln J^e)^2 evaluated pointwise from the P2 displacement carries the pointwise error
    of J^e times K = 1000 mu wherever the eigenstrain varies within a cell (the freezing
    front, the initial frozen strip, the thermal layer), while the P1 pressure is the
    variable the mixed method makes stable and convergent (docs/accuracy.md).
    """
    F = Id(grad_u.dims[0]) + grad_u
    isochoric, _, _ = neo_hooke_parts(F, eps_T, elastic)
    g_v = 1.0 if damage.compression == "degraded" else volumetric_degradation(d, pressure,
                                                                               damage)
    return isochoric + pressure**2 / (2.0 * elastic.K * g_v**2)


def entropy(phi, thermal: ThermalParameters, thermoelastic: CoefficientFunction | None = None):
    """Entropy density s [J/(m^3 K)] of the specialized model (paper §3.4).

    s = L / T_m p(phi) + 3 J^ph^(-1/3) K g_d(d) ln J^e alpha(phi); the second (thermo-
    elastic) part is passed in ready-made by the mechanics field when it is switched on.
    """
    s = thermal.L / thermal.T_m * interpolation(clamp01(phi))
    if thermoelastic is not None:
        s = s + thermoelastic
    return s
