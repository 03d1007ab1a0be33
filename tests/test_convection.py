"""Convective heat transfer q . n = h (T - T_bath(t)) and a prescribed heat flux.

ngcryo shall solve the heat equation (paper eq. temp_evol without phase change) with a
convective (Robin) boundary to the analytical solutions of a 1D slab: the series solution
of a slab cooled through one face (Bi = 1), the lumped-capacitance limit at small Biot
number with a bath temperature ramped by a ``PiecewiseLinear`` table, and the linear
steady states of a prescribed temperature against a prescribed flux or a bath given as a
callable. Bad input is refused before any form is built.
"""

from __future__ import annotations

import math

import pytest
from ngsolve.meshes import MakeStructured2DMesh, MakeStructured3DMesh
from scipy.optimize import brentq

import ngcryo as nc
from ngcryo.cases import PiecewiseLinear
from ngcryo.scene import Convection

SIDE = 5e-3  #: slab thickness L [m]
T0, T_BATH = 273.0, 263.0
MATERIAL = nc.representative_cases()  # C_v = 1.71e6 J/(m^3 K), K_R = 1 W/(m K)
C_V, K_R = MATERIAL.thermal.C_v, MATERIAL.thermal.K_R


#: names of the faces X_1 = 0 and X_1 = L of the slab meshes, by dimension
FACES = {2: ("left", "right"), 3: ("back", "front")}


def _slab(n: int = 100, dim: int = 2):
    """A strip [0, L] x [0, L/n] of n quadrilaterals, or (dim 3) a bar [0, L] x [0, L/n]^2
    of 6 n tetrahedra: 1D in X_1, the other faces insulated."""
    if dim == 2:
        return MakeStructured2DMesh(quads=True, nx=n, ny=1,
                                    mapping=lambda a, b: (SIDE * a, SIDE / n * b))
    return MakeStructured3DMesh(hexes=False, nx=n, ny=1, nz=1,
                                mapping=lambda a, b, c: (SIDE * a, SIDE / n * b, SIDE / n * c))


def _run(times, dt, dim=2, **kw):
    """Thermal-only scene on the slab; T(X_1) at x = 0 and x = L at each of ``times``."""
    mesh = _slab(dim=dim)
    scene = nc.Scene(mesh=mesh, material=MATERIAL, physics=["thermal"], end_time=max(times),
                     dt=dt, initial={"T": T0}, output_times=tuple(times), **kw)
    sim = nc.Simulation(scene)
    out = {}
    side = (SIDE / 200,) * (dim - 1)
    for info in sim.steps():
        for t in times:
            if abs(info.time - t) <= 1e-9 * t:
                T = sim.store.gf["T"]
                out[t] = (float(T(mesh(0.0, *side))), float(T(mesh(SIDE, *side))))
    return out


def slab_series(fourier: float, x_over_L: float, biot: float, terms: int = 60) -> float:
    """theta / theta_0 of a slab insulated at x = 0, convective at x = L (Incropera eq. 5.39a):
    sum C_n exp(-zeta_n^2 Fo) cos(zeta_n x/L), zeta_n tan zeta_n = Bi,
    C_n = 4 sin zeta_n / (2 zeta_n + sin 2 zeta_n)."""
    total = 0.0
    for n in range(terms):
        lo, hi = n * math.pi + 1e-12, n * math.pi + math.pi / 2 - 1e-12
        zeta = brentq(lambda z: z * math.tan(z) - biot, lo, hi)
        c = 4 * math.sin(zeta) / (2 * zeta + math.sin(2 * zeta))
        total += c * math.exp(-zeta * zeta * fourier) * math.cos(zeta * x_over_L)
    return total


@pytest.mark.parametrize("dim", [2, 3])
def test_slab_cooled_through_a_convective_face_matches_the_series_solution(dim):
    """Bi = h L / K = 1, 100 P1 cells (quadrilaterals, or tetrahedra of a 3D bar whose
    convective face is made of triangles), backward Euler at Fo = t K / (C_v L^2) steps of
    1/1000: theta = T - T_bath at both faces within 0.1 % of theta_0 of the series
    solution at Fo = 0.1 and 0.5 (measured: at most 4e-4)."""
    biot = 1.0
    t_ref = C_V * SIDE**2 / K_R
    times = (0.1 * t_ref, 0.5 * t_ref)
    out = _run(times, 1e-3 * t_ref, dim=dim,
               convection={FACES[dim][1]: Convection(h=biot * K_R / SIDE, T_bath=T_BATH)})
    for t in times:
        fo = t / t_ref
        for x, T in zip((0.0, 1.0), out[t]):
            exact = slab_series(fo, x, biot)
            assert abs((T - T_BATH) / (T0 - T_BATH) - exact) < 1e-3, (fo, x, T, exact)


def test_lumped_capacitance_limit_with_a_ramped_bath():
    """Bi = 1e-3 (the slab nearly uniform): dT/dt = -(T - T_bath(t)) / tau, tau = C_v L / h,
    with T_bath ramped from T_0 down by 10 K over tau (a PiecewiseLinear table):
    T(t) = T_0 - r t + r tau (1 - exp(-t/tau)). The drop T_0 - T at t = tau (3.68 K) within
    0.5 % of that solution at both faces (measured: 0.05 % and 0.13 %; backward Euler at
    tau / 500 and the slab's non-uniformity O(Bi))."""
    h = 1e-3 * K_R / SIDE
    tau = C_V * SIDE / h
    rate = 10.0 / tau
    bath = PiecewiseLinear((0.0, tau), (T0, T0 - 10.0))
    out = _run((tau,), tau / 500, convection={"right": Convection(h=h, T_bath=bath)})
    exact = T0 - rate * tau + rate * tau * (1 - math.exp(-1.0))
    for T in out[tau]:
        assert abs((T0 - T) / (T0 - exact) - 1.0) < 5e-3, (T, exact)


@pytest.mark.parametrize("kind", ["heat_flux", "convection"])
def test_steady_states_are_exact(kind):
    """T = T_0 at x = 0 and, at x = L, an outward flux q = 2000 W/m^2 (steady T(x) = T_0 - q x
    / K) or a bath T(t) = 263 K given as a callable with h = 400 W/(m^2 K) (steady
    T(L) = (T_0 + Bi T_bath) / (1 + Bi), Bi = h L / K = 2): linear, so exact in P1; after
    20 t_R both faces within 1e-9 K."""
    t_ref = C_V * SIDE**2 / K_R
    if kind == "heat_flux":
        q = 2000.0
        bc = {"heat_flux": {"right": q}}
        T_right = T0 - q * SIDE / K_R
    else:
        h = 400.0
        bc = {"convection": {"right": Convection(h=h, T_bath=lambda t: T_BATH)}}
        biot = h * SIDE / K_R
        T_right = (T0 + biot * T_BATH) / (1 + biot)
    out = _run((20 * t_ref,), t_ref / 4, temperature={"left": T0}, **bc)
    left, right = out[20 * t_ref]
    assert left == pytest.approx(T0, abs=1e-9)
    assert right == pytest.approx(T_right, abs=1e-9)


def _scene(**kw):
    base = {"mesh": _slab(4), "material": MATERIAL, "physics": ["thermal"], "end_time": 1.0,
            "dt": 1.0, "initial": {"T": T0}}
    return nc.Scene(**{**base, **kw})


@pytest.mark.parametrize("kw, message", [
    ({"convection": {"right": Convection(h=-5.0, T_bath=T_BATH)}},
     r"Scene.convection\['right'\].h = -5.0: must be a finite number >= 0"),
    ({"convection": {"outer": Convection(h=5.0, T_bath=T_BATH)}},
     (r"Scene.convection\['outer'\] = 'outer' matches no boundary of the mesh; it has "
      r"\['bottom', ")),
    ({"convection": {"right": Convection(h=5.0, T_bath=-1.0)}},
     (r"Scene.convection\['right'\].T_bath = -1.0 takes the value -1.0: must be a "
      r"temperature > 0")),
    ({"convection": {"right": Convection(h=5.0, T_bath=T_BATH)}, "temperature": {"right": T0}},
     r"Scene.convection\['right'\]: boundary \['right'\] already has a thermal condition"),
    ({"heat_flux": {"right": float("nan")}},
     r"Scene.heat_flux\['right'\] = nan takes the value nan: must be a finite heat flux"),
    ({"convection": {"right": 5.0}},
     r"Scene.convection\['right'\] = 5.0: must be a Convection\(h, T_bath\)"),
])
def test_bad_heat_exchange_input_is_refused_before_assembly(kw, message):
    with pytest.raises(ValueError, match=message):
        _scene(**kw).validate()


def test_convection_needs_the_thermal_field():
    with pytest.raises(ValueError, match=r"Scene.convection is given but 'thermal' is not in"):
        _scene(physics=["mechanics"], initial={},
               convection={"right": Convection(h=5.0, T_bath=T_BATH)}).validate()
