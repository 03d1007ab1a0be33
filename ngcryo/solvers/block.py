"""A block: the fields solved together by one Newton iteration, in one compound space.

Any grouping of fields works: the paper's monolithic (u, p, T, phi), (T, phi) together,
each field alone. A block whose single field has an incremental potential is assembled as
an NGSolve ``Variation`` of that energy (symmetric tangent, LDL^T); otherwise each field
contributes its residual -- the derivative of its energy with respect to its own symbols
(``CF.Diff``), or its residual form -- and NGSolve linearizes the sum.
"""

from __future__ import annotations

import time

import numpy as np
from ngsolve import BilinearForm, CoefficientFunction, FESpace, GridFunction, Variation

from ..compiling import compiled
from ..parallel import is_parallel
from ..physics.base import Context
from ..store import FieldStore
from .newton import (ITERATIVE_SOLVERS, NewtonOptions, NewtonReport, matching_available,
                     newton_solve)

__all__ = ["Block", "DirichletBC", "available_inverse"]

_PARDISO = None


def available_inverse(symmetric: bool, dim: int = 2, parallel: bool = False) -> str:
    """Direct solver for a block (a key of ``newton.DIRECT_SOLVERS``): pardiso when MKL is
    loadable (``pardiso-symmetric`` for a symmetric form; on a 3D mesh (``dim`` 3)
    ``pardiso-matching``, whose scaling and weighted matching keep the 3D u--p tangent's
    pivots unperturbed, where NGSolve's MKL wrapper allows it), else sparsecholesky
    (symmetric) or umfpack."""
    global _PARDISO
    if parallel:  # a distributed mesh (MPI): gathered to rank 0 and factorized there
        return "masterinverse"
    if _PARDISO is None:
        try:
            from ngsolve import H1, BilinearForm as _BF, dx
            from ngsolve.meshes import Make1DMesh
            from pyngcore import Flags

            V = H1(Make1DMesh(2), order=1)
            u, v = V.TnT()
            a = _BF(u * v * dx).Assemble()
            a.mat.Inverse(V.FreeDofs(), inverse="pardiso", flags=Flags())
            _PARDISO = True
        except Exception:  # mkl not installed (NGSolve cannot load pardiso), or an NGSolve
            # without Inverse(..., flags=): DIRECT_SOLVERS' flags could not be passed
            _PARDISO = False
    if symmetric:
        if _PARDISO and dim == 3 and matching_available():
            return "pardiso-matching"
        return "pardiso-symmetric" if _PARDISO else "sparsecholesky"
    return "pardiso" if _PARDISO else "umfpack"


class DirichletBC:
    """Prescribed value of ``symbol`` (component ``component`` for vectors) on ``region``.

    ``value`` is a number, a CoefficientFunction, or a callable ``value(t)`` returning one.
    """

    def __init__(self, symbol: str, region: str, value, component: int | None = None):
        self.symbol, self.region, self.value, self.component = symbol, region, value, component

    @property
    def time_dependent(self) -> bool:
        """True for ``value(t)``; a CoefficientFunction is callable (on mesh points) but fixed."""
        return callable(self.value) and not isinstance(self.value, CoefficientFunction)

    def evaluate(self, t: float):
        """The boundary value at time t (a number or a CoefficientFunction)."""
        return self.value(t) if self.time_dependent else self.value


class Block:
    """Fields solved together; ``solve()`` runs Newton and writes back to the store."""

    def __init__(self, fields, store: FieldStore, ctx: Context, bcs=(), fixed_dofs=None,
                 options: NewtonOptions | None = None, compile: str = "fast"):
        self.fields = list(fields)
        self.store, self.ctx = store, ctx
        self.name = "+".join(f.name for f in self.fields)
        self.wall = 0.0  # seconds spent in solve(), hooks included, over the whole run
        self.symbols = [s for f in self.fields for s in f.symbols]
        self.options = options or NewtonOptions()
        spaces = [store.spaces[s] for s in self.symbols]
        self.fes = spaces[0] if len(spaces) == 1 else FESpace(spaces)
        trial, test = self.fes.TrialFunction(), self.fes.TestFunction()
        if len(spaces) == 1:
            trial, test = (trial,), (test,)
        trials = dict(zip(self.symbols, trial))
        tests = dict(zip(self.symbols, test))
        offsets = np.cumsum([0] + [V.ndof for V in spaces])
        self.ranges = [slice(int(offsets[i]), int(offsets[i + 1])) for i in range(len(spaces))]

        # each field sees its own symbols and those it declares it reads (Field.reads)
        states = [(store.state(trials, field=f), store.state(old=True, field=f))
                  for f in self.fields]
        terms = (self.fields[0].energy_terms(*states[0], ctx) if len(self.fields) == 1
                 else None)
        self.symmetric = terms is not None
        self.a = BilinearForm(self.fes, symmetric=self.symmetric)
        if terms is not None:
            self.a += Variation(_integrals(terms, compile))
        else:
            for f, (state, old) in zip(self.fields, states):
                self.a += _integrals(f.residual_terms(state, tests, old, ctx), compile)
        # the linear solver of the tangent systems (NewtonOptions.linear_solver)
        self.inverse = available_inverse(self.symmetric, ctx.mesh.dim,
                                         is_parallel(ctx.mesh))
        choice = self.options.linear_solver
        if choice.startswith("cg-") and not self.symmetric:
            raise ValueError(f"NewtonOptions.linear_solver = {choice!r} for block "
                             f"{self.name!r}: its tangent is not symmetric; use "
                             "'gmres-jacobi' or 'direct'")
        if choice in ITERATIVE_SOLVERS:
            self.inverse = choice
        self.preconditioner = None
        if choice.endswith("-bddc"):
            from ngsolve import Preconditioner

            # registered before the first assembly, it follows AssembleLinearization. NB:
            # built on the space's own free dofs, not the block's (pins are not excluded)
            self.preconditioner = Preconditioner(self.a, "bddc")

        self.freedofs = self.fes.FreeDofs()
        for s, dofs in (fixed_dofs or {}).items():
            if s in self.symbols:
                base = self.ranges[self.symbols.index(s)].start
                for dof in dofs:
                    self.freedofs.Clear(base + dof)
        self.bcs = [bc for bc in bcs if bc.symbol in self.symbols]
        self._bc_masks = [self._mask(bc) for bc in self.bcs]
        self._bc_work = {s: GridFunction(store.spaces[s]) for s in {bc.symbol for bc in self.bcs}}
        self._bc_fixed: dict = {}  # index of a time-independent BC -> its values on its dofs
        self.gf = GridFunction(self.fes)
        self.reference_norms = None
        self.last_report = NewtonReport()
        self.solver_cache: dict = {}
        # initial guess of a step's first pass, set by the caller: predictor() writes it
        # to the store, only when the block is really solved (not skipped by its fields)
        self.predictor = None

    def _component(self, symbol_index: int):
        return self.gf.components[symbol_index] if len(self.symbols) > 1 else self.gf

    def _mask(self, bc: DirichletBC) -> np.ndarray:
        V = self.store.spaces[bc.symbol]
        region = self.ctx.mesh.Boundaries(bc.region)
        dofs = np.array(list(V.GetDofs(region)), dtype=bool)
        if bc.component is not None:
            n = V.ndof // self.ctx.mesh.dim
            comp = np.zeros(V.ndof, dtype=bool)
            comp[bc.component * n:(bc.component + 1) * n] = True
            dofs &= comp
        return dofs

    def dirichlet_target(self, t: float):
        """Wanted block vector on the constrained dofs at time t (None if no BCs)."""
        if not self.bcs:
            return None
        target = self.gf.vec.FV().NumPy().copy()
        for k, (bc, mask) in enumerate(zip(self.bcs, self._bc_masks)):
            values = self._bc_fixed.get(k)
            if values is None:
                work = self._bc_work[bc.symbol]  # only its masked dofs are read below
                value = bc.evaluate(t)
                if bc.component is not None:
                    vec = [0.0] * self.ctx.mesh.dim
                    vec[bc.component] = value
                    value = CoefficientFunction(tuple(vec))
                work.Set(value, definedon=self.ctx.mesh.Boundaries(bc.region))
                values = work.vec.FV().NumPy()[mask].copy()
                if not bc.time_dependent:  # the same at every solve (a boundary Set costs
                    self._bc_fixed[k] = values  # ~25 ms at 200^2, once per (T, phi) substep)
            rg = self.ranges[self.symbols.index(bc.symbol)]
            target[rg][mask] = values
        return target

    def load(self) -> None:
        for i, s in enumerate(self.symbols):
            self._component(i).vec.data = self.store.gf[s].vec

    def unload(self) -> None:
        for i, s in enumerate(self.symbols):
            self.store.gf[s].vec.data = self._component(i).vec

    def refresh_tangent(self) -> None:
        """Make the next solve start from a freshly assembled and factorized tangent (the
        direct solver's symbolic analysis is kept and reused)."""
        self.solver_cache["stale"] = True

    def solve(self, t: float, first_pass: bool) -> NewtonReport:
        """Newton on this block at time t; the result is written to the store. Its wall
        time, hooks (the damage history's update) included, is added to ``wall``."""
        start = time.perf_counter()
        try:
            return self._solve(t, first_pass)
        finally:
            self.wall += time.perf_counter() - start

    def _solve(self, t: float, first_pass: bool) -> NewtonReport:
        needed = [f.before_solve(self.store, self.ctx) for f in self.fields]
        if not any(needed):
            self.last_report = NewtonReport()
            return self.last_report
        if first_pass and self.predictor is not None:
            self.predictor()
        self.load()
        scales = [self.store.owner[s].scale(s, self.ctx) for s in self.symbols]
        if self.preconditioner is not None:  # (a checkpoint's load clears the cache)
            self.solver_cache["preconditioner"] = self.preconditioner
        report = newton_solve(self.a, self.gf, self.freedofs, self.ranges, scales,
                              self.inverse, self.options, self.dirichlet_target(t), self.name,
                              None if first_pass else self.reference_norms, self.solver_cache)
        # later passes of the step converge relative to the largest residual per symbol
        # that this block has had in the step (not to their own, smaller first residual:
        # a pass that only follows a small change of d need not reduce it 1/rtol-fold)
        largest = [max(column) for column in zip(*report.residuals)]
        if first_pass or self.reference_norms is None:
            self.reference_norms = largest
        else:
            self.reference_norms = [max(a, b) for a, b in zip(self.reference_norms, largest)]
        self.unload()
        for f in self.fields:
            f.after_solve(self.store, self.ctx)
        self.last_report = report
        return report


def _integrals(terms: dict, compile: str):
    """Sum of ``density * measure`` over named terms, each density compiled by ``compile``
    (:func:`ngcryo.compiling.compiled`: ``"none"``, ``"fast"`` or ``"real"``)."""
    total = None
    for density, measure in terms.values():
        integral = compiled(density, compile) * measure
        total = integral if total is None else total + integral
    return total
