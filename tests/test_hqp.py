"""The hierarchical QP (paper §III-A, eq. 12-14): properties, and the fast path against the reference."""

from __future__ import annotations

import time

import numpy as np
import pytest

from dynamimic.hqp import HqpInputError, Level, WorkingSetSolver, _cascade, solve, solve_reference

# Tolerances held: equality-only hierarchies match the closed-form cascade to 1e-7; on mixed random
# hierarchies the fast path and the reference agree on every level's slack norm to 1e-4 relative to
# the problem's largest slack norm. Both carry QP tolerances, the fast path a 1e-8 proximal term;
# most cases agree to 1e-7, the worst seen here (2.6e-5) is a degenerate level where daqp needed the
# proximal term raised to 1e-4. Levels that can hold exactly hold to 1e-7.
EQ_TOL = 1e-7
MIXED_REL_TOL = 1e-4


def pinv_cascade(levels, n):
    """Closed-form equality cascade: x_k = x_{k-1} + (A_k P)^+ (b_k − A_k x_{k-1}), P ← P − (A_k P)^+ A_k P."""
    x, P = np.zeros(n), np.eye(n)
    for lvl in levels:
        AP = lvl.A @ P
        U, sv, Vt = np.linalg.svd(AP, full_matrices=False)
        keep = sv > 1e-9  # absolute cut-off: A P vanishes once the levels above use every direction
        pinv = Vt[keep].T @ np.diag(1.0 / sv[keep]) @ U[:, keep].T
        x = x + pinv @ (lvl.lb - lvl.A @ x)
        P = P - pinv @ AP
    return x


@pytest.mark.parametrize("seed", range(20))
def test_equality_hierarchy_matches_nullspace_projections(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 30))
    levels = []
    for _ in range(int(rng.integers(1, 9))):
        m = int(rng.integers(1, 12))
        A = rng.standard_normal((m, n))
        if m > 2 and seed % 3 == 0:
            A[-1] = A[0] - A[1]  # redundant row
        levels.append(Level.equality(A, rng.standard_normal(m)))
    sol = solve(levels)
    assert sol.ok
    np.testing.assert_allclose(sol.x, pinv_cascade(levels, n), atol=EQ_TOL * (1 + np.abs(sol.x).max()))


def test_issue_example_three_levels():
    # n = 10; 3, 9 and 4 rows: the level-2 residual is the exact constrained least-squares optimum.
    rng = np.random.default_rng(0)
    levels = [Level.equality(rng.standard_normal((m, 10)), rng.standard_normal(m)) for m in (3, 9, 4)]
    sol = solve(levels)
    A1, b1, A2, b2 = levels[0].A, levels[0].lb, levels[1].A, levels[1].lb
    # Constrained LS by KKT: min ‖A2 x − b2‖ s.t. A1 x = b1.
    K = np.block([[A2.T @ A2, A1.T], [A1, np.zeros((3, 3))]])
    x_kkt = np.linalg.lstsq(K, np.r_[A2.T @ b2, b1], rcond=None)[0][:10]
    assert sol.slack_norms[0] < 1e-9
    assert sol.slack_norms[1] == pytest.approx(np.linalg.norm(A2 @ x_kkt - b2), abs=1e-9)


def random_hierarchy(rng):
    n = int(rng.integers(4, 20))
    levels = []
    for _ in range(int(rng.integers(1, 9))):
        m = int(rng.integers(0, 7))
        A = rng.standard_normal((m, n))
        if m > 1 and rng.random() < 0.3:
            A[-1] = 2.0 * A[0]                      # redundant row
        if rng.random() < 0.2:
            A[:, : n // 2] = 0.0                     # rank-deficient level
        c = rng.standard_normal(m)
        kind = rng.integers(4)
        if kind == 0:
            levels.append(Level.equality(A, c))
        elif kind == 1:
            levels.append(Level(A, c, np.full(m, np.inf)))       # one-sided
        elif kind == 2:
            levels.append(Level(A, c - 0.5, c + 0.5))             # two-sided
        else:
            lb, ub = c - 0.3, c + 0.3
            eq = rng.random(m) < 0.5
            ub[eq] = lb[eq]
            levels.append(Level(A, lb, ub))                       # mixed equality/inequality
    return levels, n


def test_fast_path_agrees_with_reference_on_random_mixed_hierarchies():
    rng = np.random.default_rng(2026)
    compared = repaired = 0
    for _ in range(150):
        levels, n = random_hierarchy(rng)
        fast, ref = solve(levels, n), solve_reference(levels, n)
        # Rank-deficient levels with redundant rows make degenerate vertices, where daqp breaks rows or
        # gives up; the repair (15 level QPs here) leaves no failure.
        assert fast.ok, fast.message
        repaired += fast.info["repaired"]
        if not ref.ok:  # ProxQP gives up on a few very degenerate cases
            continue
        compared += 1
        scale = 1.0 + ref.slack_norms.max(initial=0.0)
        np.testing.assert_allclose(fast.slack_norms, ref.slack_norms, atol=MIXED_REL_TOL * scale)
    assert compared >= 135 and repaired >= 1


def split_hierarchy(rng, damped: bool):
    """Levels shaped as the inverse dynamics' (x = (q̈, ρ)): rows on every variable (dynamics), rows on
    the first s only (contacts, then tasks, some damped), bounds on the last p (the forces)."""
    s, p = int(rng.integers(6, 14)), int(rng.integers(6, 14))
    n = s + p
    on_first = lambda m: np.hstack([rng.standard_normal((m, s)), np.zeros((m, p))])   # noqa: E731
    levels = [Level.equality(rng.standard_normal((3, n)), rng.standard_normal(3), "dynamics"),
              Level.equality(on_first(2), rng.standard_normal(2), "contacts"),
              Level(np.hstack([np.zeros((p, s)), np.eye(p)]), np.full(p, -0.2), np.full(p, np.inf), "forces")]
    for k in range(int(rng.integers(1, 4))):
        m = int(rng.integers(1, s))
        levels.append(Level.equality(on_first(m), 3.0 * rng.standard_normal(m), f"task {k}",
                                     damping=0.05 if damped and rng.random() < 0.5 else 0.0))
    levels.append(Level.equality(np.hstack([np.eye(s), np.zeros((s, p))]), np.zeros(s), "rest"))
    return levels, n, s


@pytest.mark.parametrize("damped", [False, True])
def test_the_split_free_variables_give_the_answer_of_the_unsplit_cascade(damped):
    """On hierarchies whose task rows leave the last variables alone, the fast path splits its free
    variables (info["split"]). In rotated variables x = Q y (Q orthogonal: the same least-norm and
    damped answers) every row is dense and there is no split. Both give the same x, and undamped, the
    reference cascade's slacks."""
    rng = np.random.default_rng(7 + damped)
    for _ in range(40):
        levels, n, s = split_hierarchy(rng, damped)
        fast = solve(levels, n)
        Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
        plain = solve([Level(lvl.A @ Q, lvl.lb, lvl.ub, lvl.name, lvl.damping) for lvl in levels], n)
        assert fast.ok and plain.ok
        assert fast.info["split"] == s and plain.info["split"] == 0
        np.testing.assert_allclose(fast.x, Q @ plain.x, rtol=0, atol=1e-7 * (1 + np.abs(fast.x).max()))
        if not damped:
            ref = solve_reference(levels, n)
            np.testing.assert_allclose(fast.slack_norms, ref.slack_norms, atol=MIXED_REL_TOL * (1 + ref.slack_norms.max()))


def test_lower_level_never_worsens_upper_and_no_feasible_improvement():
    rng = np.random.default_rng(7)
    for _ in range(30):
        levels, n = random_hierarchy(rng)
        sol = solve(levels, n)
        assert sol.ok
        # Dropping the lower levels never gives an upper level a smaller slack.
        for k in range(len(levels)):
            upper = solve(levels[: k + 1], n)
            assert sol.slack_norms[k] <= upper.slack_norms[k] + 1e-6 * (1 + upper.slack_norms[k])
        # Lexicographic optimality: random small perturbations never improve a level without
        # worsening a level above it.
        base = sol.slack_norms
        for _ in range(50):
            x = sol.x + 1e-3 * rng.standard_normal(n)
            norms = np.array([np.linalg.norm(l.violation(x)) for l in levels])
            for k in range(len(levels)):
                if norms[k] < base[k] - 1e-7:
                    assert np.any(norms[:k] > base[:k] + 1e-9), f"level {k} improved for free"
                    break
                if norms[k] > base[k] + 1e-9:
                    break


def test_all_compatible_levels_give_zero_slacks_and_least_norm_x():
    rng = np.random.default_rng(3)
    n = 12
    x_star = rng.standard_normal(n)
    A1, A2 = rng.standard_normal((3, n)), rng.standard_normal((4, n))
    levels = [Level.equality(A1, A1 @ x_star), Level(A2, A2 @ x_star - 1.0, A2 @ x_star + 1.0)]
    sol = solve(levels)
    assert np.all(sol.slack_norms < 1e-7) and sol.feasible_levels.all()
    # Least norm among A1 x = b1 (the inequalities are inactive there or hold): compare to reference.
    ref = solve_reference(levels)
    np.testing.assert_allclose(sol.x, ref.x, atol=1e-6)
    assert np.linalg.norm(sol.x) <= np.linalg.norm(x_star) + 1e-9


def test_infeasible_level_gets_least_squares_compromise_not_exception():
    A = np.array([[1.0, 0.0], [1.0, 0.0]])
    sol = solve([Level.equality(A, [0.0, 2.0]), Level.equality(np.eye(2), [5.0, 7.0])])
    assert sol.ok
    assert sol.x[0] == pytest.approx(1.0)      # compromise of x0 = 0 and x0 = 2
    assert sol.x[1] == pytest.approx(7.0)      # the free direction goes to level 2
    assert not sol.feasible_levels[0]


def test_empty_levels_and_many_levels():
    rng = np.random.default_rng(5)
    n = 8
    levels = [Level(np.zeros((0, n)), [], [])]
    levels += [Level.equality(rng.standard_normal((1, n)), rng.standard_normal(1)) for _ in range(10)]
    sol = solve(levels)
    assert sol.ok and len(sol.slacks) == 11
    assert np.all(sol.slack_norms[:9] < 1e-8)  # 8 independent rows fit exactly
    ref = solve_reference(levels)
    np.testing.assert_allclose(sol.slack_norms, ref.slack_norms, atol=1e-6)


def test_paper_structure_dynamics_contact_unilateral_then_conflicting_tasks():
    """dynamics ≺ contact ≺ f⊥ ≥ 0 ≺ task ≺ task, for a point mass on the floor (x = (a, f)).

    m a = f + m g (3 rows), a_z = 0 (contact), f_z >= 0; task 1 wants a_x = 1, task 2 wants a_x = −1 and
    f_z = −5 (pulling on the floor): task 2 must yield to task 1 and to unilaterality.
    """
    m, g = 2.0, np.array([0.0, 0.0, -9.81])
    A_dyn = np.hstack([m * np.eye(3), -np.eye(3)])
    levels = [
        Level.equality(A_dyn, m * g, "dynamics"),
        Level.equality(np.array([[0, 0, 1, 0, 0, 0.0]]), [0.0], "contact"),
        Level(np.array([[0, 0, 0, 0, 0, 1.0]]), [0.0], [np.inf], "f_perp >= 0"),
        Level.equality(np.array([[1.0, 0, 0, 0, 0, 0]]), [1.0], "task 1"),
        Level.equality(np.array([[1.0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 1.0]]), [-1.0, -5.0], "task 2"),
    ]
    sol = solve(levels)
    a, f = sol.x[:3], sol.x[3:]
    assert a[0] == pytest.approx(1.0) and a[2] == pytest.approx(0.0, abs=1e-9)
    assert f[2] == pytest.approx(m * 9.81)          # the floor carries the weight
    assert f[0] == pytest.approx(m * 1.0)           # friction force makes the acceleration
    assert sol.slack_norms[:4].max() < 1e-9 and sol.slack_norms[4] > 1.0
    np.testing.assert_allclose(sol.slack_norms, solve_reference(levels).slack_norms, atol=1e-6)


@pytest.mark.parametrize("make, message", [
    (lambda: Level(np.ones((2, 3)), np.zeros(3), np.zeros(2), "dyn"), "level 'dyn': A has 2 rows"),
    (lambda: Level(np.array([[np.nan, 1.0]]), [0.0], [1.0], "task"), "level 'task': A contains NaN"),
    (lambda: Level(np.ones((1, 2)), [1.0], [0.0], "limits"), "level 'limits': lb > ub in row 0"),
    (lambda: Level(np.ones((1, 2)), [np.nan], [0.0], "x"), "level 'x': lb or ub contains NaN"),
    (lambda: Level.equality(np.ones((2, 2)), [0.0, np.nan], "posture"), "level 'posture': lb or ub contains NaN"),
    (lambda: Level.equality(np.ones((2, 2)), [0.0, np.inf], "com"), "level 'com': a row bounded by lb = \\+inf"),
])
@pytest.mark.parametrize("solver", [solve, solve_reference])
def test_bad_levels_name_the_level(make, message, solver):
    """The shapes are checked when a level is made, the values when a solver is given it: the compiled
    cascade checks them itself, and the level is found and named on the way out."""
    good = Level(np.eye(2), np.zeros(2), np.ones(2), "good")
    with pytest.raises(HqpInputError, match=message):
        solver([good, make()], 2)


@pytest.mark.parametrize("solver", [solve, solve_reference, lambda levels, n: WorkingSetSolver().solve(levels, n)])
def test_a_level_made_from_arrays_of_wrong_shapes_is_named_by_the_solver(solver):
    """Level.of_arrays takes the arrays as they are (the control loop's levels); a solver given one whose
    bounds do not match A's rows names it."""
    good = Level(np.eye(2), np.zeros(2), np.ones(2), "good")
    bad = Level.of_arrays(np.eye(2), np.zeros(3), np.zeros(3), "task")
    with pytest.raises(HqpInputError, match="level 1 'task': A has shape \\(2, 2\\), lb \\(3,\\)"):
        solver([good, bad], 2)


def test_column_mismatch_names_the_level():
    with pytest.raises(HqpInputError, match="level 1 'b': A has 4 columns, expected at most 3"):
        solve([Level(np.ones((1, 3)), [0.0], [0.0], "a"), Level(np.ones((1, 4)), [0.0], [0.0], "b")], 3)


def test_a_level_narrower_than_the_variables_acts_on_the_leading_ones():
    """A level whose A has k < n columns is the level with A widened by zero columns: the fast cascade,
    screened or not, gives the same x to the bit (it widens A itself), the reference solver the same x,
    and the variables are counted from the widest level where n is not given."""

    rng = np.random.default_rng(5)
    narrowed = 0
    for _ in range(40):
        levels, n = random_hierarchy(rng)
        narrow, wide = [], []
        for lvl in levels:
            k = int(rng.integers(1, n + 1)) if lvl.rows else n
            A = lvl.A.copy()
            A[:, k:] = 0.0
            narrow.append(Level(A[:, :k].copy(), lvl.lb, lvl.ub, lvl.name))
            wide.append(Level(A, lvl.lb, lvl.ub, lvl.name))
            narrowed += k < n
        a, b = solve(narrow, n), solve(wide, n)
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_allclose(a.violations, b.violations, rtol=0, atol=1e-12)
        screened, full = WorkingSetSolver().solve(narrow, n), WorkingSetSolver().solve(wide, n)
        np.testing.assert_array_equal(screened.x, full.x)
        np.testing.assert_allclose(solve_reference(narrow, n).x, solve_reference(wide, n).x, atol=1e-6)
    assert narrowed > 50
    assert solve([Level.equality(np.ones((1, 2)), [1.0]), Level.equality(np.eye(3), np.zeros(3))]).x.size == 3


def test_the_last_solves_time_per_level_counts_the_levels_solved_and_fits_in_the_solve():
    """_cascade.last_level_times (bench/step.py's split of the HQP by level): one entry per level of the last
    solve, zero for a level without rows and for the levels below the one that leaves no variable free,
    and with the least-norm step's no more than the whole solve took."""
    rng = np.random.default_rng(3)
    n = 10
    levels = [Level.equality(rng.standard_normal((3, n)), rng.standard_normal(3), "first"),
              Level(np.zeros((0, n)), np.zeros(0), np.zeros(0), "empty"),
              Level(rng.standard_normal((4, n)), np.full(4, -0.1), np.full(4, 0.1), "bounds"),
              Level.equality(np.eye(n), rng.standard_normal(n), "all of x"),
              Level.equality(rng.standard_normal((2, n)), rng.standard_normal(2), "nothing left")]
    for solver in (lambda: solve(levels, n), lambda: WorkingSetSolver().solve(levels, n)):
        start = time.perf_counter()
        assert solver().ok
        wall = time.perf_counter() - start
        per_level, least_norm = _cascade.last_level_times()
        assert len(per_level) == len(levels)
        assert per_level[0] > 0 and per_level[2] > 0 and per_level[3] > 0
        assert per_level[1] == 0 and per_level[4] == 0
        assert least_norm >= 0 and sum(per_level) + least_norm <= wall


def test_working_set_screening_gives_the_full_hierarchys_answer():
    """WorkingSetSolver leaves out rows inactive at the last solve; over a drifting sequence of problems
    (as in a control loop) its slacks equal the plain solve's, and no row it left out is violated."""

    rng = np.random.default_rng(7)
    for _ in range(20):
        levels, n = random_hierarchy(rng)
        screened = WorkingSetSolver()
        for step in range(5):
            moved = [Level(lvl.A, lvl.lb + 0.05 * step, lvl.ub + 0.05 * step, lvl.name) for lvl in levels]
            full, fast = solve(moved, n), screened.solve(moved, n)
            if not (full.ok and fast.ok):
                continue
            scale = 1.0 + full.slack_norms.max(initial=0.0)
            np.testing.assert_allclose(fast.slack_norms, full.slack_norms, atol=MIXED_REL_TOL * scale)


def test_warm_started_qps_give_the_cold_answers_in_fewer_iterations():
    """WorkingSetSolver starts each level's QP from the rows active at the same QP's last answer, first
    as its working set (answered where the KKT conditions hold there), else as daqp's start: over a
    slowly drifting sequence whose answers hold 10-20 bounds active, its answers are those of the same
    solver started cold, with QPs answered by the guessed working set at every step and in fewer daqp
    iterations."""

    rng = np.random.default_rng(3)
    n = 30
    A, B = rng.standard_normal((20, n)), rng.standard_normal((3, n))
    b0 = 3.0 * rng.standard_normal(20)
    warm, cold = WorkingSetSolver(), WorkingSetSolver(warm_start=False)
    iterations = {"warm": 0, "cold": 0}
    guessed = 0
    active = []
    for step in range(40):
        drift = 0.02 * step * np.sin(np.arange(20) + 0.1 * step)
        levels = [Level(np.eye(n), np.zeros(n), np.full(n, np.inf), "bounds"),
                  Level.equality(B, np.ones(3), "few rows"),                       # the slack QP's site
                  Level.equality(A, b0 + drift, "many rows", damping=0.03)]         # the least-distance one
        hot, fresh = warm.solve(levels, n), cold.solve(levels, n)
        assert hot.ok and fresh.ok
        np.testing.assert_allclose(hot.x, fresh.x, rtol=0, atol=1e-8)
        iterations["warm"] += hot.info["qp_iterations"]
        iterations["cold"] += fresh.info["qp_iterations"]
        guessed += hot.info["qp_guessed"] > 0
        active.append(int((hot.x < 1e-9).sum()))
    assert 10 <= np.median(active) <= 25
    assert guessed >= 39   # (not the first step: nothing to guess from)
    # where the active set changed (7 times), the guess was refused and daqp found the new one
    assert 0 < iterations["warm"] < 0.6 * iterations["cold"], iterations


def test_damped_level_is_damped_least_squares_in_the_free_space():
    """Level.damping λ: the level minimises ‖A x − b‖² + λ²‖Δx‖² over what the levels above leave
    free (closed form through the nullspace basis), and holds its rows at the values reached."""
    rng = np.random.default_rng(5)
    n = 9
    top = Level.equality(rng.normal(size=(3, n)), rng.normal(size=3), "top")
    A = rng.normal(size=(4, n))
    A[3] = A[2] + 1e-3 * rng.normal(size=n)   # nearly dependent rows: a small singular value
    b = rng.normal(size=4)
    lam = 0.1
    sol = solve([top, Level.equality(A, b, "damped", damping=lam), Level.equality(np.eye(n), np.zeros(n), "rest")], n)
    x_top = np.linalg.lstsq(top.A, top.lb, rcond=None)[0]
    Z = np.linalg.svd(top.A)[2][3:].T
    C = A @ Z
    z = np.linalg.solve(C.T @ C + lam**2 * np.eye(Z.shape[1]), C.T @ (b - A @ x_top))
    assert np.allclose(A @ sol.x, A @ (x_top + Z @ z), atol=1e-9)
    assert np.allclose(top.A @ sol.x, top.lb, atol=1e-9)
    exact = solve([top, Level.equality(A, b, "exact"), Level.equality(np.eye(n), np.zeros(n), "rest")], n)
    assert np.linalg.norm(sol.x) < 0.1 * np.linalg.norm(exact.x)   # the near-singular direction is not bought


def test_a_many_row_damped_level_fixes_the_directions_its_rows_span_and_no_more():
    """A damped level of many rows (a posture: LDP_MIN_ROWS or more) fixes every free direction where its
    rows are independent there (its nullspace then made without a QR, from its normal equations), and
    where they are dependent only the directions they span: the level below moves in the others."""
    rng = np.random.default_rng(3)
    n, lam = 12, 0.03
    top = Level.equality(rng.normal(size=(2, n)), rng.normal(size=2), "top")
    below = Level.equality(np.eye(n), rng.normal(size=n), "below")
    x_top = np.linalg.lstsq(top.A, top.lb, rcond=None)[0]
    Z = np.linalg.svd(top.A)[2][2:].T   # the 10 free directions
    for rank in (10, 6):   # 16 rows independent on the free directions, then spanning 6 of them
        A = rng.normal(size=(16, rank)) @ rng.normal(size=(rank, n))
        b = rng.normal(size=16)
        sol = solve([top, Level.equality(A, b, "many", damping=lam), below], n)
        C = A @ Z
        x_mid = x_top + Z @ np.linalg.solve(C.T @ C + lam**2 * np.eye(10), C.T @ (b - A @ x_top))
        left = Z @ np.linalg.svd(C)[2][rank:].T   # what the level leaves free
        expected = x_mid + left @ np.linalg.lstsq(left, below.lb - x_mid, rcond=None)[0] if rank < 10 else x_mid
        assert np.abs(sol.x - expected).max() < 1e-9, rank
        assert np.abs(A @ sol.x - A @ x_mid).max() < 1e-9
    assert np.abs(sol.x - x_mid).max() > 0.1   # the dependent level left the one below room to move


def test_a_many_row_damped_level_under_held_rows_is_the_damped_qp(monkeypatch):
    """A damped equality level of many rows (a posture) whose damped least-squares answer breaks a held
    row: the cascade solves min ‖A x − b‖² + λ²‖x‖² over the held rows (x0 = 0, where the satisfied top
    level left it) as a least-distance problem; the answer is that QP's, solved here by ProxQP, and
    the same as the (z, w) form's."""
    import proxsuite
    from dynamimic.hqp import cascade

    rng = np.random.default_rng(11)
    n, m, lam = 30, 20, 0.1
    top = Level(rng.standard_normal((8, n)), np.full(8, -np.inf), np.ones(8), "held")   # 0 satisfies it
    A, b = rng.standard_normal((m, n)), 3.0 * rng.standard_normal(m)
    free = np.linalg.solve(A.T @ A + lam**2 * np.eye(n), A.T @ b)
    assert (top.A @ free > 1.0 + 1e-3).any()   # the unconstrained answer breaks held rows: a QP is needed
    levels = [top, Level.equality(A, b, "posture", damping=lam)]
    sol = solve(levels, n)
    assert sol.ok and sol.info["least_distance"] == 1
    qp = proxsuite.proxqp.dense.QP(n, 0, 8)
    qp.settings.eps_abs = 1e-12
    qp.init(A.T @ A + lam**2 * np.eye(n), -A.T @ b, None, None, top.A, np.full(8, -1e20), np.ones(8))
    qp.solve()
    assert np.abs(sol.x - qp.results.x).max() < 1e-7 * (1 + np.abs(qp.results.x).max())
    monkeypatch.setattr(cascade, "LDP_MIN_ROWS", m + 1)   # the (z, w) form instead
    zw = solve(levels, n)
    assert zw.info["least_distance"] == 0
    assert np.abs(zw.x - sol.x).max() < 1e-7 * (1 + np.abs(sol.x).max())


def test_a_level_where_both_qp_solvers_fail_is_held_and_the_levels_below_still_solve(monkeypatch):
    """Where daqp and PIQP both give up on a level, the answer keeps the levels above, does not
    worsen that level from where they left it, still solves the levels below, and says which failed."""
    from dynamimic.hqp import cascade

    rng = np.random.default_rng(7)
    n = 12
    top = Level.equality(rng.standard_normal((3, n)), rng.standard_normal(3), "top")
    x_top = np.linalg.lstsq(top.A, top.lb, rcond=None)[0]
    A = rng.standard_normal((4, n))
    forced = Level(A, A @ x_top + 1.0, np.full(4, np.inf), "forced")   # violated by 1 at x_top
    below = Level.equality(rng.standard_normal((3, n)), rng.standard_normal(3), "below")
    monkeypatch.setattr(cascade, "SIMULATED_FAILURES", (1,))   # the level "forced"
    sol = solve([top, forced, below], n)
    assert sol.status == "solver_failure" and sol.failed_level == 1 and "level 1" in sol.message
    assert np.linalg.norm(sol.slacks[0]) < 1e-9
    assert np.linalg.norm(sol.slacks[1]) <= np.linalg.norm(forced.violation(x_top)) + 1e-9
    assert np.linalg.norm(sol.slacks[2]) < 1e-7      # 12 variables: room for the level below (QP ε 1e-8)


def test_the_interior_point_fallback_solves_a_degenerate_vertex_the_same_every_time():
    """The last resort on a level where daqp fails: the (z, w) QP with a semidefinite cost, at a vertex
    where 8 held rows of rank 3 are active. It reaches the reference cascade's slack, keeps the held rows,
    and gives the same bits on every call (ProxQP, its predecessor, did not)."""
    from dynamimic.hqp import cascade

    rng = np.random.default_rng(3)
    r, m = 6, 4
    Ah = rng.standard_normal((8, 3)) @ rng.standard_normal((3, r))   # 8 rows, rank 3, all active at z = 0
    C, d = Ah[:m], rng.uniform(0.5, 1.5, m)   # asks A_h z > 0 of held rows that say <= 0
    H = np.diag(np.r_[np.zeros(r), np.ones(m)])
    A = np.block([[C, -np.eye(m)], [Ah, np.zeros((8, m))]])
    lo, hi = np.r_[d, np.full(8, -1e30)], np.r_[d, np.zeros(8)]
    answers = [cascade._interior_point(H, A, lo, hi) for _ in range(50)]   # ProxQP: 2 answers in 50
    assert all(y is not None and np.array_equal(y, answers[0]) for y in answers)
    z, w = answers[0][:r], answers[0][r:]
    assert (Ah @ z <= 1e-7).all() and np.allclose(C @ z - w, d, atol=1e-7)
    ref = solve_reference([Level(Ah, np.full(8, -np.inf), np.zeros(8), "held"), Level.equality(C, d, "level")], r)
    assert np.linalg.norm(ref.slacks[1]) == pytest.approx(np.linalg.norm(d), rel=1e-6)   # C z = 0 at best
    assert np.linalg.norm(w) == pytest.approx(np.linalg.norm(d), rel=1e-6)


def test_a_level_known_feasible_is_met_exactly_where_the_slack_qp_is_biased():
    """A row that only a large x can meet (a small singular value): the slack QP's proximal term leaves
    it violated by about ε/σ² of its target; flagged `feasible`, it is met as a constraint, and the
    levels below still get their optimum."""
    n = 4
    A = np.zeros((1, n))
    A[0, 0] = 1e-3   # x0 >= 1000 meets it
    below = Level.equality(np.eye(n)[1:2], [2.0], "below")
    biased = solve([Level(A, [1.0], [np.inf], "far"), below], n)
    assert biased.slacks[0][0] > 1e-3        # the bias this flag removes (ε = 1e-8, σ = 1e-3: ~1 %)
    exact = solve([Level(A, [1.0], [np.inf], "far", feasible=True), below], n)
    assert exact.ok and exact.slacks[0][0] < 1e-8 and exact.x[0] == pytest.approx(1000.0, rel=1e-8)   # held to 1e-9 relative
    assert np.linalg.norm(exact.slacks[1]) < 1e-9
    # rows that cannot all hold: the constrained solve finds none, and the level is solved as any other
    clash = Level(np.vstack([np.eye(n)[:1], -np.eye(n)[:1]]), [1.0, 1.0], [np.inf, np.inf], "clash", feasible=True)
    sol = solve([clash, below], n)
    assert sol.ok and np.linalg.norm(sol.slacks[0]) == pytest.approx(np.sqrt(2.0), rel=1e-6)


@pytest.mark.parametrize("fault", ["broken answer", "infeasible"])
def test_where_daqp_breaks_rows_or_calls_a_feasible_level_infeasible_the_repair_gives_its_answer(monkeypatch, fault):
    """daqp's two failures at degenerate vertices (05_02's single-support posture level), made on every level
    QP: an answer that breaks held rows, and "infeasible" where z = 0 is feasible. The primal active-set
    repair, started from daqp's multipliers or from z = 0, gives the answer daqp gives without the fault."""
    from dynamimic.hqp import cascade

    rng = np.random.default_rng(5)
    hierarchies = [random_hierarchy(rng) for _ in range(40)]
    clean = [solve(levels, n) for levels, n in hierarchies]
    monkeypatch.setattr(cascade, "SIMULATED_DAQP_FAULT", fault)
    repaired = 0
    for (levels, n), expected in zip(hierarchies, clean):
        if not expected.ok:
            continue
        sol = solve(levels, n)
        assert sol.ok
        repaired += sol.info["repaired"]
        scale = 1.0 + expected.slack_norms.max(initial=0.0)
        np.testing.assert_allclose(sol.slack_norms, expected.slack_norms, atol=1e-9 * scale)
    assert repaired >= 100   # the repair, not PIQP, answered (120 level QPs here)


@pytest.mark.parametrize("fault", ["broken answer", "infeasible"])
@pytest.mark.parametrize("least_distance", [False, True])
def test_the_repair_finds_the_optimum_at_a_vertex_where_more_rows_are_active_than_variables_are_free(
        monkeypatch, fault, least_distance):
    """Held rows a_i·x >= 1, 12 of rank 4 on the 4 free variables, all active at the optimum p of a level
    min ‖x‖² below them (p = Σ κ_i a_i with κ_i > 0: the KKT conditions, so p is the answer); daqp made to
    fail on every level QP. The repair reaches p from daqp's multipliers or from z = 0, in both forms of the
    level's QP, and keeps every held row."""
    from dynamimic.hqp import cascade

    rng = np.random.default_rng(8)
    n = 6
    p = np.array([1.0, -0.5, 0.8, 0.3, 0.0, 0.0])
    basis = np.linalg.qr(rng.standard_normal((4, 4)))[0]
    directions = np.vstack([basis, -basis, basis[:2] + basis[2:], -(basis[:2] + basis[2:])])   # they sum to 0
    across = directions - np.outer(directions @ p[:4], p[:4]) / (p @ p)   # orthogonal to p
    rows = np.zeros((12, n))
    rows[:, :4] = p[:4] / (p @ p) + 0.1 * across   # a_i·p = 1; p = |p|²/12 Σ a_i
    assert np.allclose(rows @ p, 1.0) and np.linalg.matrix_rank(rows) == 4
    levels = [Level.equality(np.eye(n)[4:], np.zeros(2), "top"),
              Level(rows, np.ones(12), np.full(12, np.inf), "held"),
              Level.equality(np.eye(n), np.zeros(n), "least norm", damping=1e-3)]
    monkeypatch.setattr(cascade, "LDP_MIN_ROWS", 1 if least_distance else 100)
    monkeypatch.setattr(cascade, "SIMULATED_DAQP_FAULT", fault)
    sol = solve(levels, n)
    assert sol.ok and sol.info["repaired"] == 2 and sol.info["least_distance"] == int(least_distance)
    assert (rows @ sol.x >= 1.0 - 1e-7).all()
    np.testing.assert_allclose(sol.x, p, atol=1e-7)
