"""The contact schedule made feasible for the balance: lift-offs delayed, too-short swings dropped."""

from __future__ import annotations

import numpy as np
import pytest

from dynamimic.analysis.metrics import swings_changed
from dynamimic.control import ReferenceTrajectory
from dynamimic.control.balance import SHIFT_PREVIEW
from dynamimic.control.loop import phase_schedules
from dynamimic.control.stack import ContactSchedule, Window
from dynamimic.control.steps import MIN_SWING, feasible_schedules

INF = np.inf


def swings(schedule: ContactSchedule):
    """(lift-off, landing) of each gap between the windows, and of a last lift-off with no landing."""
    ws = schedule.windows
    out = [(a.end, b.start) for a, b in zip(ws, ws[1:])]
    if ws and np.isfinite(ws[-1].end):
        out.append((ws[-1].end, INF))
    return out


def check_feasible(original: list[ContactSchedule], schedules: list[ContactSchedule]) -> None:
    """Every lift-off comes after another sole has been down SHIFT_PREVIEW s (from t = 0 at the
    latest), which stays down until the landing; each swing lasts MIN_SWING s; every landing is one
    of the original ones; every instant of contact in the original is one here."""
    for k, s in enumerate(schedules):
        landings = {b for _, b in swings(original[k])}
        for lift, landing in swings(s):
            assert landing in landings
            assert landing - lift >= MIN_SWING - 1e-12
            others = [w for j, o in enumerate(schedules) if j != k for w in o.windows]
            assert any(max(w.start, 0.0) <= lift - SHIFT_PREVIEW + 1e-12 and w.end >= landing for w in others), \
                (s.frame, lift, landing)
        for w in original[k].windows:
            probe = [x for x in (w.start, w.end, (w.start + w.end) / 2) if np.isfinite(x)]
            assert all(s.active(x) for x in probe)


def test_a_lift_off_right_after_the_other_sole_lands_waits_for_the_weight_shift():
    left = ContactSchedule("left", [Window(-INF, 1.0), Window(1.4, INF)])
    right = ContactSchedule("right", [Window(-INF, 1.6), Window(2.6, INF)])
    new, changes = feasible_schedules([left, right])
    assert new[0].windows == left.windows        # the left lifts from a long double support
    assert new[1].windows == [Window(-INF, 1.4 + SHIFT_PREVIEW), Window(2.6, INF)]
    assert [(c.frame, c.new_lift_off) for c in changes] == [("right", pytest.approx(2.0))]


def test_a_swing_left_too_short_by_the_wait_is_dropped_and_both_soles_never_lift_at_once():
    # a pirouette-like quick step: the right lifts 0.25 s after the left lands; then a jump: both lift
    left = ContactSchedule("left", [Window(-INF, 4.67), Window(4.93, 8.0), Window(8.5, INF)])
    right = ContactSchedule("right", [Window(-INF, 5.18), Window(5.46, 8.01), Window(8.49, INF)])
    new, changes = feasible_schedules([left, right])
    check_feasible([left, right], new)
    assert new[1].windows == [Window(-INF, INF)]  # both of the right's swings are dropped
    assert new[0].windows == left.windows
    assert [c.new_lift_off for c in changes] == [None, None]


@pytest.mark.parametrize("clip", ["cmu_05_02_dance.bvh", "cmu_05_09_dance.bvh", "cmu_05_12_dance.bvh",
                                  "cmu_07_06_walk.bvh", "cmu_02_04_jump_balance.bvh"])
def test_the_schedules_of_the_shared_clips_become_feasible(clip, talos):
    from conftest import MOCAP_DIR, require_shared_data
    from dynamimic.mocap import load_mocap
    from dynamimic.retarget.cache import cached_retarget

    require_shared_data()
    path = MOCAP_DIR / clip
    reference, _, _ = cached_retarget(load_mocap(path), talos, path, None)
    original = phase_schedules(talos, ReferenceTrajectory(reference, talos))
    new, changes = feasible_schedules(original)
    check_feasible(original, new)
    kept = sum(len(swings(s)) for s in new)
    dropped = sum(c.new_lift_off is None for c in changes)
    assert kept + dropped == sum(len(swings(s)) for s in original)


def lifting_left(talos, lift: float, land: float, duration: float):
    """A standing reference whose phases lift the left sole over [lift, land]."""
    from dynamimic.control.reference import standing_reference

    motion = standing_reference(talos, duration)
    left = motion.contact_frames.index("left_sole_link")
    motion.contact[(motion.t > lift) & (motion.t < land), left] = False
    return ReferenceTrajectory(motion, talos)


@pytest.mark.parametrize("balance_kp", [100.0, 0.0])
def test_a_sole_lifts_only_once_the_weight_is_on_the_other(talos, balance_kp):
    """With the balance task the weight is on the right sole by the lift-off and the left lifts on time;
    without it the COM stays between the feet, the lift-off waits, and the swing is dropped (the sole
    stays down): in both runs the robot stays up and the physics holds."""
    from dynamimic.control import default_stack, run_inverse_dynamics
    from test_dynamics import check_physics

    reference = lifting_left(talos, 1.0, 2.0, 2.5)
    motion = run_inverse_dynamics(talos, reference, default_stack(talos, reference, balance_kp=balance_kp))
    left = motion.contact_frames.index("left_sole_link")
    off = motion.t[~motion.contact_active[:, left]]
    changed = swings_changed(motion, talos, reference)   # what metrics.json reports
    if balance_kp > 0:
        assert off.size and abs(off[0] - 1.0) < 0.02 and abs(off[-1] - 2.0) < 0.02
        assert changed == []
    else:
        assert off.size == 0
        assert [(c["frame"], c["run_lift_off_s"]) for c in changed] == [("left_sole_link", None)]
        assert abs(changed[0]["lift_off_s"] - 1.0) < 0.02 and abs(changed[0]["landing_s"] - 2.0) < 0.02
    assert motion.hqp_failures == 0
    assert motion.q[:, 2].min() > motion.q[0, 2] - 0.03
    check_physics(motion, talos, stride=25)
