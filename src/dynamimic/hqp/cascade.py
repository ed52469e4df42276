"""The fast hierarchical solver: nullspace elimination of equalities, small QPs only where needed.

The solution set of the levels solved so far is kept as an affine subspace x = x0 + Z z (Z has
orthonormal columns) intersected with the held inequality rows. Each level is then solved on z:

* equality-only level, held inequalities still satisfied: least squares on A Z through one pivoted QR; the
  level's rows are then fixed, which shrinks Z to the nullspace of A Z;
* inequality level already satisfied at x0: nothing to solve, its rows join the held inequalities;
* otherwise a QP in (z, w) with daqp (w the violations of this level's rows), then equality rows and
  violated inequality rows (whose optimal values are unique) are fixed through the nullspace, and the
  satisfied inequality rows join the held set. A damped equality level with many rows has the same QP
  solved with w eliminated, as a least-distance problem (_eliminated_qp).

Where the hierarchy leaves x free, a last step returns the least-norm x (info["least_norm"] is False
in the rare case where every solver failed that step and x is the last level's optimum instead).
Where both QP solvers fail on a level, it is held where the levels above left it and the cascade goes
on (status "solver_failure", failed_level: the first such level).

Exactness: the QP stages carry a proximal term ε‖z‖² (slacks have unit weight) with ε = 1e-8, raised
to 1e-6 then 1e-4, then retried with daqp's primal tolerance at 1e-6, and finally handed to PIQP's
interior point method, only when daqp fails on a degenerate level. Slack norms agree with the exact
cascade to about 1e-7 of the problem's scale (the tests hold 1e-4 relative, for the raised-ε cases).
Rank decisions keep the pivoted R's diagonal above 1e-9 · max(1, |R_00|).
"""

from __future__ import annotations

import functools

import daqp
import numpy as np
import piqp
from scipy.linalg import blas, lapack

from .levels import FEASIBILITY_TOL, Level, Solution, check_levels, make_solution

_EPS_Z = 1e-8
_EPS_LADDER = (_EPS_Z, 1e-6, 1e-4)  # retried on a solver failure
# (ε, daqp's primal tolerance) for the slack QP of a level: the ε ladder, then a looser tolerance inside
# daqp (the answer is still checked to 1e-7 by _within). At a degenerate vertex (05_02's single-support
# posture level: 12 force bounds active on 10 free variables, of rank 9) daqp reports the QP infeasible
# whatever ε; the looser tolerance solved 22 of 40 such captured QPs, where the rest fall to PIQP.
_QP_LADDER = tuple((eps, 1e-10) for eps in _EPS_LADDER) + ((_EPS_Z, 1e-6),)
_RANK_TOL = 1e-9
# A damped equality level of this many rows or more has its QP solved as a least-distance problem
# (_eliminated_qp). Measured on 05_09's hierarchies: its Cholesky of an r×r matrix costs ~280 µs
# whatever the rows, the (z, w) form ~130 µs plus ~11 µs a row (the 32-row posture level 480 µs, the
# 1- and 2-row COM levels 140 µs).
_LDP_MIN_ROWS = 12
_BIG = 1e30
_FALLBACK = 100  # exit code marking a level solved by a fallback (w eliminated, or PIQP)
# PIQP on the 106 fallback QPs captured on 05_02 and 05_12 (the ProxQP fallback's inputs): with its
# defaults (eps_abs 1e-9 here) it solved 52; infeasibility tolerances of 1e-12 instead of 1e-8 stop it
# calling these feasible QPs (z = 0 meets every held row) infeasible, and without the duality-gap test
# it ends once primal and dual residuals are below 1e-8: 85 solved, objectives within 1e-6 relative of
# PIQP's at 1e-10 with the gap test, and within 3.2e-9 of ProxQP's on the 11 that ProxQP solved.
_PIQP_SETTINGS = {"eps_abs": 1e-8, "eps_rel": 0.0, "eps_primal_inf": 1e-12, "eps_dual_inf": 1e-12,
                  "check_duality_gap": False, "max_iter": 250}


class _Subspace:
    """x = x0 + Z z, plus held inequality rows lo <= A x <= hi (full-space rows)."""

    def __init__(self, n: int):
        self.x0 = np.zeros(n)
        self.Z = np.eye(n)
        self.identity = True  # Z is still I: products with it are skipped (they cost a 90×90 GEMM each)
        self.Ain = np.zeros((0, n))
        self.lo = np.zeros(0)
        self.hi = np.zeros(0)
        self._row_norms = np.zeros(0)   # of Ain's rows
        self._AinZ: np.ndarray | None = None   # Ain Z, kept until Ain or Z changes

    @property
    def free(self) -> int:
        return self.Z.shape[1]

    def fix_rows(self, A: np.ndarray) -> None:
        """Keep A x at its current value: restrict Z to the nullspace of A Z."""
        if A.shape[0] == 0 or self.free == 0:
            return
        self.restrict(_row_space(self.on_free(A))[0])

    def on_free(self, A: np.ndarray) -> np.ndarray:
        """A Z: the rows as functions of z."""
        return A if self.identity else A @ self.Z

    def restrict(self, nullspace: "_Nullspace") -> None:
        """Z <- Z N, N a basis of `nullspace` (of rows on z); held rows that no longer depend on z are
        constant from now on and dropped (a row 0·z within bounds that hold only to round-off would
        make every later QP infeasible)."""
        kept = self._AinZ   # Ain Z N is then (Ain Z) N, a product with the reflectors
        self.Z = nullspace.basis() if self.identity else nullspace.times(self.Z)
        self.identity = False
        self._AinZ = None
        if self.Ain.shape[0]:
            AinZ = self.Ain @ self.Z if kept is None else nullspace.times(kept)
            live = np.sqrt((AinZ * AinZ).sum(axis=1)) > _RANK_TOL * np.maximum(1.0, self._row_norms)
            if not live.all():
                self.Ain, self.lo, self.hi, self._row_norms = self.Ain[live], self.lo[live], self.hi[live], self._row_norms[live]
                AinZ = AinZ[live]
            self._AinZ = AinZ

    def hold_inequalities(self, A, lo, hi) -> None:
        """Hold rows that x0 satisfies; the bounds widen by a round-off tolerance and, where the QP
        left x0 a hair outside, up to x0, so that z = 0 stays feasible for every later level."""
        if A.shape[0] == 0:
            return
        Ax = A @ self.x0
        tol = FEASIBILITY_TOL * (1.0 + np.abs(Ax))
        self.Ain = np.vstack([self.Ain, A])
        self.lo = np.concatenate([self.lo, np.minimum(lo - tol, Ax)])
        self.hi = np.concatenate([self.hi, np.maximum(hi + tol, Ax)])
        self._row_norms = np.concatenate([self._row_norms, np.sqrt((A * A).sum(axis=1))])
        self._AinZ = None

    def include_x0(self) -> None:
        """Widen the held rows to contain x0 after a QP moved it: the QP holds them only to its
        tolerance, and z = 0 must stay feasible for the levels below (the widening is round-off)."""
        if self.Ain.shape[0]:
            Ax = self.Ain @ self.x0
            self.lo = np.minimum(self.lo, Ax)
            self.hi = np.maximum(self.hi, Ax)

    def held_rows(self):
        """The held rows on z, bounds relative to x0 (clipped to ±1e30 for daqp): lo <= (Ain Z) z <= hi."""
        if self._AinZ is None:
            self._AinZ = self.on_free(self.Ain)
        Ah0 = self.Ain @ self.x0
        return self._AinZ, np.maximum(self.lo - Ah0, -_BIG), np.minimum(self.hi - Ah0, _BIG)

    def held_satisfied(self, x: np.ndarray) -> bool:
        if self.Ain.shape[0] == 0:
            return True
        Ax = self.Ain @ x
        return bool(((Ax >= self.lo) & (Ax <= self.hi)).all())


def _within(Ax: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Check a QP's answer: daqp has returned "optimal" with rows violated by several units."""
    tol = 1e-7 * (1.0 + np.abs(Ax))
    return bool(((Ax >= lo - tol) & (Ax <= hi + tol)).all())


class _Nullspace:
    """The nullspace of an m×r C, kept as the Householder reflectors of the pivoted QR of Cᵀ:
    Cᵀ P = Q [R; 0], Q = H_1 ⋯ H_k (k = min(m, r)), and the nullspace is spanned by Q's columns
    from `rank` on.

    X Q[:, rank:] costs 4·n·r·k flops through the reflectors (dormqr) and 2·n·r·(r − rank) as a
    product with Q formed once (dorgqr): the reflectors where 4k < r − rank (the COM levels: k = 1
    or 2 on ~50 free variables; dormqr applies them one by one, at level-2 BLAS speed, so the
    crossover lies below the flop count's 2k). On 05_09's and the demo's hierarchies this took 3 %
    off the HQP's instructions (callgrind).
    """

    def __init__(self, qr: np.ndarray, tau: np.ndarray, rank: int):
        self.r, k = qr.shape[0], tau.shape[0]
        self.qr, self.tau, self.rank = qr[:, :k], tau, rank
        self._Q: np.ndarray | None = None

    def basis(self) -> np.ndarray:
        """Q[:, rank:] as an array."""
        return np.ascontiguousarray(self._complete()[:, self.rank:])

    def times(self, X: np.ndarray) -> np.ndarray:
        """X Q[:, rank:] for X with r columns: X restricted to the nullspace."""
        if self.tau.shape[0] == 0 or X.shape[0] == 0:
            return np.ascontiguousarray(X[:, self.rank:])
        if self._reflectors:
            XQ = lapack.dormqr("R", "N", self.qr, self.tau, X, max(1, 32 * X.shape[0]))[0]
            return np.ascontiguousarray(XQ[:, self.rank:])
        return X @ self._complete()[:, self.rank:]

    def from_row_space(self, y: np.ndarray) -> np.ndarray:
        """Q[:, :rank] y: a point of C's row space from its coordinates."""
        if self.tau.shape[0] == 0:
            return np.zeros(self.r)
        if not self._reflectors:   # Q is formed for the products anyway
            return self._complete()[:, :self.rank] @ y
        full = np.zeros((self.r, 1))
        full[:self.rank, 0] = y
        return lapack.dormqr("L", "N", self.qr, self.tau, full, self.r)[0][:, 0]

    @property
    def _reflectors(self) -> bool:
        return 4 * self.tau.shape[0] < self.r - self.rank

    def _complete(self) -> np.ndarray:
        """Q (r×r), formed once: dorgqr builds it from the k reflectors stored in an r×r array."""
        if self._Q is None:
            k = self.tau.shape[0]
            if k == 0:
                self._Q = np.eye(self.r)
            else:
                square = np.zeros((self.r, self.r), order="F")
                square[:, :k] = self.qr
                self._Q = lapack.dorgqr(square, self.tau)[0]
        return self._Q


def _row_space(C: np.ndarray):
    """Pivoted QR of Cᵀ (m×r C): Cᵀ P = Q [R; 0] with Q r×r orthogonal. Returns the nullspace (Q's
    reflectors and the rank), the rank × m factor R (its upper triangle; C Q[:, :rank] = P Rᵀ) and the
    permutation P as indices.

    The rank keeps the diagonal entries of R above 1e-9 · max(1, |R_00|) (column pivoting makes them
    decreasing). Straight LAPACK calls: this runs a few times per control step, where numpy's SVD cost
    1.5-2.5x as much (the factorisation alone 9x at 90×50), and numpy's wrappers' checks more than the
    factorisation itself on these sizes.
    """
    m, r = C.shape
    qr, jpvt, tau, _, _ = lapack.dgeqp3(C.T)
    k = min(m, r)
    d = np.abs(qr.diagonal()[:k])
    rank = int(np.count_nonzero(d > _RANK_TOL * max(1.0, d[0]))) if k else 0
    R = qr[:rank]  # upper trapezoidal; below the diagonal: reflector data (dtrtrs never reads it)
    return _Nullspace(qr, tau[:k], rank), R, jpvt - 1


def _least_squares(C: np.ndarray, d: np.ndarray, damping: float = 0.0):
    """Least-norm least-squares solution of C z ≈ d (damped: min ‖C z − d‖² + λ²‖z‖²), and the
    nullspace of C (one pivoted QR).

    z lies in the row space of C, z = Q1 y, and y solves Rᵀ y ≈ P⁻¹ d (full column rank): a triangular
    solve when the rows are independent and undamped, otherwise LAPACK's QR least squares (dgels) on
    [Rᵀ; λ I], which never squares the condition number.
    """
    nullspace, R, perm = _row_space(C)
    rank = nullspace.rank
    if rank == 0:
        return np.zeros(C.shape[1]), nullspace
    dp = d[perm]
    if damping == 0.0 and rank == C.shape[0]:
        y = lapack.dtrtrs(R, dp, lower=0, trans=1)[0]
    else:  # [Rᵀ; λ I] (Rᵀ alone undamped) and [dp; 0], filled in place
        m = C.shape[0]
        rows = m + rank if damping > 0.0 else m
        L, rhs = np.zeros((rows, rank)), np.zeros(rows)
        L[:m] = R.T
        L[:rank][_strictly_upper(rank)] = 0.0   # Rᵀ's upper part holds R's reflector data
        if damping > 0.0:
            L.reshape(-1)[m * rank::rank + 1] = damping   # the λ I block: entries (m + i, i)
        rhs[:m] = dp
        y = lapack.dgels(L, rhs)[1][:rank]
    return nullspace.from_row_space(y), nullspace


@functools.lru_cache(maxsize=128)
def _strictly_upper(k: int) -> np.ndarray:
    """The mask of a k×k matrix's entries above the diagonal (read-only: shared)."""
    mask = np.triu(np.ones((k, k), dtype=bool), 1)
    mask.setflags(write=False)
    return mask


def _level_qp(space: _Subspace, level: Level, fallback: bool = True, C: np.ndarray | None = None):
    """QP in (z, w) for one level: min ½‖w‖² + ½ε‖z‖² s.t. lb <= A x − w <= ub, held rows (daqp, then
    PIQP where `fallback`); C: the level's rows on z where the caller has them. A damped equality level
    of _LDP_MIN_ROWS rows or more is first solved with w eliminated (_eliminated_qp, ε = λ²).

    One row per level row with w free in sign: at the optimum w is the signed distance of A x to
    [lb, ub], so ‖w‖ is the level's violation norm (eq. 12-14) and an equality row is simply lb == ub.
    """
    r, m = space.free, level.rows
    C = space.on_free(level.A) if C is None else C
    Ax0 = level.A @ space.x0
    if level.all_equality and level.damping > 0.0 and m >= _LDP_MIN_ROWS:
        z = _eliminated_qp(space, C, level.lb - Ax0, level.damping ** 2)
        if z is not None:
            return z, 1
    Ch, lo_h, hi_h = space.held_rows()
    # [C −I; Ch 0] (z, w) within [lo, hi], filled in place (stacking the blocks cost as much as daqp)
    rows, cols = m + Ch.shape[0], r + m
    Aqp = np.zeros((rows, cols))
    Aqp[:m, :r] = C
    Aqp.reshape(-1)[r:m * cols:cols + 1] = -1.0   # the −I block: entries (i, r + i)
    Aqp[m:, :r] = Ch
    lo, hi = np.empty(rows), np.empty(rows)
    np.maximum(level.lb - Ax0, -_BIG, out=lo[:m])
    np.minimum(level.ub - Ax0, _BIG, out=hi[:m])
    lo[m:], hi[m:] = lo_h, hi_h
    sense = np.zeros(rows, dtype=np.intc)
    sense[lo == hi] = 5
    H = np.eye(cols)
    z_diagonal = H.reshape(-1)[:r * (cols + 1):cols + 1]   # a view of the z block's diagonal
    for eps, tol in _QP_LADDER:  # daqp can report a degenerate problem infeasible when ε is tiny
        z_diagonal[:] = max(eps, level.damping ** 2)
        y, _, exitflag, _ = daqp.solve(H, np.zeros(r + m), Aqp, hi, lo, sense, primal_tol=tol)
        if exitflag >= 1 and _within(Aqp @ y, lo, hi):
            return y[:r], exitflag
    if level.all_equality:  # w eliminated: the form daqp solved where the (z, w) one failed
        z = _equality_level_qp(space, level, C, Ax0)
        if z is not None:
            return z, _FALLBACK
    if not fallback:
        return None, exitflag
    z_diagonal[:] = 0.0
    y = _interior_point(H, Aqp, lo, hi)
    return (None, exitflag) if y is None else (y[:r], _FALLBACK)


def _eliminated_qp(space: _Subspace, C: np.ndarray, d: np.ndarray, mu: float) -> np.ndarray | None:
    """An equality level's QP with w eliminated, min ½‖C z − d‖² + ½μ‖z‖² over the held rows (μ > 0),
    as a least-distance problem: with CᵀC + μI = RᵀR (Cholesky) and z* the unconstrained minimiser,
    u = R (z − z*) makes the cost ½‖u‖² + const and the held rows lo − Ch z* <= (Ch R⁻¹) u <= hi − Ch z*,
    which daqp solves with H = I (the transformation daqp makes itself from a dense H, whose setup cost
    it 70-145 µs at 50 variables). None where daqp fails or its answer breaks a held row.

    Against the (z, w) form, the same problem where μ = λ²: daqp puts the m equality rows C z − w = d
    into its working set one by one, an update of its factorisation each (_LDP_MIN_ROWS).
    """
    Ch, lo, hi = space.held_rows()
    r = space.free
    H = C.T @ C
    H.reshape(-1)[::r + 1] += mu
    R, info = lapack.dpotrf(H)   # upper triangle: H = RᵀR
    if info != 0:
        return None
    z_star = lapack.dpotrs(R, C.T @ d)[0]
    shift = Ch @ z_star
    M = blas.dtrsm(1.0, R, Ch, side=1)   # Ch R⁻¹
    sense = np.where(lo == hi, 5, 0).astype(np.intc)
    u, _, exitflag, _ = daqp.solve(np.eye(r), np.zeros(r), M, np.minimum(hi - shift, _BIG),
                                   np.maximum(lo - shift, -_BIG), sense, primal_tol=1e-10)
    if exitflag < 1:
        return None
    z = z_star + lapack.dtrtrs(R, u)[0]
    return z if _within(Ch @ z, lo, hi) else None


def _interior_point(H: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """min ½ yᵀH y s.t. lo <= A y <= hi by PIQP's proximal interior point, the last resort on a degenerate
    level (counted in Solution.info["fallbacks"]); None where it fails or its answer breaks a row.

    An interior point method does not walk the vertices, so the dependent active rows of a degenerate
    vertex and the semidefinite cost (ε = 0 here) do not stall it. PIQP replaced ProxQP here: ProxQP
    solved 11 of the 106 captured fallback QPs (_PIQP_SETTINGS), spent 101 s of a 454 s run of 05_02
    running to its iteration limit, and its answers differ from call to call on identical input, which
    made whole runs of a clip differ from process to process.
    """
    solver = piqp.DenseSolver()
    for name, value in _PIQP_SETTINGS.items():
        setattr(solver.settings, name, value)
    eq = lo == hi
    ineq = ~eq
    solver.setup(np.asfortranarray(H), np.zeros(H.shape[0]), np.asfortranarray(A[eq]), lo[eq],
                 np.asfortranarray(A[ineq]), np.where(lo[ineq] <= -_BIG, -np.inf, lo[ineq]),
                 np.where(hi[ineq] >= _BIG, np.inf, hi[ineq]))
    if solver.solve() != piqp.PIQP_SOLVED:
        return None
    y = solver.result.x.copy()
    return y if _within(A @ y, lo, hi) else None


def _constrained_point(space: _Subspace, level: Level):
    """min ½‖z‖² s.t. the level's rows and the held ones, as constraints (for a level known to be
    feasible, Level.feasible); None where daqp finds no such point to 1e-9 (relative)."""
    C = space.on_free(level.A)
    Ax0 = level.A @ space.x0
    rows, lower, upper = [C], [np.maximum(level.lb - Ax0, -_BIG)], [np.minimum(level.ub - Ax0, _BIG)]
    if space.Ain.shape[0]:
        Ch, lo_h, hi_h = space.held_rows()
        rows.append(Ch)
        lower.append(lo_h)
        upper.append(hi_h)
    A, lo, hi = np.vstack(rows), np.concatenate(lower), np.concatenate(upper)
    sense = np.where(lo == hi, 5, 0).astype(np.intc)
    z, _, exitflag, _ = daqp.solve(np.eye(space.free), np.zeros(space.free), A, hi, lo, sense, primal_tol=1e-10)
    if exitflag < 1:
        return None
    Ax = A @ z
    tol = FEASIBILITY_TOL * (1.0 + np.abs(Ax))
    return z if ((Ax >= lo - tol) & (Ax <= hi + tol)).all() else None


def _equality_level_qp(space: _Subspace, level: Level, C: np.ndarray, Ax0: np.ndarray):
    """min ‖C z − d‖² + ε‖z‖² over the held rows (ε ≤ 1e-4 · ‖C‖², a bias of that order on the level's
    least-squares compromise, only on levels where the (z, w) QP failed)."""
    if space.Ain.shape[0] == 0:
        return None
    scale = max(1.0, float(np.abs(C.T @ C).max()))
    for eps in _EPS_LADDER:
        z = _eliminated_qp(space, C, level.lb - Ax0, eps * scale)
        if z is not None:
            return z
    return None


def solve(levels: list[Level], n: int | None = None, fallback: bool = True) -> Solution:
    """The cascade (module docstring). `fallback=False` leaves out the PIQP fallback: a level where
    daqp fails is then a solver failure at once (WorkingSetSolver first tries its screened rows so: a
    PIQP solve costs 5-90 ms, where daqp on all rows often succeeds in a few ms)."""
    n = check_levels(levels, n)
    space = _Subspace(n)
    qp_solves = fallbacks = 0
    failure: tuple[int, str] | None = None   # the first level where both QP solvers failed
    merged_until, try_merge = -1, True
    for k, level in enumerate(levels):
        if level.rows == 0 or space.free == 0 or k <= merged_until:
            continue
        eq = level.is_equality
        # the level's rows on z and their nullspace, where the least-squares step below computed them
        C = nullspace = None
        if level.all_equality:
            C = space.on_free(level.A)
            if np.abs(C).max() <= _RANK_TOL * max(1.0, level.abs_max):
                continue  # the rows no longer depend on the free variables: their value is settled
            # Only the leading run of equality levels is tried jointly (in the inverse dynamics:
            # dynamics + contacts, always compatible); task levels below usually conflict, and a failed
            # attempt costs one QR for nothing.
            group = _equality_run(levels, k) if try_merge else []
            if len(group) > 1 and sum(lvl.rows for lvl in group) <= space.free:
                if _solve_jointly(space, group):
                    merged_until = k + len(group) - 1
                    try_merge = False
                    continue
            try_merge = False
            z, nullspace = _least_squares(C, level.lb - level.A @ space.x0, level.damping)
            x_try = space.x0 + space.Z @ z
            if space.held_satisfied(x_try):
                space.x0 = x_try
                space.restrict(nullspace)
                continue
        elif (level.violation(space.x0) <= FEASIBILITY_TOL).all():
            space.hold_inequalities(level.A[~eq], level.lb[~eq], level.ub[~eq])
            space.fix_rows(level.A[eq])
            continue
        # A level known feasible is met as constraints (no violated row: only its equalities get fixed
        # below); the slack QP where that fails, and for every other level.
        z = _constrained_point(space, level) if level.feasible else None
        if z is None:
            z, exitflag = _level_qp(space, level, fallback, C)
            fallbacks += exitflag == _FALLBACK
        qp_solves += 1
        if z is None:
            # The level stays where the levels above left it (its rows held there, so that no lower
            # level worsens it), and the cascade goes on: the levels below still get their optimum.
            failure = failure or (k, f"daqp (exit flag {exitflag}) and PIQP both failed at level {k}")
            space.hold_inequalities(level.A[~eq], level.lb[~eq], level.ub[~eq])
            space.fix_rows(level.A[eq])
            continue
        space.x0 = space.x0 + space.Z @ z
        space.include_x0()
        if nullspace is not None:  # an equality level: all its rows are fixed, on the Z its QR was taken on
            space.restrict(nullspace)
            continue
        fixed = level.rows_to_fix(space.x0)
        keep = ~fixed
        space.hold_inequalities(level.A[keep], level.lb[keep], level.ub[keep])
        space.fix_rows(level.A[fixed])
    x, least_norm = _least_norm(space)
    info = {"qp_solves": qp_solves, "fallbacks": int(fallbacks), "least_norm": least_norm}
    if failure:
        return make_solution(levels, x, "solver_failure", failure[0], failure[1], info)
    return make_solution(levels, x, info=info)


def _equality_run(levels: list[Level], k: int) -> list[Level]:
    """The consecutive all-equality levels starting at k."""
    run = []
    for level in levels[k:]:
        if level.rows == 0 or not level.all_equality or level.damping > 0:
            break
        run.append(level)
    return run


def _solve_jointly(space: _Subspace, group: list[Level]) -> bool:
    """Solve consecutive equality levels with one QR when they are compatible (each is met exactly, so
    the joint solution set is the cascade's); False, with nothing changed, when they conflict."""
    A = np.vstack([lvl.A for lvl in group])
    b = np.concatenate([lvl.lb for lvl in group])
    z, nullspace = _least_squares(space.on_free(A), b - A @ space.x0)
    x_try = space.x0 + space.Z @ z
    for lvl in group:
        if np.linalg.norm(lvl.A @ x_try - lvl.lb) > 1e-9 * (1.0 + np.linalg.norm(lvl.lb)):
            return False
    if not space.held_satisfied(x_try):
        return False
    space.x0 = x_try
    space.restrict(nullspace)
    return True


def _least_norm(space: _Subspace) -> tuple[np.ndarray, bool]:
    """min ‖x0 + Z z‖ over the held inequalities; (x, True), or (x0, False) where every solver failed.

    x0 is already lexicographically optimal, so the fallback only loses the least-norm tie-break.
    daqp is retried with a looser primal tolerance: with many held rows active at once (a QP's
    round-off leaves z = 0 outside them by ~1e-12) it can call the set infeasible at 1e-10. (ProxQP,
    tried here as well, took seconds on those cases and failed too.)
    """
    if space.free == 0:
        return space.x0, True
    x_proj = space.x0 - space.Z @ (space.Z.T @ space.x0)
    if space.held_satisfied(x_proj):
        return x_proj, True
    Ch, lo_h, hi_h = space.held_rows()
    lo = np.concatenate([np.full(space.free, -_BIG), lo_h])
    hi = np.concatenate([np.full(space.free, _BIG), hi_h])
    for tol in (1e-10, 1e-8, 1e-6):
        z, _, exitflag, _ = daqp.solve(np.eye(space.free), space.Z.T @ space.x0, Ch, hi, lo, primal_tol=tol)
        if exitflag >= 1 and _within(Ch @ z, lo_h, hi_h):
            return space.x0 + space.Z @ z, True
    return space.x0, False
