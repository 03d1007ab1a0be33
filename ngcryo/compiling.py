"""Compiling coefficient functions: one rule for the forms and the history's psi_0.

``"none"``: as built; ``"fast"``: NGSolve's ``Compile()`` (4-5x faster assembly than none);
``"real"``: ``Compile(realcompile=True)``, C++ through the system compiler: faster
residuals and tangents per evaluation, for about a minute of g++ per process (the ratios
per block and the build time: benchmarks/RESULTS.md, "compile-modes"). If the C++ build
fails (no compiler), the function falls back to ``"fast"`` with a warning.
"""

from __future__ import annotations

import warnings

__all__ = ["MODES", "compiled"]

MODES = ("none", "fast", "real")


def compiled(cf, mode: str):
    """``cf`` compiled by ``mode`` (one of ``MODES``)."""
    if mode not in MODES:
        raise ValueError(f"compile = {mode!r}: must be one of {list(MODES)}")
    if mode == "real":
        try:
            return cf.Compile(realcompile=True, wait=True)
        except Exception as err:  # no C++ compiler, or it failed: stay correct
            warnings.warn(f"compile='real' failed ({err}); using compile='fast'",
                          RuntimeWarning, stacklevel=3)
            return cf.Compile()
    return cf.Compile() if mode == "fast" else cf
