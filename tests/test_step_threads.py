"""The threads of a step (ngcryo.threads) change the order of sums only: a run under
NGSolve's TaskManager repeats the serial run to round-off, and the BLAS pools are held at
one thread inside a step and given back after it."""

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from ngcryo import Simulation, threads
from ngcryo.cases import case1


def _run(monkeypatch, threaded: bool):
    monkeypatch.setattr(threads, "THREADED_NDOF", -1 if threaded else 1 << 62)
    sim = Simulation(case1(n=16, grading=1.5, end_time=0.3, quarter=True).scene)
    out = [(info.time, float(np.max(sim.store.gf["d"].vec.FV().NumPy())))
           for info in sim.steps()]
    assert sim.threaded is threaded
    return out


def test_taskmanager_run_repeats_the_serial_run(monkeypatch):
    import ngsolve

    old = ngsolve.GetNumThreads()
    ngsolve.SetNumThreads(2)
    try:
        serial = _run(monkeypatch, False)
        threaded = _run(monkeypatch, True)
    finally:
        ngsolve.SetNumThreads(old)
    assert len(serial) == len(threaded)
    assert np.allclose(serial, threaded, rtol=1e-9, atol=0)
    assert serial[-1][1] > 1e-3  # (there is damage to compare)


def _blas_threads():
    return {lib["filepath"]: lib["num_threads"] for lib in threadpool_info()
            if lib["user_api"] == "blas"}


def test_blas_pools_are_one_thread_inside_a_step_and_restored_after(monkeypatch):
    before = _blas_threads()
    assert before, "no BLAS library loaded with NGSolve"
    with threads.step_threads(0):
        inside = _blas_threads()
    assert set(inside.values()) == {1}
    assert _blas_threads() == before
    monkeypatch.setattr(threads, "LIMIT_BLAS", False)
    with threads.step_threads(0):
        assert _blas_threads() == before


@pytest.mark.parametrize("ndof, threaded", [(threads.THREADED_NDOF, False),
                                             (threads.THREADED_NDOF + 1, True)])
def test_taskmanager_only_above_the_threshold(monkeypatch, ndof, threaded):
    entered = []
    monkeypatch.setattr(threads, "TaskManager", lambda: _Recorder(entered))
    with threads.step_threads(ndof):
        pass
    assert entered == ([True] if threaded else [])


class _Recorder:
    def __init__(self, log):
        self.log = log

    def __enter__(self):
        self.log.append(True)

    def __exit__(self, *exc):
        return False
