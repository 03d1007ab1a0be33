"""Scene.compile: "auto" picks C++ forms only for large scenes; "real" falls back safely."""

from types import SimpleNamespace

import pytest
from ngsolve import CoefficientFunction, Integrate, dx
from ngsolve.meshes import MakeStructured2DMesh

from ngcryo.scene import AUTO_REAL_NDOF
from ngcryo.simulation import _compile_mode
from ngcryo.solvers.block import _integrals


def _store(*ndofs):
    """A field store on a serial mesh (no MPI communicator) with spaces of ``ndofs``."""
    return SimpleNamespace(mesh=SimpleNamespace(comm=None),
                           spaces={f"s{k}": SimpleNamespace(ndof=n) for k, n in enumerate(ndofs)})


@pytest.mark.parametrize("mode", ["fast", "real", "none"])
def test_explicit_modes_are_kept(mode):
    assert _compile_mode(mode, _store(10 * AUTO_REAL_NDOF)) == mode


def test_auto_counts_all_unknowns():
    half = AUTO_REAL_NDOF // 2
    assert _compile_mode("auto", _store(half, half)) == "fast"  # exactly at the threshold
    assert _compile_mode("auto", _store(half, half, 1)) == "real"


class _NoCompiler:
    """A density whose C++ build fails, as without a compiler; Compile() still works."""

    def __init__(self, cf):
        self.cf = cf

    def Compile(self, realcompile=False, wait=False):
        if realcompile:
            raise RuntimeError("g++: not found")
        return self.cf.Compile()


def test_real_falls_back_to_fast_with_a_warning():
    mesh = MakeStructured2DMesh(nx=2, ny=2)
    with pytest.warns(RuntimeWarning, match="compile='real' failed .*g\\+\\+: not found"):
        integral = _integrals({"one": (_NoCompiler(CoefficientFunction(3.0)), dx)}, "real")
    # the fallback form is the same integral: 3 over the unit square
    assert Integrate(integral, mesh) == pytest.approx(3.0, rel=1e-12)


@pytest.mark.parametrize("mode", ["none", "fast", "real"])
def test_compiled_coefficient_function_is_the_same_function(mode):
    """compiled(cf, mode) (the forms' densities and the damage history's psi_0) integrates
    to the exact value of the uncompiled function: int_0^1 int_0^1 x y + exp(x) = 1/4 + e - 1."""
    import math

    from ngsolve import exp, x, y

    from ngcryo.compiling import compiled

    mesh = MakeStructured2DMesh(nx=4, ny=4)
    value = Integrate(compiled(x * y + exp(x), mode), mesh, order=12)
    assert value == pytest.approx(0.25 + math.e - 1.0, rel=1e-12)


def test_compiled_names_the_allowed_modes():
    from ngcryo.compiling import compiled

    with pytest.raises(ValueError, match=r"compile = 'auto': must be one of \['none', 'fast', 'real'\]"):
        compiled(CoefficientFunction(1.0), "auto")
