"""Screening of inequality rows: solve with the rows likely to be active, verify the rest.

In a control loop most inequality rows (unilaterality, friction, torque and joint limits) are far from
their bounds. `WorkingSetSolver` solves the hierarchy with only the inequality rows that were active at
the previous solve, then checks every dropped row at the solution and re-solves with the violated ones
added, until none is violated. The answer is the full hierarchy's: if x is lexicographically optimal
for a hierarchy with fewer rows and satisfies the dropped ones, it is optimal for the full one (each
level's optimal set over the larger feasible set contains x, and the dropped rows add no slack at x).
"""

from __future__ import annotations

import numpy as np

from .cascade import solve
from .levels import FEASIBILITY_TOL, Level, Solution

_ACTIVE_TOL = 1e-7  # relative: a row within this of a bound counts as active for the next solve


class WorkingSetSolver:
    """Keeps, per level name and size, the inequality rows to include in the next solve."""

    def __init__(self, max_rounds: int = 8):
        self.max_rounds = max_rounds
        self._keep: dict[tuple[str, int], np.ndarray] = {}

    def solve(self, levels: list[Level], n: int) -> Solution:
        # Only levels with inequality rows are screened (equality rows are always in).
        screened = [k for k, lvl in enumerate(levels) if not lvl.all_equality]
        keeps = {k: self._keep.get((levels[k].name, levels[k].rows), levels[k].is_equality) | levels[k].is_equality
                 for k in screened}
        rounds = 0
        while True:
            rounds += 1
            rows: list[np.ndarray | None] = [None] * len(levels)
            for k in screened:
                if not keeps[k].all():
                    rows[k] = keeps[k]
            sol = solve(levels, n, fallback=False, rows=rows)
            if not sol.ok:
                # Without screening, and with the PIQP fallback: the answer is then the full hierarchy's up
                # to the failed level (the screened one's may break a row it left out), and daqp often
                # solves on all rows what it called infeasible on the screened ones (05_12 at 3.7 s).
                sol = solve(levels, n)
                if not sol.ok:
                    sol.info["screening_rounds"] = rounds
                return sol
            added = False
            for k in screened:
                lvl, keep, Ax = levels[k], keeps[k], sol.values[k]
                tol = FEASIBILITY_TOL * (1 + np.abs(Ax))
                violated = ~keep & ((Ax < lvl.lb - tol) | (Ax > lvl.ub + tol))
                if violated.any():
                    keep |= violated
                    added = True
            if not added:
                break
            if rounds >= self.max_rounds:  # give up screening: every row
                keeps = {k: np.ones(levels[k].rows, dtype=bool) for k in screened}
        for k in screened:
            lvl, Ax = levels[k], sol.values[k]
            tol = _ACTIVE_TOL * (1 + np.abs(Ax))
            self._keep[(lvl.name, lvl.rows)] = (Ax <= lvl.lb + tol) | (Ax >= lvl.ub - tol)
        # The slacks are of every row: the rows left out hold at x (checked above).
        sol.info["screening_rounds"] = rounds
        return sol
