"""Damped Newton for one block, with Dirichlet lifting, NaN-safe backtracking and a report.

The tangent comes from NGSolve (``AssembleLinearization`` of a ``Variation`` energy or of a
residual form); nothing here knows the physics. Conventions:

* Dirichlet data are imposed by *lifting*: the first correction carries the Dirichlet
  increment on the boundary dofs and the tangent's response to it in the interior, so that a
  large boundary step does not invert the boundary elements.
* The residual of ``Apply`` contains the Dirichlet rows; norms use the free dofs only.
* Every fresh factorization is checked on the system it solves (one matrix-vector
  product): a solve whose relative residual exceeds ``SOLVE_TOLERANCE`` is redone with a
  new factorization when it came from a refactorization in place (``Update()``), and
  otherwise with the solver of ``FALLBACK_SOLVERS``, kept for the block's later solves.
  Pardiso's symmetric-indefinite LDL^T perturbs the tiny pivots of the pressure rows of a
  millimetre-size 3D u--p tangent (p--p block ~h^3/K against ~mu h for u): its solutions
  are wrong by 10-50 % and Newton crawls at a linear rate that no time step cures. With
  MKL's scaling and symmetric weighted matching (``pardiso-matching``, the solver of a
  symmetric block on a 3D mesh) it perturbs none and solves as exactly as sparsecholesky.
* Convergence per symbol: ``|r_s| <= rtol |r_s^0|`` or ``max |du_s| <= xtol * scale_s``,
  where ``r_s^0`` is the largest residual of the symbol in this solve (usually the first) and ``scale_s`` the symbol's typical
  magnitude (T_m for temperature, 1 for phase fields, the body size for displacement).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConvergenceError
from ..parallel import gany, gmax, gsum, is_parallel, master_mask
from .options_check import require_bool, require_choice, require_int, require_number

__all__ = ["NewtonOptions", "NewtonReport", "newton_solve"]


log = logging.getLogger("ngcryo")

#: largest relative residual |A x - b| / |b| (free dofs) of a fresh factorization's solve;
#: the exact direct solvers leave 1e-10..3e-7 on the cases' tangents, pardiso's perturbed
#: symmetric-indefinite factorization of a 3D u--p tangent 0.2
SOLVE_TOLERANCE = 1e-4
#: direct solver -> the solver used instead when its solve misses SOLVE_TOLERANCE
FALLBACK_SOLVERS = {"pardiso-symmetric": "sparsecholesky",
                    "pardiso-matching": "sparsecholesky", "pardiso": "umfpack",
                    "sparsecholesky": "umfpack", "cg-jacobi": "sparsecholesky",
                    "gmres-jacobi": "umfpack"}

#: what a fresh Newton step must decrease (NewtonOptions.monotonicity)
MONOTONICITY_TESTS = ("residual", "correction")

#: NewtonOptions.linear_solver: ``"direct"`` (the block's direct solver, ``DIRECT_SOLVERS``
#: via ``block.available_inverse``), ``"direct-gmres"`` (the same, with a fresh tangent
#: solved first by GMRes preconditioned by the kept factorization, :class:`LaggedInverse`)
#: or a Krylov method preconditioned by the tangent's diagonal or by NGSolve's BDDC
#: (``ITERATIVE_SOLVERS``; the parallel solvers of a distributed mesh, docs/parallel.md)
LINEAR_SOLVERS = ("direct", "direct-gmres", "cg-jacobi", "gmres-jacobi", "cg-bddc",
                  "gmres-bddc")


@dataclass(frozen=True)
class NewtonOptions:
    """Controls of :func:`newton_solve` (MOOSE-like names).

    ``rtol``/``xtol``: per-symbol residual reduction / increment tests (module docstring);
    ``max_backtracks``: halvings of a fresh Newton step; ``max_growth``: largest residual
    growth of a full fresh step (1 = monotone); ``first_step_growth``: the same for the
    first full step of a time step (a solve without ``reference_norms``), fresh or with a
    kept factorization -- the linear response to the step's load increment, which moves the
    residual from one equation to another (None: as the later steps);
    ``reuse_factorization``: modified Newton --
    a kept factorization's step is taken while it decreases the residual, and the tangent is
    refactorized after any step that contracted it by less than ``max_chord_rate``.

    ``linear_solver``: how the tangent systems are solved (``LINEAR_SOLVERS``):
    ``"direct"`` (default) factorizes them (pardiso, sparsecholesky or umfpack);
    ``"cg-jacobi"`` (symmetric positive definite blocks: damage) and ``"gmres-jacobi"``
    solve them by CG or GMRes preconditioned by the tangent's diagonal to the relative
    residual ``KRYLOV_TOLERANCE``, a solve that misses ``SOLVE_TOLERANCE`` falling back to
    a direct solver (``FALLBACK_SOLVERS``); ``"cg-bddc"`` and ``"gmres-bddc"`` the same
    with NGSolve's BDDC preconditioner registered on the block's form (no fallback in
    serial; on a distributed mesh every fallback is ``masterinverse``). On the 3D kidney
    solid the thermal+freezing and damage tangents are mass-dominated and converge in a
    few tens of iterations at a fraction of a factorization's time; the u--p saddle point
    does not (benchmarks/RESULTS.md, "solvers-3d").

    ``"direct-gmres"``: the block's direct solver, but a fresh tangent, once a factorization
    of an earlier one is kept, is solved by GMRes preconditioned by that factorization
    (:class:`LaggedInverse`: a few back-solves instead of a refactorization, to
    ``LAGGED_TOLERANCE``); only a solve that misses ``SOLVE_TOLERANCE`` within
    ``LAGGED_MAXITER`` iterations refactorizes the tangent (``Update()``), which is then
    kept, and a solve that took more than ``LAGGED_REFRESH`` iterations makes the next
    fresh tangent refactorized. For the 3D u--p saddle point, whose
    refactorization costs ~100 back-solves (benchmarks/RESULTS.md, "kidney-3d").

    ``monotonicity``: what a fresh Newton step must decrease. ``"residual"`` (default): the
    residual norms, as above. ``"correction"``: the affine-covariant restricted natural
    monotonicity test of Deuflhard (Newton Methods for Nonlinear Problems, 2004, §3.3,
    NLEQ-ERR): the simplified correction ``J^-1 F(x + alpha dx)`` (one back-solve with
    the step's own factorization, reused as the next step's correction when the
    factorization is kept) shorter than ``dx`` by ``1 - alpha/4`` in the symbols' scaled
    norm -- or the residual test passes. Unlike a residual norm it does not depend on how
    the equations are scaled against each other, so the full Newton step of a
    saddle-point (u, p) block is taken where it converges although it raises the force
    residual (Case IV: the monotone residual test cut it to 1/8 for ~10 iterations per
    step); the residual test stays as the alternative because the natural test alone
    stalled where it did not (a locking displacement formulation at K = 1e4 mu,
    tests/test_stability.py). A kept factorization's step
    is still judged by the residual: its contraction there is the faster test of when to
    refactorize (the correction norm contracts ~0.2 per chord step where the residual
    contracts ~0.03, Case I 24^2).
    """

    max_its: int = 25
    rtol: float = 1e-9
    xtol: float = 1e-9
    max_backtracks: int = 8
    max_growth: float = 10.0
    first_step_growth: float | None = None
    reuse_factorization: bool = True
    max_chord_rate: float = 0.25
    monotonicity: str = "residual"
    linear_solver: str = "direct"

    def __post_init__(self):
        for name in ("max_its", "max_backtracks"):
            require_int(self, name, 1)
        for name in ("rtol", "xtol", "max_chord_rate"):
            require_number(self, name, 0.0, 1.0)
        require_number(self, "max_growth", 0.0)
        if self.first_step_growth is not None:
            require_number(self, "first_step_growth", 0.0)
        require_bool(self, "reuse_factorization")
        require_choice(self, "monotonicity", MONOTONICITY_TESTS)
        require_choice(self, "linear_solver", LINEAR_SOLVERS)


@dataclass
class NewtonReport:
    """What one solve did: iterations, factorizations, residual norms per iteration."""

    iterations: int = 0
    factorizations: int = 0
    #: fresh tangents solved by GMRes on a kept factorization (``"direct-gmres"``)
    lagged_solves: int = 0
    residuals: list = field(default_factory=list)


class _Dofs:
    """How this rank reads a block's vectors. Serial: the local entries as they are. MPI
    (a distributed mesh): the cumulated values (a distributed vector, e.g. a residual of
    ``Apply``, is cumulated into a work copy), sums over the ranks counting each shared dof
    once (its master's mask), maxima over the ranks."""

    def __init__(self, gf):
        self.mesh = gf.space.mesh
        self.parallel = is_parallel(self.mesh)
        self.master = master_mask(gf.space) if self.parallel else None
        self.work = gf.vec.CreateVector() if self.parallel else None

    def values(self, vec):
        """numpy array of the consistent values of ``vec`` (a view in serial)."""
        if not self.parallel:
            return vec.FV().NumPy()
        from ngsolve.la import PARALLEL_STATUS

        if vec.GetParallelStatus() != PARALLEL_STATUS.DISTRIBUTED:
            return vec.FV().NumPy()
        self.work.data = vec
        self.work.Cumulate()
        return self.work.FV().NumPy()

    def sum(self, x):
        return gsum(self.mesh, x) if self.parallel else x

    def max(self, x: float) -> float:
        return gmax(self.mesh, x) if self.parallel else x


def _set_cumulated(vec) -> None:
    """Mark a parallel vector whose entries were written from numpy (consistent on every
    rank) as cumulated; nothing in serial."""
    from ngsolve.la import PARALLEL_STATUS

    if vec.GetParallelStatus() != PARALLEL_STATUS.NOT_PARALLEL:
        vec.SetParallelStatus(PARALLEL_STATUS.CUMULATED)


def _norm_selectors(free, ranges, master=None):
    """Per symbol, what :func:`_norms` reads: its slice of the dof vector, and a 0/1 mask of
    its free entries unless all are free (a slice is a view: no copy). MPI: the mask also
    keeps only the dofs this rank is master of (each shared dof counted once)."""
    out = []
    for rg in ranges:
        f = free[rg]
        if master is not None:
            out.append((rg, f.astype(float) * master[rg]))
        else:
            out.append((rg, None if f.all() else f.astype(float)))
    return out


def _norms(vec_np, selectors, dofs=None):
    """Euclidean norm of the free entries of each symbol (``selectors``: from
    :func:`_norm_selectors`). 4 ms -> 1 ms per symbol at 362k dofs against fancy indexing.
    MPI (``dofs``): of the global vector (one reduction for all symbols)."""
    out = []
    for rg, mask in selectors:
        v = vec_np[rg] if mask is None else vec_np[rg] * mask
        out.append(float(np.dot(v, v)))
    if dofs is not None and dofs.parallel:
        out = list(dofs.sum(np.array(out)))
    return [math.sqrt(float(s)) for s in out]


def _solve_error(mat, rhs, solution, sign, free, work, dofs=None) -> float:
    """|A (sign x) - b| / |b| on the free dofs: how well a direct solve did (0 for b = 0)."""
    work.data = mat * solution
    work.data *= sign
    work.data -= rhs
    if dofs is not None and dofs.parallel:
        mask = free * dofs.master
        b = dofs.values(rhs) * mask
        bb = float(np.dot(b, b))
        e = dofs.values(work) * mask
        bb, ee = dofs.sum(np.array([bb, float(np.dot(e, e))]))
        return 0.0 if bb == 0.0 else math.sqrt(ee / bb)
    b = rhs.FV().NumPy()[free]
    b_norm = float(np.linalg.norm(b))
    if b_norm == 0.0:
        return 0.0
    return float(np.linalg.norm(work.FV().NumPy()[free])) / b_norm


def _scaled_norm(vec_np, ranges, scales, dofs=None) -> float:
    """sqrt(sum_s (|x_s|_2 / scale_s)^2): a dof vector's length in the symbols' units."""
    if dofs is not None and dofs.parallel:
        sq = dofs.sum(np.array([float(np.dot(vec_np[rg] * dofs.master[rg], vec_np[rg]))
                                for rg in ranges]))
        return math.sqrt(sum((float(s) ** 0.5 / sc) ** 2 for s, sc in zip(sq, scales)))
    return math.sqrt(sum((float(np.dot(vec_np[rg], vec_np[rg])) ** 0.5 / sc) ** 2
                         for rg, sc in zip(ranges, scales)))


def newton_solve(a, gf, freedofs, ranges, scales, inverse, options: NewtonOptions,
                 dirichlet_target=None, name="block", reference_norms=None, cache=None):
    """Solve ``a(gf) = 0`` on the free dofs; ``gf`` holds the initial guess.

    Args:
        a: NGSolve BilinearForm (residual or Variation form).
        gf: GridFunction of the block's space (updated in place).
        freedofs: BitArray of free dofs.
        ranges: list of slices, one per symbol, into the block's dof vector.
        scales: typical magnitude per symbol (for the increment test).
        inverse: linear solver, a key of ``DIRECT_SOLVERS`` or ``ITERATIVE_SOLVERS``.
        dirichlet_target: numpy array with the wanted values on the non-free dofs, or None.
        reference_norms: residual norms per symbol that count as "the first residual" (the
            block's largest so far in this step, from the earlier staggered passes); a
            residual already ``rtol`` below them is accepted without any factorization.
        cache: dict kept by the caller between solves; the direct solver's ordering and
            symbolic factorization are made once and reused (``Inverse.Update()``).
            ``cache["stale"] = True`` makes the first iteration refactorize (the kept
            factorization is then only updated, not used as a chord tangent).
    Returns:
        NewtonReport. Raises ConvergenceError with the residual history on failure.
    """
    w = gf.vec
    r = w.CreateVector()
    du = w.CreateVector()
    w_trial = w.CreateVector()
    r_at_w = w.CreateVector()
    check = w.CreateVector()  # A x - b of a fresh factorization's solve
    free = cache.get("free") if cache is not None else None
    if free is None:
        free = np.array(list(freedofs), dtype=bool)
        if cache is not None:
            cache["free"] = free
    dofs = cache.get("dofs") if cache is not None else None
    if dofs is None:
        dofs = _Dofs(gf)
        if cache is not None:
            cache["dofs"] = dofs
    selectors = cache.get("norm_selectors") if cache is not None else None
    if selectors is None:
        selectors = _norm_selectors(free, ranges, dofs.master)
        if cache is not None:
            cache["norm_selectors"] = selectors
    report = NewtonReport()

    if dirichlet_target is not None:
        lift = np.where(free, 0.0, dirichlet_target - w.FV().NumPy())
        lifting = gany(dofs.mesh, np.any(lift != 0.0)) if dofs.parallel else np.any(lift != 0.0)
    else:
        lifting = False

    a.Apply(w, r)
    norms0 = None
    # modified Newton: keep the last factorization (across iterations and solves) while it
    # contracts the residual fast enough; refactorize the current tangent otherwise
    reuse = options.reuse_factorization and cache is not None
    # "direct-gmres": a fresh tangent is solved on the kept factorization by GMRes first
    lag = options.linear_solver == "direct-gmres" and cache is not None
    # (always tried when kept: the choice must not depend on timings, so that a run's iterates
    # depend only on its state -- the contraction test below drops a stale factorization)
    stale = cache.pop("stale", False) if cache is not None else False
    fresh_needed = stale or not (reuse and cache.get("inverse") is not None)
    first_step = reference_norms is None  # the time step's first (see first_step_growth)
    by_correction = options.monotonicity == "correction"
    if by_correction:
        correction = w.CreateVector()  # the simplified correction J^-1 F(trial)
    kept_correction = False  # correction = inv * r at the current w, with the kept inv
    for it in range(options.max_its):
        rn = dofs.values(r)
        norms = _norms(rn, selectors, dofs)
        report.residuals.append(norms)
        if not all(math.isfinite(n) for n in norms):
            raise ConvergenceError(f"Newton ({name}): non-finite residual at iteration {it}: "
                                   f"{norms}", name, report.residuals)
        if norms0 is None:
            norms0 = norms if reference_norms is None else [
                max(n, n_ref) for n, n_ref in zip(norms, reference_norms)]
            may_stop = reference_norms is not None
        else:
            # relative to the largest residual of the solve: a symbol whose first residual
            # is round-off (e.g. the displacement of an isotropic eigenstrain at F = I, before
            # the pressure is solved) is measured against the residual it really has
            norms0 = [max(n, n0) for n, n0 in zip(norms, norms0)]
            may_stop = True
        if may_stop and not lifting and all(n <= options.rtol * n0 or n == 0.0
                                            for n, n0 in zip(norms, norms0)):
            report.iterations = it
            return report

        fresh = fresh_needed
        # a symbol whose residual starts at round-off (Case IV: u at F = I before p is
        # solved) makes any step look like an increase: the first fresh step is then taken
        scaled = [sc * n for sc, n in zip(scales, norms)]
        first_fresh = (fresh and report.factorizations == 0 and reference_norms is None
                       and len(scaled) > 1 and min(scaled) <= 1e-10 * max(scaled))
        if fresh:
            r_at_w.data = r  # the rhs again if the solve must be redone (below)
        renew = False  # a new factorization instead of the kept one's Update()
        lagged = False  # this fresh tangent solved by GMRes on the kept factorization
        assembled = False  # this fresh tangent already assembled (by a lagged attempt)
        while True:
            if fresh:
                inverse = cache.get("fallback", inverse) if cache is not None else inverse
                kept = cache.get("inverse") if cache is not None else None
                if lag and not assembled and kept is not None and not renew \
                        and not cache.pop("refresh", False):
                    a.AssembleLinearization(w)
                    inv = LaggedInverse(a.mat, freedofs, kept)
                    lagged = assembled = updated = True
                    report.lagged_solves += 1
                else:
                    inv = _factorize(a, w, freedofs, inverse, cache, renew, assembled)
                    updated = inv is kept  # refactorized in place (Update())
                    lagged = False
                    report.factorizations += 1
            else:
                inv = cache["inverse"]
            if lifting:
                du.FV().NumPy()[:] = lift
                _set_cumulated(du)
                r.data += a.mat * du  # linearized residual at w + lift
                w_trial.data = inv * r
                du.FV().NumPy()[:] = lift - dofs.values(w_trial)
                _set_cumulated(du)
            elif kept_correction and not fresh:  # computed by the last step's test
                du.data = -1.0 * correction
            else:
                du.data = inv * r
                du.data *= -1.0
            if not fresh:
                break
            # the solve of a fresh factorization: rhs r, solution w_trial (lifting) or -du
            error = _solve_error(a.mat, r, w_trial if lifting else du,
                                 1.0 if lifting else -1.0, free, check, dofs)
            if error <= SOLVE_TOLERANCE:
                if lagged and inv.iterations > LAGGED_REFRESH:  # the kept one has aged
                    cache["refresh"] = True
                break
            r.data = r_at_w
            if lagged:  # GMRes on the kept factorization missed: refactorize in place
                continue
            if updated:  # refactorized in place: try a new factorization first
                renew = True
                continue
            fallback = FALLBACK_SOLVERS.get(inverse)
            if dofs.parallel:  # MPI: the one direct solver of a distributed matrix
                fallback = None if inverse == "masterinverse" else "masterinverse"
            if fallback is None or cache is None:
                raise ConvergenceError(
                    f"Newton ({name}): the {inverse} solve of the tangent has relative "
                    f"residual {error:.3g} (> {SOLVE_TOLERANCE:g})", name, report.residuals)
            log.warning("%s: the %s solve of the tangent has relative residual %.3g "
                        "(> %g); using %s for this block", name, inverse, error,
                        SOLVE_TOLERANCE, fallback)
            cache["fallback"] = fallback
            cache.pop("inverse", None)
        first_lift = lifting
        kept_correction = have_correction = False
        dun = dofs.values(du)
        du_norm = _scaled_norm(dun, ranges, scales, dofs) if by_correction else 0.0
        small = fresh and all(dofs.max(float(np.max(np.abs(dun[rg]), initial=0.0)))
                              <= options.xtol * sc for rg, sc in zip(ranges, scales))
        merit = math.sqrt(sum(n * n for n in norms))
        # the residuals of different symbols carry different units; weighted by the symbols'
        # scales they become work-like and comparable (a full step that trades a large
        # pressure residual for a tiny force residual is a decrease)
        work = math.sqrt(sum((sc * n) ** 2 for sc, n in zip(scales, norms)))
        alpha = 1.0
        accepted = False
        load_step = first_step and options.first_step_growth is not None
        if not fresh:
            r_at_w.data = r  # restored if the stale step is refused
        for _ in range(options.max_backtracks if fresh else 1):
            w_trial.data = w + alpha * du
            a.Apply(w_trial, r)
            trial_norms = _norms(dofs.values(r), selectors, dofs)
            finite = all(math.isfinite(n) for n in trial_norms)
            trial_merit = math.sqrt(sum(n * n for n in trial_norms))
            trial_work = math.sqrt(sum((sc * n) ** 2 for sc, n in zip(scales, trial_norms)))
            natural = have_correction = False  # (NewtonOptions.monotonicity)
            if by_correction and fresh and finite and du_norm > 0.0:
                correction.data = inv * r
                have_correction = True
                theta = _scaled_norm(dofs.values(correction), ranges, scales,
                                     dofs) / du_norm
                natural = theta <= 1.0 - alpha / 4.0
            if load_step and alpha == 1.0:  # see NewtonOptions.first_step_growth
                factor = options.first_step_growth
            elif fresh:
                # non-monotone test: the full step may raise the residual up to
                # ``options.max_growth`` times (Newton through a hump of a non-convex
                # incremental potential); shorter steps must decrease it
                factor = options.max_growth if alpha == 1.0 else 1 - 1e-4 * alpha
            else:  # a stale tangent's step is kept if it decreases the residual; it is
                # refactorized after the step unless it contracted by max_chord_rate (below)
                factor = 1 - 1e-4
            decrease = natural or trial_merit <= factor * merit or trial_work <= factor * work
            # the first full step of a solve is the linear response to the step's load
            # increment (like the Dirichlet lifting): taken when finite if a symbol started
            # at round-off (see first_fresh)
            if finite and (decrease or small or (fresh and (first_lift or first_fresh))):
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            if not fresh:  # retry this iteration with the current tangent
                fresh_needed = True
                r.data = r_at_w
                report.residuals.pop()
                continue
            raise ConvergenceError(
                f"Newton ({name}): line search failed at iteration {it} "
                f"(residual per unknown {norms}, after {options.max_backtracks} halvings)",
                name, report.residuals)
        first_step = False
        if first_lift:  # a cut-back lifting step leaves part of the Dirichlet increment
            lift *= 1.0 - alpha
            lifting = bool(np.any(lift != 0.0))
            if dofs.parallel:
                lifting = gany(dofs.mesh, lifting)
        w.data = w_trial
        if small and alpha == 1.0:
            report.iterations = it + 1
            report.residuals.append(trial_norms)
            return report
        # keep the factorization only while it contracts well (or was just made)
        fresh_needed = not reuse or (
            not fresh and trial_merit > options.max_chord_rate * merit
            and trial_work > options.max_chord_rate * work)
        kept_correction = have_correction and not fresh_needed
    raise ConvergenceError(
        f"Newton ({name}): no convergence in {options.max_its} iterations; residual norms per "
        f"unknown, first {report.residuals[0]} last {report.residuals[-1]}",
        name, report.residuals)



#: direct solvers whose ``Update()`` refactorizes the changed values of the same matrix in
#: place, keeping the ordering and symbolic analysis: sparsecholesky, and pardiso (NGSolve's
#: MKL wrapper: numeric phase 22 only; 2.3x faster than a new inverse of the (T, phi)
#: tangent at 100^2; tests/test_newton.py checks the refactorized solve)
UPDATABLE = ("sparsecholesky", "pardiso", "pardiso-symmetric", "pardiso-matching")

#: NGSolve's name of each direct solver, and the flags of a new factorization. pardiso
#: (NGSolve's MKL wrapper): nested dissection (METIS) instead of minimum degree, and no
#: iterative refinement of each solve (the wrapper's default is up to 16 steps). (T, phi)
#: tangent at 200^2, 80,802 dofs: factor fill 17.7M -> 12.4M, Update 0.158 -> 0.102 s,
#: solve 0.067 -> 0.011 s, residual 2.4e-14. ``pardiso-symmetric``: the same on the lower
#: triangle of a symmetric form (its storage; without ``symmetric`` the wrapper would read
#: it as the whole matrix), symmetric-indefinite LDL^T with Bunch-Kaufman pivoting; against
#: sparsecholesky on the mechanics tangent at 200^2 (362,003 dofs): Update 1.73 -> 0.94 s,
#: solve 0.119 -> 0.087 s, first factorization 2.6 -> 3.3 s (benchmarks/RESULTS.md,
#: "linear-solvers"); tests/test_newton.py checks the solves. ``pardiso-matching``: the
#: same symmetric-indefinite LDL^T with MKL's scaling and symmetric weighted matching
#: (iparm[10] = iparm[12] = 1, MKL's setting for highly indefinite symmetric matrices;
#: ``_pardiso_matching_class``). On the 3D kidney solid's u--p tangent (first solve of the
#: first step, Case IV's data; 1 thread, medians of 3): at 2,020 tetrahedra (5,845 free
#: dofs) pardiso-symmetric perturbs 304 pivots and leaves the relative residual 0.99 --
#: iterative refinement (``refinement`` 4 or 16) and 100 GMRes iterations preconditioned
#: by that factorization do not reduce it -- while the matched factorization perturbs none:
#: residual 2.7e-7 (sparsecholesky 3e-7), factor 4 % larger; at 13,504 tetrahedra (47,815
#: free dofs) residual 1.2e-6 (pardiso-symmetric 1.57, sparsecholesky 1.3e-6), first
#: factorization 3.9 s, Update 2.5 s, solve 0.06 s against sparsecholesky's 11.2, 10.8,
#: 0.19 s (pardiso non-symmetric on the full matrix: 6.3, 3.8, 0.04 s, twice the fill).
#: The blocks of a 3D mesh take it for a symmetric tangent (``block.available_inverse``)
DIRECT_SOLVERS = {
    # MPI: the matrix gathered to rank 0 and factorized there (NGSolve's masterinverse)
    "masterinverse": ("masterinverse", {}),
    "sparsecholesky": ("sparsecholesky", {}),
    "umfpack": ("umfpack", {}),
    "pardiso": ("pardiso", {"ordering": "metis", "refinement": 0}),
    "pardiso-symmetric": ("pardiso", {"ordering": "metis", "refinement": 0, "symmetric": 1}),
    "pardiso-matching": ("ngcryo_pardiso_matching",
                         {"ordering": "metis", "refinement": 0, "symmetric": 1}),
}

_MATCHING = None


def matching_available() -> bool:
    """Whether ``pardiso-matching`` can be used: NGSolve's Python MKL pardiso wrapper
    (``ngsolve.solvers.mkl_pardiso``, the pip wheel's) has found MKL; registers
    :class:`PardisoMatching` with NGSolve's ``Inverse`` on the first call."""
    global _MATCHING
    if _MATCHING is None:
        try:
            from ngsolve.la import RegisterInverseType
            from ngsolve.solvers import mkl_pardiso

            _MATCHING = mkl_pardiso._pardiso is not None
            if _MATCHING:
                RegisterInverseType(DIRECT_SOLVERS["pardiso-matching"][0],
                                    _pardiso_matching_class(mkl_pardiso.MKLPardiso))
        except (ImportError, AttributeError):  # an NGSolve without the Python wrapper
            _MATCHING = False
    return _MATCHING


def _pardiso_matching_class(base):
    """The inverse type of ``pardiso-matching``: a subclass of NGSolve's ``MKLPardiso``."""

    class PardisoMatching(base):
        """MKL pardiso (NGSolve's wrapper) with scaling and weighted matching also for a
        symmetric matrix: the wrapper sets iparm[12] = 0 for symmetric matrix types in its
        analysis; this sets iparm[10] = iparm[12] = 1 before the analysis phase (11, 12).
        A refactorization in place (``Update()``, phase 22) reuses the matching and scaling
        of the analysis."""

        def _call_pardiso(self, phase):
            if phase in (11, 12):
                self._params[10] = 1
                self._params[12] = 1
            super()._call_pardiso(phase)

    return PardisoMatching


#: relative residual (in the Krylov method's own norm) and most iterations of an iterative
#: solve (``ITERATIVE_SOLVERS``)
KRYLOV_TOLERANCE = 1e-8
KRYLOV_MAXITER = 500

#: iterative solvers: name -> Krylov method of ``ngsolve.krylovspace``, preconditioned by
#: the diagonal of the tangent (Jacobi); see NewtonOptions.linear_solver
ITERATIVE_SOLVERS = {"cg-jacobi": "CGSolver", "gmres-jacobi": "GMResSolver",
                     # NGSolve's BDDC, registered on the block's form (Block.__init__)
                     "cg-bddc": "CGSolver", "gmres-bddc": "GMResSolver"}


def parallel_jacobi(mat, freedofs):
    """Jacobi of a ParallelMatrix: the inverse of its global diagonal (the local diagonals
    summed over the ranks sharing a dof) on the free dofs, as a C2C operator (the input is
    cumulated first, the output is cumulated; D2C would apply the local diagonal to the
    distributed input and call that cumulated: wrong)."""
    from ngsolve.la import DiagonalMatrix, ParallelMatrix

    local = mat.local_mat
    rows, cols, vals = local.COO()
    rows, cols, vals = (np.asarray(a) for a in (rows, cols, vals))
    on_diag = rows == cols
    diag = mat.CreateColVector()  # distributed: the local diagonal
    d = np.zeros(local.height)
    np.add.at(d, rows[on_diag], vals[on_diag])
    diag.FV().NumPy()[:] = d
    from ngsolve.la import PARALLEL_STATUS

    diag.SetParallelStatus(PARALLEL_STATUS.DISTRIBUTED)
    diag.Cumulate()
    g = diag.FV().NumPy()
    free = np.array(list(freedofs), dtype=bool)
    inv = np.zeros_like(g)
    inv[free] = 1.0 / g[free]
    local_inv = local.CreateColVector()  # a local vector for the local operator
    local_inv.FV().NumPy()[:] = inv
    return ParallelMatrix(DiagonalMatrix(local_inv), mat.row_pardofs, mat.col_pardofs,
                          ParallelMatrix.PARALLEL_OP.C2C)


class KrylovInverse:
    """An approximate inverse of a tangent on the free dofs by a Krylov method with a Jacobi
    preconditioner, used like a factorization: ``x.data = inv * b`` solves to
    ``KRYLOV_TOLERANCE`` from x = 0 (the non-free entries of b are ignored, those of x are
    0), ``Update(mat)`` takes the reassembled tangent's new diagonal."""

    def __init__(self, mat, freedofs, method: str, preconditioner=None):
        self.freedofs, self.method = freedofs, method
        # a Preconditioner registered on the form (bddc; MPI: "local" = Jacobi, a
        # ParallelMatrix has no CreateSmoother); it follows AssembleLinearization
        self.preconditioner = preconditioner
        self.Update(mat)

    def Update(self, mat=None) -> None:
        from ngsolve import Projector, krylovspace

        if mat is not None:
            self.mat = mat
        proj = Projector(self.freedofs, True)
        if self.preconditioner is not None:
            pre = proj @ self.preconditioner.mat
        elif type(self.mat).__name__ == "ParallelMatrix":  # MPI: it has no CreateSmoother
            pre = proj @ parallel_jacobi(self.mat, self.freedofs)
        else:
            pre = proj @ self.mat.CreateSmoother(self.freedofs)
        self.solver = getattr(krylovspace, ITERATIVE_SOLVERS[self.method])(
            self.mat, pre, tol=KRYLOV_TOLERANCE, maxiter=KRYLOV_MAXITER)
        self._op = self.solver @ proj

    @property
    def iterations(self) -> int:
        """Krylov iterations of the last solve."""
        return self.solver.iterations

    def __mul__(self, vec):
        return self._op * vec


#: relative residual |b - A x| / |b| (free dofs) and most GMRes iterations of a
#: ``"direct-gmres"`` solve on the kept factorization before the tangent is refactorized
LAGGED_TOLERANCE = 1e-6
LAGGED_MAXITER = 30
#: a ``"direct-gmres"`` solve that took more GMRes iterations makes the next fresh tangent
#: refactorized (the kept factorization has aged: its solves would cost more than a new one)
LAGGED_REFRESH = 10


class LaggedInverse:
    """A fresh tangent ``mat`` solved by GMRes preconditioned from the right by ``kept``,
    the factorization of an earlier tangent of the same block (NewtonOptions.linear_solver
    ``"direct-gmres"``): GMRes on ``mat kept`` minimizes the true residual, which a left
    preconditioner would weigh by the factorization (the 3D u--p tangent's pressure rows
    are orders of magnitude smaller than its force rows, so a small preconditioned residual
    need not be a small true one). To ``LAGGED_TOLERANCE`` in at most
    ``LAGGED_MAXITER`` iterations; used like a factorization: ``x.data = inv * b`` (free
    dofs only)."""

    def __init__(self, mat, freedofs, kept):
        from ngsolve import Projector, krylovspace

        proj = Projector(freedofs, True)
        self.kept = kept
        self.solver = krylovspace.GMResSolver(mat @ kept, proj, tol=LAGGED_TOLERANCE,
                                              maxiter=LAGGED_MAXITER)
        self._op = kept @ self.solver @ proj

    @property
    def iterations(self) -> int:
        """GMRes iterations of the last solve."""
        return self.solver.iterations

    def __mul__(self, vec):
        return self._op * vec


def as_flags(values: dict):
    """NGSolve ``Flags`` holding ``values`` (the ``flags=`` of ``BaseMatrix.Inverse``)."""
    from pyngcore import Flags

    f = Flags()
    for key, value in values.items():
        f.Set(key, value)
    return f


def _new_inverse(mat, freedofs, inverse: str, preconditioner=None):
    if inverse in ITERATIVE_SOLVERS:
        return KrylovInverse(mat, freedofs, inverse, preconditioner)
    if inverse == "pardiso-matching" and not matching_available():
        raise ValueError("pardiso-matching needs NGSolve's MKL pardiso wrapper "
                         "(ngsolve.solvers.mkl_pardiso) with MKL installed")
    name, flags = DIRECT_SOLVERS[inverse]
    if not flags:
        return mat.Inverse(freedofs, inverse=name)
    return mat.Inverse(freedofs, inverse=name, flags=as_flags(flags))


def _factorize(a, w, freedofs, inverse: str, cache, renew: bool = False,
               assembled: bool = False):
    """Assemble the tangent at w (unless ``assembled``) and factorize it, reusing the
    symbolic step of a cached factorization (``Update()``) unless ``renew``; an iterative
    solver (``ITERATIVE_SOLVERS``) takes the new tangent's diagonal."""
    if not assembled:
        a.AssembleLinearization(w)
    kept = inverse in UPDATABLE or inverse in ITERATIVE_SOLVERS  # (a new diagonal)
    inv = cache.get("inverse") if cache is not None and kept and not renew else None
    if inv is None:
        inv = _new_inverse(a.mat, freedofs, inverse,
                           cache.get("preconditioner") if cache is not None else None)
    elif isinstance(inv, KrylovInverse):
        inv.Update(a.mat)
    else:
        inv.Update()
    if cache is not None:
        cache["inverse"] = inv
    return inv
