"""HQP speed on problems the size of Talos' inverse dynamics, three solvers side by side in one run.

* fast: dynamimic.hqp.solve (nullspace + daqp);
* reference: dynamimic.hqp.solve_reference (one ProxQP per level);
* weighted: one dense QP of the same rows, tasks weighted 1e-2 per level down (what TSID does), daqp.

Problem shape (n = 90 variables): level 1: 38 dynamics rows + 12 contact rows (equalities),
level 2: 16 inequalities (normal forces >= 0, friction-like two-sided rows), level 3: a 6-row task,
level 4: a 12-row task, level 5: a 32-row posture task. Tasks conflict (random targets), so the lower
levels are infeasible and the cascade has real work. Run: .venv/bin/python bench/hqp.py
Writes bench/results/hqp.json (median and p95 µs per solve).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import daqp  # noqa: E402
import numpy as np  # noqa: E402

from dynamimic.hqp import Level, solve, solve_reference  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def talos_size_problem(rng, n=90):
    levels = [Level.equality(rng.standard_normal((50, n)), rng.standard_normal(50), "dynamics+contact")]
    A = rng.standard_normal((16, n))
    levels.append(Level(A, np.r_[np.zeros(8), -np.ones(8)], np.r_[np.full(8, np.inf), np.ones(8)], "forces"))
    for m, name in ((6, "hand"), (12, "feet"), (32, "posture")):
        levels.append(Level.equality(rng.standard_normal((m, n)), rng.standard_normal(m), name))
    return levels, n


def weighted_qp(levels, n):
    """One QP: equalities/inequalities of level 1-2 hard, tasks as weighted least squares."""
    H = 1e-6 * np.eye(n)
    f = np.zeros(n)
    for k, lvl in enumerate(levels[2:]):
        w = 10.0 ** (-2 * k)
        H += w * lvl.A.T @ lvl.A
        f -= w * lvl.A.T @ lvl.lb
    hard = levels[:2]
    A = np.vstack([lvl.A for lvl in hard])
    lo = np.concatenate([lvl.lb for lvl in hard])
    hi = np.concatenate([lvl.ub for lvl in hard])
    sense = np.where(lo == hi, 5, 0).astype(np.intc)
    return daqp.solve(H, f, A, np.minimum(hi, 1e30), np.maximum(lo, -1e30), sense)


def time_us(fn, repeats):
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) * 1e6)
    return float(np.median(samples)), float(np.percentile(samples, 95))


def main() -> int:
    rng = np.random.default_rng(0)
    problems = [talos_size_problem(rng) for _ in range(20)]
    solvers = (("fast", solve, 20), ("reference", solve_reference, 3), ("weighted", weighted_qp, 20))
    samples = {name: ([], []) for name, _, _ in solvers}
    # problem by problem, the solvers in turn: this machine's speed drifts within minutes, and the
    # ratios should compare solves made seconds apart
    for levels, n in problems:
        for name, fn, reps in solvers:
            m, p = time_us(lambda: fn(levels, n), reps)
            samples[name][0].append(m)
            samples[name][1].append(p)
    results = {name: {"median_us": float(np.median(med)), "p95_us": float(np.median(p95))}
               for name, (med, p95) in samples.items()}
    diff = max(np.abs(solve(l, n).slack_norms - solve_reference(l, n).slack_norms).max() for l, n in problems)
    for name, r in results.items():
        print(f"{name:10s} median {r['median_us']:8.0f} µs   p95 {r['p95_us']:8.0f} µs")
    ratio_ref = results["reference"]["median_us"] / results["fast"]["median_us"]
    ratio_w = results["fast"]["median_us"] / results["weighted"]["median_us"]
    print(f"reference / fast = {ratio_ref:.1f}x   fast / weighted = {ratio_w:.2f}x   "
          f"max slack-norm difference fast vs reference {diff:.1e}   (aim: fast < 150 µs)")
    out = REPO / "bench" / "results" / "hqp.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"problem": "n=90; 50 eq | 16 ineq | 6 | 12 | 32 (5 levels)", **results,
                               "reference_over_fast": ratio_ref, "fast_over_weighted": ratio_w,
                               "max_slack_norm_difference": diff}, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
