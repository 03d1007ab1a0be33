"""Scene.compile: "auto" picks C++ forms only for large scenes; "real" falls back safely."""

from types import SimpleNamespace

import pytest
from ngsolve import CoefficientFunction, Integrate, dx
from ngsolve.meshes import MakeStructured2DMesh

from ngcryo.scene import AUTO_REAL_NDOF
from ngcryo.simulation import _compile_mode
from ngcryo.solvers.block import _integrals


def _store(*ndofs):
    return SimpleNamespace(spaces={f"s{k}": SimpleNamespace(ndof=n) for k, n in enumerate(ndofs)})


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
