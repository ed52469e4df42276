"""Reshaping: the reference held back where the stack cannot follow it, and the run done again."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dynamimic.control import default_stack
from dynamimic.control.loop import DivergenceError
from dynamimic.control.reference import standing_reference
from dynamimic.control.reshape import (AFTER, FIRST_SHARE, LEAD, RAMP, Hold, com_above_soles, held_back,
                                       run_reshaped, strengthened)
from dynamimic.control.inverse_dynamics import InverseDynamics


def swaying_reference(robot, duration=3.0):
    """half_sitting with the torso's yaw swinging ±0.4 rad at 1 Hz, the left sole lifting over
    [1.2, 1.6] s and the right over [2.0, 2.4] s (contacts only: the poses keep both soles down)."""
    reference = standing_reference(robot, duration)
    i = robot.joint_q_index("torso_1_joint")
    reference.q[:, i] += 0.4 * np.sin(2 * np.pi * reference.t)
    t = reference.t
    reference.contact[(t > 1.2) & (t < 1.6), 0] = False
    reference.contact[(t > 2.0) & (t < 2.4), 1] = False
    return reference, i


def test_a_hold_pulls_q_toward_its_start_pose_and_keeps_the_soles_down_inside_only(talos):
    reference, i = swaying_reference(talos)
    hold = Hold(0.9, 1.8, 1.0)
    held = held_back(reference, [hold], talos)
    t = reference.t
    outside = (t < hold.start) | (t > hold.end + RAMP)
    np.testing.assert_array_equal(held.q[outside], reference.q[outside])
    inside = (t >= hold.start + RAMP) & (t <= hold.end)
    anchor = reference.q[np.searchsorted(t, hold.start)]
    np.testing.assert_allclose(held.q[inside], np.tile(anchor, (inside.sum(), 1)), atol=1e-12)
    ramp = (t > hold.start) & (t < hold.start + RAMP)   # in between, closer to the anchor than q* is
    gap, ref_gap = np.abs(held.q[ramp, i] - anchor[i]), np.abs(reference.q[ramp, i] - anchor[i])
    assert np.all(gap < ref_gap) and np.all(np.diff(gap / ref_gap) < 0)   # by a share rising to 1
    np.testing.assert_allclose(np.linalg.norm(held.q[:, 3:7], axis=1), 1.0, atol=1e-12)
    # the left's lift-off at 1.2 s lies inside the hold: dropped; the right's at 2.0 s is outside: kept
    assert held.contact[:, 0].all()
    np.testing.assert_array_equal(held.contact[:, 1], reference.contact[:, 1])


def test_a_half_share_goes_halfway_on_the_manifold(talos):
    reference, _ = swaying_reference(talos)
    hold = Hold(0.5, 2.0, 0.5)
    held = held_back(reference, [hold], talos)
    k = int(np.searchsorted(reference.t, 1.5))
    anchor = reference.q[np.searchsorted(reference.t, hold.start)]
    expected = pin.interpolate(talos.model, reference.q[k], anchor, 0.5)
    np.testing.assert_allclose(held.q[k], expected, atol=1e-12)


def test_a_held_crouch_rises_toward_the_robots_nominal_com_height(talos):
    """The held pose's base goes up by as much as its COM lies below the reference posture's (above the
    soles), by the hold's share; where the pose is not lower, nothing rises."""
    reference, _ = swaying_reference(talos)
    nominal = com_above_soles(talos, talos.q_reference)
    crouch = reference.q.copy()
    for side in ("left", "right"):   # hips, knees and ankles bent further: the COM ~8 cm lower
        crouch[:, talos.joint_q_index(f"leg_{side}_3_joint")] -= 0.3
        crouch[:, talos.joint_q_index(f"leg_{side}_4_joint")] += 0.6
        crouch[:, talos.joint_q_index(f"leg_{side}_5_joint")] -= 0.3
    reference.q = crouch
    drop = nominal - com_above_soles(talos, crouch[0])
    assert drop > 0.03
    for share in (0.5, 1.0):
        held = held_back(reference, [Hold(0.5, 2.0, share)], talos)
        k = int(np.searchsorted(reference.t, 1.5))
        assert held.q[k, 2] - crouch[k, 2] == pytest.approx(share * drop, abs=1e-9)
    upright, _ = swaying_reference(talos)
    held = held_back(upright, [Hold(0.5, 2.0, 1.0)], talos)
    np.testing.assert_allclose(held.q[:, 2], upright.q[:, 2], atol=1e-9)


def test_a_held_wide_stance_rises_only_as_far_as_the_legs_reach(talos):
    """Feet spread wide and knees bent: the COM lies well below the nominal height, but straight up
    from these soles the legs reach only part of the way. The base rises by that part, and with the
    soles where the pose has them, each hip stays within the reference posture's hip-to-ankle distance
    of its ankle (recomputed here from the joints' placements)."""
    reference, _ = swaying_reference(talos)
    wide = reference.q.copy()
    for side, sign in (("left", 1.0), ("right", -1.0)):
        wide[:, talos.joint_q_index(f"leg_{side}_2_joint")] += sign * 0.3   # hip roll: the legs apart
        wide[:, talos.joint_q_index(f"leg_{side}_6_joint")] -= sign * 0.3   # ankle roll: the soles flat
        wide[:, talos.joint_q_index(f"leg_{side}_4_joint")] += 0.2
    reference.q = wide
    drop = com_above_soles(talos, talos.q_reference) - com_above_soles(talos, wide[0])
    held = held_back(reference, [Hold(0.5, 2.0, 1.0)], talos)
    k = int(np.searchsorted(reference.t, 1.5))
    lift = held.q[k, 2] - wide[k, 2]
    assert 0.005 < lift < drop - 0.01   # it rises, but less than the COM's drop

    def hip_to_ankle(q):
        data = talos.model.createData()
        pin.forwardKinematics(talos.model, data, q)
        joint = talos.model.getJointId
        return [data.oMi[joint(f"leg_{side}_1_joint")].translation - data.oMi[joint(f"leg_{side}_6_joint")].translation
                for side in ("left", "right")]

    reach = [np.linalg.norm(d) for d in hip_to_ankle(talos.q_reference)]
    raised = [np.linalg.norm(d + [0.0, 0.0, lift]) for d in hip_to_ankle(wide[0])]
    assert max(r - length for r, length in zip(raised, reach)) == pytest.approx(0.0, abs=1e-9)   # one leg at its reach
    assert all(r <= length + 1e-9 for r, length in zip(raised, reach))


def test_holds_grow_where_the_runs_keep_failing(talos):
    reference, _ = swaying_reference(talos, 6.0)
    reference.contact[(reference.t > 2.0) & (reference.t < 2.4), 1] = True
    first = strengthened([], 3.5, reference)
    # starts at the last double support LEAD before the failure: the left is up until 1.6 s, so 2.5 s
    assert first == [Hold(pytest.approx(3.5 - LEAD), pytest.approx(3.5 + AFTER), FIRST_SHARE)]
    second = strengthened(first, 3.6, reference)
    assert second == [Hold(first[0].start, pytest.approx(3.6 + AFTER), 1.0)]
    third = strengthened(second, 3.7, reference)
    assert third[0].share == 1.0 and third[0].start <= second[0].start - LEAD
    assert third[0].start >= 1.6 - 1e-9 or third[0].start <= 1.2 + 1e-9   # never while the left is up
    # a failure far from the holds gets its own; holds that come to overlap merge
    far = strengthened(third, 5.8, reference)
    assert len(far) == 2 and far[1].share == FIRST_SHARE
    assert len(strengthened([Hold(1.0, 2.0, 1.0), Hold(2.2, 3.0, 0.5)], 2.1, reference)) == 1


def torso_speed(idyn, t: float) -> float:
    """The largest reference speed (rad/s) of the torso's joints in their posture task at t."""
    task = next(e.task for e in idyn.stack.tasks if e.task.name.startswith("posture:") and "torso" in e.task.name)
    torso = np.isin(task.v_indices, idyn.robot.group_v_indices("torso"))
    return float(np.abs(task.target(t)[1][torso]).max())


class FailingSteps:
    """InverseDynamics.step whose answer breaks the physics wherever `fails(step, t)` says."""

    def __init__(self, monkeypatch, fails):
        real = InverseDynamics.step

        def step(idyn, t, q, v):
            res = real(idyn, t, q, v)
            if fails(idyn, t):
                res.physical_violation = 1.0
            return res

        monkeypatch.setattr(InverseDynamics, "step", step)


def test_a_run_that_falls_where_q_moves_fast_completes_once_held_back(talos, monkeypatch):
    """A step is made to break the physics while the torso's reference turns faster than 1 rad/s inside
    [1.5, 2.5] s (a stand-in for a motion beyond the robot): the first run stops there, the held-back runs
    get through, and the motion is the stack's physical answer on the held reference."""
    from test_dynamics import check_physics

    reference, _ = swaying_reference(talos)
    reference.contact[:] = True
    FailingSteps(monkeypatch, lambda idyn, t: 1.5 <= t <= 2.5 and torso_speed(idyn, t) > 1.0)
    messages = []
    run = run_reshaped(talos, reference, lambda trajectory: default_stack(talos, trajectory),
                       notify=messages.append)
    assert run.motion.hqp_failures == 0 and run.motion.t[-1] == pytest.approx(reference.t[-1])
    assert run.stops and all("at t = " in s for s in run.stops) and len(messages) == len(run.stops)
    assert run.holds and all(h.start <= 1.5 - LEAD + 1e-9 for h in run.holds)
    check_physics(run.motion, talos, stride=50)
    summary = run.summary()
    assert summary["held_s"] > 0 and len(summary["stopped_runs"]) == len(run.stops)


def test_runs_that_keep_falling_end_in_an_error_that_names_the_holds(talos, monkeypatch):
    """Steps that break the physics from 0.5 s on, whatever the reference: the holds grow until they
    cannot, and the error says where the motion was held back."""
    reference, _ = swaying_reference(talos, 1.0)
    reference.contact[:] = True
    FailingSteps(monkeypatch, lambda idyn, t: t >= 0.5)
    with pytest.raises(DivergenceError, match=r"at t = 0\.500 s .* held back over \[0\.00, 1\.00\] s \(share 1\)"):
        run_reshaped(talos, reference, lambda trajectory: default_stack(talos, trajectory))


def test_the_run_limit_ends_the_reshaping_and_the_error_says_so(talos, monkeypatch):
    """With max_runs = 2, runs that keep falling stop after the second, whose error says that the limit
    (not the holds, which could still grow) ended it."""
    reference, _ = swaying_reference(talos, 1.0)
    reference.contact[:] = True
    FailingSteps(monkeypatch, lambda idyn, t: t >= 0.5)
    messages = []
    with pytest.raises(DivergenceError, match=r"2 run\(s\), the most allowed \(max_runs\)") as error:
        run_reshaped(talos, reference, lambda trajectory: default_stack(talos, trajectory), max_runs=2,
                     notify=messages.append)
    assert len(messages) == 1 and "the earlier runs: at t = 0.500 s" in str(error.value)
