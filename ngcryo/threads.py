"""The threads a time step runs on.

* NGSolve's ``TaskManager`` (threaded assembly, interpolation and integration) for a
  simulation whose largest block has more than :data:`THREADED_NDOF` unknowns.
* The BLAS libraries' own thread pools (NGSolve's OpenBLAS, numpy's OpenBLAS, MKL) held at
  one thread while a step is solved. They are called on small operands (element kernels,
  vector norms), where a second BLAS thread only spins against the TaskManager's threads
  or the main thread. MKL's pardiso is not limited: NGSolve's wrapper sets the thread count
  of its own calls (``ngsolve.GetNumThreads()``).

``python -m benchmarks.step_threads`` measures both choices (benchmarks/RESULTS.md,
"step-threads").
"""

from __future__ import annotations

import contextlib

from ngsolve import TaskManager
from threadpoolctl import ThreadpoolController

__all__ = ["LIMIT_BLAS", "THREADED_NDOF", "step_threads"]

#: a simulation whose largest block has more unknowns runs its steps under the TaskManager
#: (Case I's graded quarters: 1.14x the serial wall at 9,539 unknowns, 0.79x at 21,219 and 0.77x
#: at 37,507, the default; benchmarks.step_threads)
THREADED_NDOF = 15_000

#: hold the BLAS pools at one thread during a step (False: leave them as they are)
LIMIT_BLAS = True

_controller = None


def _blas_controller():
    """threadpoolctl's controller of the BLAS libraries loaded (with NGSolve), built once."""
    global _controller
    if _controller is None:
        _controller = ThreadpoolController().select(user_api="blas")
    return _controller


@contextlib.contextmanager
def step_threads(ndof: int):
    """The thread set-up of one step of a simulation whose largest block has ``ndof``
    unknowns (module notes)."""
    with contextlib.ExitStack() as stack:
        if LIMIT_BLAS:
            stack.enter_context(_blas_controller().limit(limits=1))
        if ndof > THREADED_NDOF:
            stack.enter_context(TaskManager())
        yield
