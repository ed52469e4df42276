"""Levels of a hierarchy and the solution type shared by both solvers."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _cascade

# A row violated by more than this at a level's optimum is fixed at its value for the levels below; a
# smaller violation is QP round-off on an active row, which stays an inequality (widened to hold it).
VIOLATED_TOL = 1e-6  # relative: times (1 + |A x|)
_FLOAT64 = np.dtype(np.float64)


class HqpInputError(ValueError):
    """A level is malformed (shape, NaN/inf in A, lb > ub); the message names the level."""


@dataclass
class Level:
    """Rows lb <= A x <= ub of one priority level (lb == ub: equality; ±inf: one-sided).

    `damping` λ > 0 makes the level a damped least-squares one: it minimises ‖w‖² + λ²‖Δx‖² over what
    the levels above leave free, so a direction that moves its rows only a little (a small singular
    value, near a singularity) is not bought with a huge Δx. λ = 0 (default) is the exact cascade; the
    reference solver only knows that one.

    `feasible` says the caller knows the rows to hold together with the levels above (in the inverse
    dynamics: the force bounds, which a free fall satisfies). The fast solver then looks for a point
    that meets them as constraints, the least change from where the levels above left x, before the
    slack QP: that QP's proximal term ε‖z‖² biases its answer by about ε/σ² of the level's violation, σ
    the rows' smallest singular value on the free variables, which left force bounds violated by 1e-5
    (05_09 at 5.2 s) where none need be. The answer is the same where both succeed (the slack QP's ε → 0
    limit); where the constrained solve fails, the level is solved as any other.

    A may have fewer columns than the hierarchy has variables: its rows then act on the leading ones and
    are zero on the others (the inverse dynamics' task rows, on q̈ and not on the contact forces, so
    that they are not widened with zeros at every step).

    The shapes are checked here; the values (NaN or inf in A, NaN in the bounds, lb > ub, an impossible
    infinite bound) when a solver is given the level, which then raises HqpInputError naming it: the
    compiled cascade checks every level of every solve in one pass, where a check here cost the control
    loop ~7 µs a level, ten levels a step.
    """

    A: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    name: str = ""
    damping: float = 0.0
    feasible: bool = False

    def __post_init__(self):
        # (the inverse dynamics builds ~10 levels a step, already float64 arrays: conversions skipped;
        # the compiled cascade copies a non-contiguous one itself)
        A, lb, ub = self.A, self.lb, self.ub
        if type(A) is not np.ndarray or A.dtype is not _FLOAT64 or A.ndim != 2:
            A = np.asarray(A, dtype=float)
            if A.ndim != 2:
                A = np.atleast_2d(A)
                if A.size == 0:
                    A = A.reshape(0, A.shape[-1] if A.ndim == 2 else 0)
            self.A = A
        if type(lb) is not np.ndarray or lb.dtype is not _FLOAT64 or lb.ndim != 1:
            self.lb = lb = np.asarray(lb, dtype=float).reshape(-1)
        if type(ub) is not np.ndarray or ub.dtype is not _FLOAT64 or ub.ndim != 1:
            self.ub = ub = np.asarray(ub, dtype=float).reshape(-1)
        m = A.shape[0]
        if lb.shape != (m,) or ub.shape != (m,):
            raise HqpInputError(f"{self._label}: A has {m} rows but lb has {lb.size} and ub {ub.size}")

    def check(self) -> None:
        """Raise HqpInputError, naming the level, where its values cannot be solved (see the class)."""
        problem, row = _cascade.check_level(self.A, self.lb, self.ub)
        if problem:
            raise HqpInputError(f"{self._label}: {self._problem(problem, row)}")

    @property
    def is_equality(self) -> np.ndarray:
        """Per row: lb == ub."""
        return self.lb == self.ub

    def _problem(self, code: int, row: int) -> str:
        """What check_level found (native/cascade.cpp, level_problem)."""
        if code == 1:
            return "A contains NaN or inf"
        if code == 2:
            return "lb or ub contains NaN"
        if code == 3:
            return f"lb > ub in row {row} ({self.lb[row]} > {self.ub[row]})"
        return f"a row bounded by lb = +inf or ub = -inf can never hold (row {row})"

    @property
    def _label(self) -> str:
        return f"level {self.name!r}" if self.name else "level"

    @classmethod
    def equality(cls, A, b, name: str = "", damping: float = 0.0) -> "Level":
        b = np.asarray(b, dtype=float)
        return cls(A, b, b, name, damping)   # (one array for both: no solver writes a level's bounds)

    @classmethod
    def of_arrays(cls, A: np.ndarray, lb: np.ndarray, ub: np.ndarray, name: str, damping: float = 0.0,
                  feasible: bool = False) -> "Level":
        """A level from float64 arrays already of its shapes (A 2-D, lb and ub 1-D of A's rows), taken as
        they are: no conversion and no shape check, which the solvers make anyway. For a caller that
        builds the arrays itself (the inverse dynamics makes ~9 levels at every control step, where
        __init__'s checks cost ~1.5 µs a level)."""
        level = object.__new__(cls)
        level.__dict__.update(A=A, lb=lb, ub=ub, name=name, damping=damping, feasible=feasible)
        return level

    @property
    def rows(self) -> int:
        return self.A.shape[0]

    def values(self, x: np.ndarray) -> np.ndarray:
        """A x (x of the hierarchy's size, A's columns its leading ones)."""
        return self.A @ x[:self.A.shape[1]]

    def widened(self, n: int) -> np.ndarray:
        """A on all n variables (zero columns added)."""
        return self.A if self.A.shape[1] == n else np.hstack([self.A, np.zeros((self.rows, n - self.A.shape[1]))])

    def violation(self, x: np.ndarray) -> np.ndarray:
        """w: how much each row is violated at x (0 where it holds)."""
        Ax = self.values(x)
        return np.maximum(0.0, np.maximum(self.lb - Ax, Ax - self.ub))

    def rows_to_fix(self, x: np.ndarray) -> np.ndarray:
        """Rows whose value is unique at this level's optimum x: equalities and violated rows.

        Both solvers hold these rows at their value for the levels below; the other rows stay
        inequalities. Violations under VIOLATED_TOL·(1 + |A x|) are QP round-off on an active row.
        """
        return self.is_equality | (self.violation(x) > VIOLATED_TOL * (1.0 + np.abs(self.values(x))))


@dataclass
class Solution:
    x: np.ndarray
    violations: np.ndarray            # how much each row is violated at x, every level's rows in turn
    ends: list[int]                   # where each level's rows end in `violations`
    worst: list[float]                # per level: its largest violation (0.0 for a level without rows)
    status: str = "optimal"           # "optimal" or "solver_failure"
    failed_level: int | None = None   # the level where the QP solver failed, if any
    message: str = ""
    info: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "optimal"

    @property
    def slacks(self) -> list[np.ndarray]:
        """Per level: the violation of each of its rows at x. (Split on demand: the control loop reads
        `worst` only, and ten arrays a step cost it ~10 µs.)"""
        return np.split(self.violations, self.ends[:-1]) if self.ends else []

    @property
    def slack_norms(self) -> np.ndarray:
        return np.array([np.linalg.norm(w) for w in self.slacks])

    @property
    def feasible_levels(self) -> np.ndarray:
        """Per level: True when every row holds (an infeasible level gets its least-squares compromise)."""
        return np.array([w <= 1e-7 for w in self.worst])


def make_solution(levels: list[Level], x: np.ndarray, status: str = "optimal", failed: int | None = None,
                  message: str = "", info: dict | None = None) -> Solution:
    slacks = [lvl.violation(x) for lvl in levels]
    return Solution(x, np.concatenate(slacks) if slacks else np.zeros(0), np.cumsum([w.size for w in slacks]).tolist(),
                    [float(w.max(initial=0.0)) for w in slacks], status, failed, message, info or {})


def check_levels(levels: list[Level], n: int | None) -> int:
    """The number of variables, after checking every level's columns and values (HqpInputError names
    the first level that fails)."""
    n = number_of_variables(levels, n)
    for k, lvl in enumerate(levels):
        m = lvl.A.shape[0] if lvl.A.ndim == 2 else -1
        if m < 0 or lvl.lb.shape != (m,) or lvl.ub.shape != (m,):   # (a level made by of_arrays is not checked)
            raise HqpInputError(f"level {k} {lvl.name!r}: A has shape {lvl.A.shape}, lb {lvl.lb.shape} and ub "
                                f"{lvl.ub.shape}: expected a 2-D A and one bound of each a row")
        if lvl.A.shape[1] > n and lvl.rows:
            raise HqpInputError(f"level {k} {lvl.name!r}: A has {lvl.A.shape[1]} columns, expected at most {n}")
        lvl.check()
    return n


def number_of_variables(levels: list[Level], n: int | None) -> int:
    """n, or where it is None the most columns of a level with rows (of the first level, where none has)."""
    if n is not None:
        return n
    if not levels:
        raise HqpInputError("no levels and no n: the number of variables is unknown")
    return max((lvl.A.shape[1] for lvl in levels if lvl.rows), default=levels[0].A.shape[1])
