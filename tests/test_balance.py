"""The start put over the soles, the balance target's weight shift, and the swing foot's landing."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import ConvexHull

from dynamimic.control import ReferenceTrajectory
from dynamimic.control.balance import (BALANCE_MARGIN, SHIFT_LEAD, SHIFT_PREVIEW, SWITCH_BLEND, BalanceTask,
                                        _hull_edges, over_the_soles, projected)
from dynamimic.control.contacts import flat_on_floor
from dynamimic.control.reference import standing_reference
from dynamimic.control.stack import ContactSchedule, Window
from dynamimic.control.swing import POSITION, SwingTask, SwingTrajectory
from dynamimic.control.tasks import State


def sole_points(robot, data, frames):
    return np.vstack([c.vertices @ data.oMf[c.frame_id].rotation.T + data.oMf[c.frame_id].translation
                      for c in robot.contacts if c.frame in frames])[:, :2]


def depth_inside(point, points) -> float:
    """How far the point lies inside the hull of the points (negative outside)."""
    eq = ConvexHull(points).equations
    return float(-(eq[:, :2] @ point + eq[:, 2]).max())


def state_at(robot, q, t=0.0) -> State:
    data = robot.model.createData()
    v = np.zeros(robot.nv)
    pin.computeAllTerms(robot.model, data, q, v)
    pin.updateFramePlacements(robot.model, data)
    pin.centerOfMass(robot.model, data, q, v)
    return State(t, q, v, robot.model, data)


def balance_on(talos, left_windows, duration=3.0):
    """The balance task over the standing reference, the left sole in contact over `left_windows` and
    the right always, its state taken at the start; and the schedules (the tests change them)."""
    reference = ReferenceTrajectory(standing_reference(talos, duration), talos)
    left, right = (c.frame for c in talos.contacts)
    schedules = [ContactSchedule(left, left_windows), ContactSchedule(right, [Window(-np.inf, np.inf)])]
    task = BalanceTask("balance", talos, reference, schedules, 100.0)
    state = state_at(talos, reference.configuration(0.0))
    task.rows(0.0, state)
    return task, schedules, state


def test_a_start_leaning_out_of_its_soles_is_moved_over_them_and_they_stay(talos):
    q = talos.q_reference.copy()
    for joint in ("leg_left_5_joint", "leg_right_5_joint"):   # ankle pitch: the soles turn under a leaning body
        q[talos.joint_q_index(joint)] += 0.5
    frames = [c.frame_id for c in talos.contacts]
    q = flat_on_floor(talos, q, frames)
    before = state_at(talos, q)
    points = sole_points(talos, before.data, [c.frame for c in talos.contacts])
    assert depth_inside(before.data.com[0][:2], points) < -0.05   # more than 5 cm outside the support

    moved = over_the_soles(talos, q, frames)
    after = state_at(talos, moved)
    assert depth_inside(after.data.com[0][:2], points) >= BALANCE_MARGIN - 1e-6
    for f in frames:
        assert np.allclose(after.data.oMf[f].homogeneous, before.data.oMf[f].homogeneous, atol=1e-7)
    assert np.all(moved[7:] >= talos.q_lower[7:] - 1e-9) and np.all(moved[7:] <= talos.q_upper[7:] + 1e-9)
    assert np.array_equal(over_the_soles(talos, moved, frames), moved)   # already inside: nothing to do


def test_balance_target_moves_onto_the_stance_sole_before_the_other_lifts(talos):
    lift = 1.5
    task, _, state = balance_on(talos, [Window(-np.inf, lift), Window(2.2, np.inf)])
    reference = task.reference
    left, right = (c.frame for c in talos.contacts)
    times = np.arange(0.6, 3.0, 1e-3)
    targets = np.array([task.target(t)[0][:2] for t in times])
    both = sole_points(talos, state.data, [left, right])
    stance = sole_points(talos, state.data, [right])
    # before the preview, between the soles (where the reference COM is); at lift-off minus the lead,
    # `margin` inside the stance sole; in between, no jump
    assert np.linalg.norm(targets[0] - reference.com_state(0.6)[0][:2]) < 1e-9
    assert depth_inside(targets[0], both) > BALANCE_MARGIN
    done = (times >= lift - SHIFT_LEAD) & (times < 2.2)
    assert all(depth_inside(p, stance) >= BALANCE_MARGIN - 1e-9 for p in targets[done])
    # no jump, not even where the left lands back (2.2 s) and the rule's point lies between the soles
    assert np.abs(np.diff(targets, axis=0)).max() < 1e-3
    assert np.allclose(targets[times < lift - SHIFT_PREVIEW], targets[0])
    assert np.allclose(targets[-1], targets[0], atol=1e-6)   # back between them once the switch has blended


def test_the_balance_rows_are_the_com_law_toward_the_balance_target(talos):
    """BalanceTask.rows (the target and the COM's PD in one compiled call) against its target (from a twin
    task, whose memory of the steps is the same) put in the PD law written out: to the bit, through a weight
    shift; the rows are J_com's x-y rows."""
    windows = [Window(-np.inf, 1.5), Window(2.2, np.inf)]
    task, _, state = balance_on(talos, windows)
    twin, _, _ = balance_on(talos, windows)
    twin._state = state
    com, vcom, acom = state.data.com[0], state.data.vcom[0], state.data.acom[0]
    for t in np.arange(0.8, 1.6, 0.01):
        J, rhs = task.rows(t, state)
        c, cd, cdd = twin.target(t)
        expected = task.kd * (cd[:2] - vcom[:2]) + task.kp * (c[:2] - com[:2]) + (cdd[:2] - acom[:2])
        np.testing.assert_array_equal(rhs, expected)
        np.testing.assert_array_equal(J, state.data.Jcom[:2])


def test_a_lift_off_called_off_after_the_weight_shift_moves_the_target_back_without_a_jump(talos):
    lift, call_off = 1.5, 1.45
    task, schedules, state = balance_on(talos, [Window(-np.inf, lift), Window(2.2, np.inf)])
    right = talos.contacts[1].frame
    times = np.arange(0.6, 3.0, 1e-3)
    targets = []
    for t in times:
        if call_off <= t < call_off + 1e-3:   # what the lift-off gate does when the swing left is too short
            schedules[0].postpone_lift_off(schedules[0].windows[0], t + 0.1, min_swing=1.0)
            assert schedules[0].windows == [Window(-np.inf, np.inf)]
        targets.append(task.target(t)[0][:2])
    targets = np.array(targets)
    stance = sole_points(talos, state.data, [right])
    shifted = times[np.searchsorted(times, call_off) - 1]
    assert depth_inside(targets[times == shifted][0], stance) >= BALANCE_MARGIN - 1e-9   # the weight was on the right
    # it goes back between the soles (where the reference COM is) over SWITCH_BLEND, with no jump
    assert np.abs(np.diff(targets, axis=0)).max() < 1e-3
    assert np.allclose(targets[times >= call_off + SWITCH_BLEND], targets[0], atol=1e-9)


def test_a_weight_shift_starting_right_after_a_landing_keeps_the_target_velocity_continuous(talos):
    """The left sole lands at 2.2 s and lifts again at 2.9 s: the weight shift for that lift-off starts
    at 2.3 s, while the landing's blend (SWITCH_BLEND) still moves the target. The blends add up, and the
    new gap is taken where the target was heading: no step of the target's velocity (the gap taken from
    the last target held the target still for one step, 0.3 m/s; a blend restarted at the second change
    would have dropped the first one's rate)."""
    task, _, _ = balance_on(talos, [Window(-np.inf, 1.5), Window(2.2, 2.9), Window(3.6, np.inf)], 4.0)
    times = np.arange(2.0, 2.8, 1e-3)
    targets = np.array([task.target(t)[0][:2] for t in times])
    assert np.ptp(targets[(times >= 2.2) & (times < 2.5)], axis=0).max() > 0.01   # the landing's blend moves it
    # the blend's own acceleration is ~13 m/s² at most: ~1.3e-5 m per (1 ms)², a velocity jump of 1 m/s 1e-3 m
    assert np.abs(np.diff(targets, 2, axis=0)).max() < 1e-4


def test_swing_target_starts_at_the_foot_and_lands_flat_where_the_reference_steps(talos):
    reference = ReferenceTrajectory(standing_reference(talos, 3.0), talos)
    left, right = talos.contacts
    lift, land = 1.0, 1.6
    schedule = ContactSchedule(left.frame, [Window(-np.inf, lift), Window(land, np.inf)])
    stance = {right.frame_id: ContactSchedule(right.frame, [Window(-np.inf, np.inf)])}
    task = SwingTask("swing", SwingTrajectory(left.frame_id, schedule, reference, stance), [1] * 6, 400.0)
    q = reference.configuration(0.0)
    q[talos.joint_q_index("leg_left_3_joint")] -= 0.2   # the left foot off the floor and tilted
    state = state_at(talos, q, lift + 1e-3)
    task.rows(lift + 1e-3, state)
    M = state.data.oMf[left.frame_id]
    start = task.target(lift + 1e-3)[0]
    assert np.allclose(start[:3], M.translation, atol=1e-9)
    assert np.allclose(pin.rpy.rpyToMatrix(*start[3:]), M.rotation, atol=1e-9)
    assert M.translation[2] > 0.01
    end, rate, _ = task.target(land)
    step = reference.frame_state(left.frame_id, land)[0][:2] - reference.frame_state(right.frame_id, lift)[0][:2]
    assert np.allclose(end[:2], state.data.oMf[right.frame_id].translation[:2] + step, atol=1e-9)
    assert abs(end[2]) < 1e-12 and np.abs(end[3:5]).max() < 1e-12
    assert np.abs(rate).max() < 1e-12   # it lands at rest


def test_swing_target_leaves_at_the_reference_speed_and_lands_at_rest_where_the_foot_still_moves(talos):
    """The reference's foot moves all through the swing and beyond its landing (a captured foot still
    moving where its contact phase starts): the target leaves with the reference's velocity, lands at
    rest at the reference's landing pose, and waits there at rest while a touch-down is delayed."""
    motion = standing_reference(talos, 3.0)
    hip = talos.joint_q_index("leg_left_3_joint")
    motion.q[:, hip] -= 0.3 * motion.t / motion.t[-1]   # the left foot swings forward at a steady pace
    reference = ReferenceTrajectory(motion, talos, smoothing_hz=None)
    left, right = talos.contacts
    lift, land = 1.0, 1.6
    schedule = ContactSchedule(left.frame, [Window(-np.inf, lift), Window(land, np.inf)])
    stance = {right.frame_id: ContactSchedule(right.frame, [Window(-np.inf, np.inf)])}
    trajectory = SwingTrajectory(left.frame_id, schedule, reference, stance)
    task = SwingTask("swing", trajectory, POSITION, 400.0)
    t0 = lift + 1e-3
    task.rows(t0, state_at(talos, reference.configuration(t0), t0))
    foot = reference.frame_state(left.frame_id, land)[1][:3]
    assert np.linalg.norm(foot) > 0.05   # the reference's foot still moves at its landing
    assert np.allclose(trajectory(t0)[1], reference.frame_state(left.frame_id, t0)[1], atol=1e-9)
    at_land, speed, _ = trajectory(land)
    assert np.abs(speed).max() < 1e-9
    assert np.allclose(at_land[:2] - trajectory(t0)[0][:2],
                       reference.frame_state(left.frame_id, land)[0][:2] - reference.frame_state(left.frame_id, t0)[0][:2],
                       atol=1e-6)   # the step is the reference's
    times = np.linspace(t0, land, 200)
    path = np.array([trajectory(t)[0][:3] for t in times])
    assert np.all(np.diff(path[:, 0]) >= -1e-12)   # it never goes back
    schedule.postpone_landing(schedule.windows[1], land + 0.1)   # the touch-down waits: the plan stays
    task.rows(land + 0.05, state_at(talos, reference.configuration(land + 0.05), land + 0.05))
    late, late_speed, late_acceleration = trajectory(land + 0.05)
    assert np.allclose(late, at_land, atol=1e-12)
    assert np.abs(late_speed).max() < 1e-12 and np.abs(late_acceleration).max() < 1e-12


def test_the_swing_target_on_the_loop_grid_is_the_target_at_each_instant(talos):
    """A planned swing's target is read on the loop's grid from tables that one vectorised call makes
    per chunk of instants (ReferenceTrajectory.tabulated): its values are those of one evaluation at
    each instant, to the bit, while the foot swings, at its landing, after it (a touch-down that waits)
    and for a sole that never lands again."""
    motion = standing_reference(talos, 3.0)
    motion.q[:, talos.joint_q_index("leg_left_3_joint")] -= 0.3 * motion.t / motion.t[-1]   # the foot moves
    left, right = talos.contacts
    lift = 1.0
    stance = {right.frame_id: ContactSchedule(right.frame, [Window(-np.inf, np.inf)])}
    instants = [k * 1e-3 for k in (1001, 1002, 1250, 1599, 1600, 1601, 1999, 2000, 2400)]
    for landing in (1.6, np.inf):
        windows = [Window(-np.inf, lift)] + ([Window(landing, np.inf)] if np.isfinite(landing) else [])
        targets = []
        for gridded in (False, True):
            reference = ReferenceTrajectory(motion, talos, smoothing_hz=None)
            if gridded:
                reference.on_grid(1e-3)
            trajectory = SwingTrajectory(left.frame_id, ContactSchedule(left.frame, windows), reference, stance)
            t0 = instants[0]
            trajectory.update(t0, state_at(talos, reference.configuration(t0), t0))
            targets.append([tuple(np.copy(a) for a in trajectory(t)) for t in instants])
        for one_at_a_time, on_grid in zip(*targets):
            for a, b in zip(one_at_a_time, on_grid):
                np.testing.assert_array_equal(a, b)
        assert not np.array_equal(targets[1][1][0], targets[1][2][0])   # the target moves
    # and the values, written out in floats at one instant of the last swing planned with a landing
    t = instants[2]
    reference = ReferenceTrajectory(motion, talos, smoothing_hz=None)
    trajectory = SwingTrajectory(left.frame_id, ContactSchedule(left.frame, [Window(-np.inf, lift), Window(1.6, np.inf)]),
                                 reference, stance)
    trajectory.update(instants[0], state_at(talos, reference.configuration(instants[0]), instants[0]))
    t0, t1, start, end = trajectory._swing
    span = t1 - t0
    u = (t - t0) / span
    x, xd, xdd = reference.frame_state(left.frame_id, t0 + span * (u + u * u - u ** 3))
    rate, curve = 1.0 + 2.0 * u - 3.0 * u * u, (2.0 - 6.0 * u) / span
    s, s_rate, s_curve = u ** 3 * (10 - 15 * u + 6 * u * u), 30 * u * u * (1 - u) ** 2 / span, 60 * u * (1 - u) * (1 - 2 * u) / span ** 2
    expected = (x + start + s * (end - start), xd * rate + s_rate * (end - start),
                xdd * rate * rate + xd * curve + s_curve * (end - start))
    for a, b in zip(trajectory(t), expected):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_a_point_outside_the_support_is_brought_onto_its_edge_margin_inside():
    """The compiled projection (native/balance.cpp) on random points around a pentagon: None inside the
    polygon shrunk by the margin; outside, a point of its boundary, and the nearest one (the foot of the
    perpendicular) where a single edge is violated and that foot lies on the polygon."""
    rng = np.random.default_rng(4)
    corners = np.array([[0.0, 0.0], [0.3, -0.05], [0.35, 0.2], [0.1, 0.3], [-0.05, 0.15]])
    edges, centre = _hull_edges(ConvexHull(corners), 0.02)
    normals, offsets = np.array(edges)[:, :2], np.array(edges)[:, 2]

    def excess(point):
        return float((normals @ point + offsets).max())

    counts = {"inside": 0, "outside": 0, "one edge": 0}
    for point in rng.uniform(-0.3, 0.6, size=(400, 2)):
        result = projected(point.tolist(), edges, centre)
        if excess(point) <= 0.0:
            assert result is None
            counts["inside"] += 1
            continue
        counts["outside"] += 1
        assert abs(excess(np.array(result))) <= 1e-9   # on the shrunk polygon's boundary
        violated = np.flatnonzero(normals @ point + offsets > 0.0)
        if len(violated) == 1:
            n, c = normals[violated[0]], offsets[violated[0]]
            foot = point - (n @ point + c) * n
            if excess(foot) <= 1e-12:
                assert np.allclose(result, foot, rtol=0.0, atol=1e-12)
                counts["one edge"] += 1
    assert counts["inside"] > 20 and counts["outside"] > 200 and counts["one edge"] > 50, counts
    # a margin that leaves nothing: the centre
    edges, centre = _hull_edges(ConvexHull(corners), 0.5)
    assert projected([1.0, 1.0], edges, centre) == list(centre)


def test_a_balance_task_for_a_sole_the_robot_does_not_have_is_refused(talos):
    reference = ReferenceTrajectory(standing_reference(talos, 1.0), talos)
    with pytest.raises(ValueError, match="no_such_sole"):
        BalanceTask("balance", talos, reference, [ContactSchedule("no_such_sole", [Window(0.0, 1.0)])], 100.0)
