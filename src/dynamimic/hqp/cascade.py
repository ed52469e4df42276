"""The fast hierarchical solver: nullspace elimination of equalities, small QPs only where needed.

Compiled (native/cascade.cpp, the module dynamimic.hqp._cascade: Eigen and daqp's C API); the Python
version spent 3.1 of the demo's 4.0 ms of HQP per control step around its factorisations, not in them.
This module checks the levels, calls it, and keeps the last-resort QP solver (PIQP), which it calls back.

The solution set of the levels solved so far is kept as an affine subspace x = x0 + Z z (Z has
orthonormal columns) intersected with the held inequality rows. Each level is then solved on z:

* equality-only level, held inequalities still satisfied: least squares on A Z through one pivoted QR; the
  level's rows are then fixed, which shrinks Z to the nullspace of A Z;
* inequality level already satisfied at x0: nothing to solve, its rows join the held inequalities;
* otherwise a QP in (z, w) with daqp (w the violations of this level's rows), then equality rows and
  violated inequality rows (whose optimal values are unique) are fixed through the nullspace, and the
  satisfied inequality rows join the held set. A damped equality level with many rows has the same QP
  solved with w eliminated, as a least-distance problem (eliminated_qp).

Split free variables: where most rows act on a leading block of the variables only (zero from a column
s on: the inverse dynamics' contact and task rows act on q̈, its dynamics and force bounds on the forces
too), the leading equality levels, solved jointly, build Z with its last columns zero on the first s
variables (the changes of the forces that those rows leave alone: 26 of the 52 free directions in
double support). A task level's A Z is then zero
on those columns, and its QR, nullspace and damped least squares run on the others only, the zero
columns passing through (the demo's 32-row posture level: 49 columns, 23 of them live). The subspace
is the same, so is the answer; info["split"] gives s (0: no split).

Where the hierarchy leaves x free, a last step returns the least-norm x (info["least_norm"] is False
in the rare case where every solver failed that step and x is the last level's optimum instead).
Where both QP solvers fail on a level, it is held where the levels above left it and the cascade goes
on (status "solver_failure", failed_level: the first such level).

Degenerate vertices: where more rows are active than variables are free, and those rows are nearly
dependent (05_02's single-support posture level under force, joint-limit and torque-limit rows), daqp
returns "optimal" answers that break held rows or calls a QP infeasible that z = 0 satisfies. Such a QP
is finished by a primal active-set method whose working set stays independent (a pivoted QR), started
from daqp's multipliers or from z = 0 (Solution.info["repaired"] counts them).

Exactness: the QP stages carry a proximal term ε‖z‖² (slacks have unit weight) with ε = 1e-8; where
daqp and the repair both fail, ε is raised to 1e-6 then 1e-4, daqp's primal tolerance to 1e-6, and the
QP finally handed to PIQP's interior point method. Slack norms agree with the exact cascade to about
1e-7 of the problem's scale (the tests hold 1e-4 relative, for the raised-ε cases). Rank decisions keep
the pivoted R's diagonal above 1e-9 · max(1, |R_00|).
"""

from __future__ import annotations

import numpy as np
import piqp

from . import _cascade
from .levels import Level, Solution, check_levels, number_of_variables

_BIG = 1e30
# A damped equality level of this many rows or more has its QP solved as a least-distance problem
# (eliminated_qp in native/level_qps.h). Measured on 05_09's hierarchies: its Cholesky of an r×r matrix
# costs ~280 µs whatever the rows, the (z, w) form ~130 µs plus ~11 µs a row (the 32-row posture level
# 480 µs, the 1- and 2-row COM levels 140 µs).
LDP_MIN_ROWS = 12
# Tests only: the indices of levels whose QPs are made to fail, as if daqp and PIQP both had.
SIMULATED_FAILURES: tuple[int, ...] = ()
# Tests only: what daqp is made to do on every level's QP, as it does at a degenerate vertex: None, "broken
# answer" (rows broken, its multipliers kept) or "infeasible" (on a problem z = 0 satisfies).
SIMULATED_DAQP_FAULT: str | None = None
_DAQP_FAULTS = {None: 0, "broken answer": 1, "infeasible": 2}
# PIQP on the 106 fallback QPs captured on 05_02 and 05_12 (the ProxQP fallback's inputs): with its
# defaults (eps_abs 1e-9 here) it solved 52; infeasibility tolerances of 1e-12 instead of 1e-8 stop it
# calling these feasible QPs (z = 0 meets every held row) infeasible, and without the duality-gap test
# it ends once primal and dual residuals are below 1e-8: 85 solved, objectives within 1e-6 relative of
# PIQP's at 1e-10 with the gap test, and within 3.2e-9 of ProxQP's on the 11 that ProxQP solved.
_PIQP_SETTINGS = {"eps_abs": 1e-8, "eps_rel": 0.0, "eps_primal_inf": 1e-12, "eps_dual_inf": 1e-12,
                  "check_duality_gap": False, "max_iter": 250}


def solve(levels: list[Level], n: int | None = None) -> Solution:
    """The cascade (module docstring)."""
    n = number_of_variables(levels, n)
    return _solution(_checked(levels, n, _cascade.solve, levels, n, True, _interior_point, *_settings()))


def solve_screened(levels: list[Level], n: int, max_rounds: int, memory: _cascade.Screening,
                   warm_start: bool = True) -> Solution:
    """The cascade with inequality rows screened out (WorkingSetSolver, screening.py): `memory` holds per
    level (its name and number of rows) the rows active at the last solve, the ones solved with first,
    and the rows active at its QPs, which start daqp (native/daqp_qp.h, Screening; forgotten first
    without `warm_start`). Returns the full hierarchy's answer."""
    return _solution(_checked(levels, n, _cascade.screened_solve, levels, n, max_rounds, _interior_point,
                              *_settings(), memory, warm_start))


def _checked(levels: list[Level], n: int, compiled, *arguments) -> tuple:
    """compiled(*arguments), which checks every level; where one fails, check_levels names it."""
    try:
        return compiled(*arguments)
    except _cascade.LevelError:
        check_levels(levels, n)
        raise


def _settings() -> tuple:
    """The module's settings as the compiled solve takes them (read at each call: tests change them)."""
    return LDP_MIN_ROWS, list(SIMULATED_FAILURES), _DAQP_FAULTS[SIMULATED_DAQP_FAULT]


def _solution(out: tuple) -> Solution:
    """The Solution of the compiled solve's answer (native/cascade.cpp, Hierarchy::outputs)."""
    x, violations, ends, worst, failed, exitflag, info = out
    if failed is None:
        return Solution(x, violations, ends, worst, "optimal", None, "", info)
    return Solution(x, violations, ends, worst, "solver_failure", failed,
                    f"daqp (exit flag {exitflag}) and PIQP both failed at level {failed}", info)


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


def _within(Ax: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """The tolerance native/levels.h (within) checks every QP's answer with (daqp has returned "optimal" with rows
    violated by several units)."""
    tol = 1e-7 * (1.0 + np.abs(Ax))
    return bool(((Ax >= lo - tol) & (Ax <= hi + tol)).all())
