"""Hierarchical QP with strict priorities (paper §III-A, eq. 12-14). Knows nothing of robots.

    levels = [Level(A1, lb1, ub1, "dynamics"), Level(A2, lb2, ub2, "contact"), ...]
    sol = solve(levels)          # the fast nullspace / active-set cascade
    sol.x, sol.slacks, sol.ok

Level k minimises ‖w_k‖² over x subject to  lb_k − w_k ≤ A_k x ≤ ub_k + w_k  (w_k ≥ 0: the violation of
each row), with every earlier level held at the violation w*_j it reached. A row with lb == ub is an
equality; ±inf makes a row one-sided. Where the hierarchy leaves x free, x is the least-norm solution.
`solve_reference` is a plain cascade, one dense QP per level (ProxQP), used to check `solve`.
`WorkingSetSolver` wraps `solve` for control loops: it screens out inactive inequality rows, exactly.
"""

from .levels import HqpInputError, Level, Solution
from .cascade import solve
from .reference import solve_reference
from .screening import WorkingSetSolver

__all__ = ["Level", "Solution", "HqpInputError", "solve", "solve_reference", "WorkingSetSolver"]
