"""Screening of inequality rows: solve with the rows likely to be active, verify the rest.

In a control loop most inequality rows (unilaterality, friction, torque and joint limits) are far from
their bounds. `WorkingSetSolver` solves the hierarchy with only the inequality rows that were active at
the previous solve, then checks every dropped row at the solution and re-solves with the violated ones
added, until none is violated. Each level's QPs start from the rows active at the same QPs' answers
of the previous solve (native/daqp_qp.h, Screening): taken as the working set, their equality-constrained
minimiser is the QP's optimum wherever the KKT conditions hold there (guessed_answer; Solution.info
["qp_guessed"] counts them, most QPs of a control step), else daqp starts from them and finds in a few
iterations the working set it built in tens. The answer is the full hierarchy's: if x is lexicographically optimal
for a hierarchy with fewer rows and satisfies the dropped ones, it is optimal for the full one (each
level's optimal set over the larger feasible set contains x, and the dropped rows add no slack at x).
"""

from __future__ import annotations

from . import _cascade
from .cascade import solve_screened
from .levels import Level, Solution


class WorkingSetSolver:
    """Keeps, per level name and size, the inequality rows to include in the next solve (those active at
    the last one, within 1e-7 relative of a bound), in the compiled cascade's memory, where the rounds
    run too (native/cascade.cpp, Screening and screened_solve): a left-out row violated by more than
    1e-9 (1 + |A x|) is added back, every row after `max_rounds` rounds, and a screened solve that fails
    is redone on every row with the PIQP fallback."""

    def __init__(self, max_rounds: int = 8, warm_start: bool = True):
        self.max_rounds = max_rounds
        self.warm_start = warm_start
        self._memory = _cascade.Screening()

    def solve(self, levels: list[Level], n: int) -> Solution:
        # (only levels with inequality rows are screened, their equality rows always in)
        return solve_screened(levels, n, self.max_rounds, self._memory, self.warm_start)
