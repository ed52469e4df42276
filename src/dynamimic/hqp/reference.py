"""The reference cascade (eq. 12-14): one dense QP per level over (x, w), with ProxQP (proxsuite).

Plain on purpose: it is the yardstick for the fast solver, and uses another QP solver. Stage k solves
    min ½‖w‖²   s.t.  lb_k ≤ A_k x − w ≤ ub_k  (w free in sign),   earlier levels held,
where "held" means equality rows fixed at the value they reached and inequality rows relaxed by the
violation w* they reached (a violated row is thus fixed at its relaxed bound; its optimal value is
unique). ProxQP's proximal method accepts the semidefinite cost and dependent rows as they are. A last
stage takes the least-norm x among the solutions of all levels.
"""

from __future__ import annotations

import numpy as np
import proxsuite

from .levels import Level, Solution, check_levels, make_solution

_HOLD_TOL = 1e-8  # widening of held inequality rows, for ProxQP's accuracy
_EPS_ABS = 1e-10


class _Held:
    """Constraints of the levels solved so far: equalities (A x = v) and two-sided inequalities."""

    def __init__(self, n):
        self.Aeq, self.veq = np.zeros((0, n)), np.zeros(0)
        self.Ain, self.lo, self.hi = np.zeros((0, n)), np.zeros(0), np.zeros(0)

    def hold(self, level: Level, x: np.ndarray):
        A = level.widened(x.size)
        Ax = A @ x
        fixed = level.rows_to_fix(x)
        keep = ~fixed
        tol = _HOLD_TOL * (1.0 + np.abs(Ax[keep]))
        self.Aeq = np.vstack([self.Aeq, A[fixed]])
        self.veq = np.concatenate([self.veq, Ax[fixed]])
        self.Ain = np.vstack([self.Ain, A[keep]])
        self.lo = np.concatenate([self.lo, np.minimum(level.lb[keep] - tol, Ax[keep])])
        self.hi = np.concatenate([self.hi, np.maximum(level.ub[keep] + tol, Ax[keep])])


def _proxqp(H, g, A, b, C, lo, hi):
    """Solve min ½yᵀHy + gᵀy s.t. A y = b, lo <= C y <= hi; None on failure."""
    if A.shape[0] == 0:
        A, b = None, None
    res = proxsuite.proxqp.dense.solve(H, g, A, b, C, lo, hi, eps_abs=_EPS_ABS, eps_rel=0.0, max_iter=100000)
    if res.info.status != proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED:
        return None, str(res.info.status)
    return res.x, ""


def solve_reference(levels: list[Level], n: int | None = None) -> Solution:
    n = check_levels(levels, n)
    held = _Held(n)
    x = np.zeros(n)
    for k, level in enumerate(levels):
        m = level.rows
        if m == 0:
            continue
        pad = lambda M: np.hstack([M, np.zeros((M.shape[0], m))])
        H = np.diag(np.r_[np.zeros(n), np.ones(m)])
        A = pad(held.Aeq)
        C = np.vstack([pad(held.Ain), np.hstack([level.widened(n), -np.eye(m)])])
        lo = np.concatenate([held.lo, level.lb])
        hi = np.concatenate([held.hi, level.ub])
        y, error = _proxqp(H, np.zeros(n + m), A, held.veq, C, lo, hi)
        if y is None:
            return make_solution(levels, x, "solver_failure", k, f"proxqp: {error}")
        x = y[:n]
        held.hold(level, x)
    y, error = _proxqp(np.eye(n), np.zeros(n), held.Aeq, held.veq, held.Ain, held.lo, held.hi)
    if y is None:
        return make_solution(levels, x, "solver_failure", len(levels), f"proxqp (least-norm stage): {error}")
    return make_solution(levels, y)

