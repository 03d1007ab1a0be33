"""The staggered (operator-split) scheme of paper §4.1, as a generic loop over blocks.

Each pass solves the blocks in order; every block reads the newest values of the others
from the field store. The pass is repeated until the fields that the *first* block consumed
from later blocks stop changing: for the paper's grouping [(u, p, T, phi), (d)] that is the
damage field, and the test is the paper's one -- the relative L2 change of d between passes
below ``rel_tol`` = 1e-4 (with ``abs_tol`` guarding fields that are still zero). With a
single block the pass is exact and done once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ngsolve import GridFunction, Integrate, InnerProduct

from ..errors import ConvergenceError
from .options_check import require_bool, require_int, require_number

__all__ = ["StaggeredOptions", "StaggeredScheme", "StepReport", "staggered_converged"]


@dataclass(frozen=True)
class StaggeredOptions:
    """Controls of the staggered loop (RACCOON/MOOSE names).

    ``contraction_estimate``: also accept a pass whose *estimated distance to the fixed
    point* is below ``rel_tol`` -- rho / (1 - rho) times its change, rho = change / the
    previous pass's change, the a-posteriori bound of a linear contraction (exact for a
    scalar one), used only while rho < 1/2 -- rather than waiting for the change itself to
    fall below it (:func:`staggered_converged`). Default False (the paper's test on the
    change)."""

    max_its: int = 50
    rel_tol: float = 1e-4
    abs_tol: float = 1e-10
    accept_on_max: bool = False
    contraction_estimate: bool = False

    def __post_init__(self):
        require_int(self, "max_its", 1)
        require_number(self, "rel_tol", 0.0, 1.0)
        require_number(self, "abs_tol", 0.0, closed_lo=True)
        require_bool(self, "accept_on_max")
        require_bool(self, "contraction_estimate")


#: largest pass-to-pass contraction rate for which the estimate is trusted
MAX_CONTRACTION = 0.5


def staggered_converged(changes, rel_tol: float, contraction_estimate: bool = False) -> bool:
    """True when the last staggered pass is accepted: its relative change is at most
    ``rel_tol``, or (``contraction_estimate``) rho / (1 - rho) * change is, with rho the
    ratio of the last two changes below ``MAX_CONTRACTION``."""
    change = changes[-1]
    if change <= rel_tol:
        return True
    if not contraction_estimate or len(changes) < 2 or changes[-2] <= 0.0:
        return False
    rho = change / changes[-2]
    return rho < MAX_CONTRACTION and rho / (1.0 - rho) * change <= rel_tol


@dataclass
class StepReport:
    """What one time step cost: staggered passes, Newton iterations and factorizations;
    accepted (T, phi) substeps and the failed ones (``substep_retries``: cut back and redone,
    in all attempts of the step); ``block_factorizations``: the factorizations per block
    (of the accepted attempt, like the Newton counts); ``block_lagged_solves``: per block, the
    fresh tangents solved by GMRes on a kept factorization (NewtonOptions.linear_solver
    ``"direct-gmres"``) instead of refactorized; ``block_wall``: seconds in each
    block's solves, in all attempts of the step (set by ``Simulation.steps``)."""

    passes: int = 0
    converged: bool = True
    newton_iterations: dict = field(default_factory=dict)
    factorizations: int = 0
    changes: list = field(default_factory=list)
    substeps: int = 0
    substep_retries: int = 0
    block_factorizations: dict = field(default_factory=dict)
    block_lagged_solves: dict = field(default_factory=dict)
    block_wall: dict = field(default_factory=dict)


class StaggeredScheme:
    """Solve one time step by passes over ``blocks`` until the coupling is consistent."""

    def __init__(self, blocks, store, options: StaggeredOptions | None = None, monitor=None):
        self.blocks = list(blocks)
        self.store = store
        self.options = options or StaggeredOptions()
        if monitor is None:  # fields the first block consumed from later blocks
            monitor = [s for b in self.blocks[1:] for s in b.symbols]
        self.monitor = list(monitor)
        self._norm = {s: _l2_norm_cf(store.gf[s]) for s in self.monitor}
        self._prev = {s: GridFunction(store.spaces[s]) for s in self.monitor}
        self._diff = {s: _l2_norm_cf(store.gf[s] - self._prev[s]) for s in self.monitor}
        self._mesh = store.mesh

    def solve_step(self, t: float, start: int = 0) -> StepReport:
        """Passes over ``blocks[start:]`` until the monitored fields stop changing."""
        report = StepReport()
        blocks = self.blocks[start:]
        for s in self.monitor:  # pass 1 is compared with the start of the step
            self._prev[s].vec.data = self.store.gf[s].vec
        for k in range(self.options.max_its):
            for block in blocks:
                r = block.solve(t, first_pass=(k == 0))
                report.newton_iterations[block.name] = (
                    report.newton_iterations.get(block.name, 0) + r.iterations)
                report.factorizations += r.factorizations
                report.block_factorizations[block.name] = (
                    report.block_factorizations.get(block.name, 0) + r.factorizations)
                if r.lagged_solves:
                    report.block_lagged_solves[block.name] = (
                        report.block_lagged_solves.get(block.name, 0) + r.lagged_solves)
            report.passes = k + 1
            if len(blocks) == 1:
                return report
            report.changes.append(self.change())
            if staggered_converged(report.changes, self.options.rel_tol,
                                   self.options.contraction_estimate):
                return report
            for s in self.monitor:
                self._prev[s].vec.data = self.store.gf[s].vec
        if self.options.accept_on_max:
            report.converged = False
            return report
        raise ConvergenceError(
            f"staggered scheme: relative change {report.changes[-1]:.3e} of "
            f"{self.monitor} still above rel_tol = {self.options.rel_tol:g} after "
            f"{self.options.max_its} passes (changes: "
            + ", ".join(f"{c:.2e}" for c in report.changes[-5:]) + ")",
            "staggered", report.changes)

    def change(self) -> float:
        """Largest relative L2 change of the monitored fields since the previous pass."""
        worst = 0.0
        for s in self.monitor:
            diff = _integrate_sqrt(self._diff[s], self._mesh)
            size = _integrate_sqrt(self._norm[s], self._mesh)
            if diff <= self.options.abs_tol:
                continue
            worst = max(worst, diff / max(size, self.options.abs_tol))
        return worst


def _l2_norm_cf(cf):
    return InnerProduct(cf, cf)


def _integrate_sqrt(cf, mesh) -> float:
    return float(Integrate(cf, mesh)) ** 0.5
