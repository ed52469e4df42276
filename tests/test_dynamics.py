"""Inverse dynamics (paper §II-IV): physics recomputed from motion.npz, and the behaviours of the stack."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dynamimic.control import (OperationalTask, PostureTask, ReferenceTrajectory, Stack,
                               Window, default_stack, run_inverse_dynamics)
from dynamimic.control.loop import POSTURE_PRIORITY, Motion, posture_target
from dynamimic.control.reference import standing_reference as held_posture
from dynamimic.control.stack import ContactSchedule
from dynamimic.control.tasks import add, constant, keyframes
from dynamimic.retarget.solver import ReferenceMotion

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def standing_reference(robot, duration=2.0, changes=None) -> ReferenceMotion:
    """half_sitting (soles on z = 0) held for `duration`; `changes` {joint: value} reached by a smooth
    ramp from 0.2 to 1.0 s."""
    reference = held_posture(robot, duration)
    t, qs = reference.t, reference.q
    for joint, value in (changes or {}).items():
        i = robot.joint_q_index(joint)
        s = np.clip((t - 0.2) / 0.8, 0.0, 1.0)
        qs[:, i] = qs[0, i] + (value - qs[0, i]) * s * s * (3.0 - 2.0 * s)
    return reference


def frame_placement(robot, q, frame):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[robot.frame_id(frame)]


def independent_residual(motion: Motion, robot, k: int) -> float:
    """rnea(q, v, a) − Sᵀτ − Σ J_vᵀ f_v at step k, with one point Jacobian per vertex (not the
    controller's sole-wrench formulation, not the metrics' external-force rnea)."""
    model = robot.model
    data = model.createData()
    q, v, a = motion.q[k], motion.v[k], motion.a[k]
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    generalized = np.r_[np.zeros(6), motion.tau[k]]
    for j, frame in enumerate(motion.contact_frames):
        if not motion.contact_active[k, j]:
            continue
        fid = robot.frame_id(frame)
        J = pin.getFrameJacobian(model, data, fid, LWA)
        R = data.oMf[fid].rotation
        for p, f in zip(motion.contact_vertices[j], motion.f_vertices[k, j]):
            r = R @ p
            Jv = J[:3] - np.cross(r, J[3:].T).T  # linear velocity of the vertex: v + ω × r
            generalized += Jv.T @ f
    return float(np.abs(pin.rnea(model, data, q, v, a) - generalized).max())


def balance_over_right_foot(stack, reference, robot, times):
    """Replace the balance task's target: the COM moves over the right sole and back (keyframes)."""
    c0 = reference.com_state(0.0)[0]
    right = frame_placement(robot, reference.reference.q[0], "right_sole_link").translation
    over = np.r_[right[:2] + [0.02, 0.0], c0[2]]
    path = keyframes(times, [c0, over, over, c0][:len(times)])
    for entry in stack.tasks:
        if entry.task.name.startswith("balance"):
            entry.task.target = path


def check_physics(motion: Motion, robot, stride: int = 25) -> None:
    steps = range(0, len(motion.t), stride)
    assert max(independent_residual(motion, robot, k) for k in steps) < 1e-6
    active = motion.contact_active
    fz = motion.f_vertices[..., 2]
    # QP round-off: the force variables are in units of ~110 N and held to ~1e-7 of that
    assert fz[active].min() >= -1e-4
    tangential = np.abs(motion.f_vertices[..., :2])
    assert np.all(tangential[active] <= robot.friction * fz[active][:, :, None] + 1e-4)
    assert np.all(motion.f_vertices[~active] == 0.0)


# ----- behaviours on a standing robot -----

def test_standing_without_tasks_moves_nothing(talos):
    reference = ReferenceTrajectory(standing_reference(talos, 1.0), talos)
    stack = Stack([ContactSchedule(c.frame, [Window(0.0, 1.0)]) for c in talos.contacts])
    motion = run_inverse_dynamics(talos, reference, stack)
    assert np.abs(motion.q - motion.q[0]).max() < 1e-9
    assert np.abs(motion.v).max() < 1e-9
    assert motion.hqp_failures == 0
    # the robot's weight is carried, evenly enough that every vertex pushes
    assert motion.f_vertices[-1, ..., 2].sum() == pytest.approx(pin.computeTotalMass(talos.model) * 9.81, rel=1e-6)
    check_physics(motion, talos)


def test_posture_task_reaches_a_feasible_target(talos):
    target = {"arm_left_1_joint": 0.4, "arm_right_4_joint": -1.2, "torso_1_joint": 0.3, "head_2_joint": 0.2}
    reference = ReferenceTrajectory(standing_reference(talos, 2.5, target), talos)
    motion = run_inverse_dynamics(talos, reference, default_stack(talos, reference))
    for joint, value in target.items():
        assert motion.q[-1, talos.joint_q_index(joint)] == pytest.approx(value, abs=2e-3), joint
    sole = frame_placement(talos, motion.q[-1], "left_sole_link")
    assert abs(sole.translation[2]) < 1e-3
    check_physics(motion, talos)


def test_hand_task_moves_the_arm_not_the_legs(talos):
    """A hand task ranked between the leg posture (above) and the arm posture (below)."""
    reference = ReferenceTrajectory(standing_reference(talos, 2.0), talos)
    stack = Stack([ContactSchedule(c.frame, [Window(0.0, 2.0)]) for c in talos.contacts])
    legs = np.r_[talos.group_v_indices("left_leg"), talos.group_v_indices("right_leg")]
    stack.add(PostureTask("posture:legs", legs, posture_target(reference, legs), 100.0), 10)
    hand = talos.frame_id("arm_right_7_link")
    start = frame_placement(talos, reference.reference.q[0], "arm_right_7_link").translation
    raise_by = np.r_[0.0, 0.0, 0.10, 0.0, 0.0, 0.0]
    target = add(lambda t: reference.frame_state(hand, t), keyframes([0.2, 1.0], [np.zeros(6), raise_by]))
    stack.add(OperationalTask("right hand z", hand, [0, 0, 1, 0, 0, 0], target, 100.0), 20)
    rest = np.setdiff1d(np.arange(6, talos.nv), legs)
    stack.add(PostureTask("posture:upper body", rest, posture_target(reference, rest), 100.0), POSTURE_PRIORITY)
    motion = run_inverse_dynamics(talos, reference, stack)
    end = frame_placement(talos, motion.q[-1], "arm_right_7_link").translation
    assert end[2] - start[2] == pytest.approx(0.10, abs=5e-3)
    q_ref = reference.reference.q[0]
    assert np.abs(motion.q[:, legs + 1] - q_ref[legs + 1]).max() < 1e-4  # legs ranked above: untouched
    arm = talos.group_v_indices("right_arm")
    assert np.abs(motion.q[-1, arm + 1] - q_ref[arm + 1]).max() > 0.05   # arm posture ranked below: yields
    check_physics(motion, talos)


def test_foot_slide_moves_the_foot_in_the_floor_plane_only(talos):
    """§IV-C: the left contact is removed and a task holds the sole's height, roll and pitch while a
    lower task pushes it 5 cm forward; the weight has moved to the right foot first."""
    reference = ReferenceTrajectory(standing_reference(talos, 3.0), talos)
    stack = default_stack(talos, reference)
    slide = Window(1.2, 3.0)
    stack.replace_schedule(stack.schedule("left_sole_link").without(slide))
    stack.tasks = [e for e in stack.tasks if not e.task.name.startswith("swing:")]
    sole = talos.frame_id("left_sole_link")
    stack.add(OperationalTask("slide:left", sole, [0, 0, 1, 1, 1, 0], constant(np.zeros(6)), 400.0), 20, [slide])
    start = frame_placement(talos, reference.reference.q[0], "left_sole_link").translation
    push = add(lambda t: reference.frame_state(sole, t),
               keyframes([1.4, 2.6], [np.zeros(6), np.r_[0.05, 0.0, 0.0, 0.0, 0.0, 0.0]]))
    stack.add(OperationalTask("push:left", sole, [1, 1, 0, 0, 0, 1], push, 100.0), 30, [slide])
    balance_over_right_foot(stack, reference, talos, [0.0, 1.0, 3.0])
    motion = run_inverse_dynamics(talos, reference, stack)
    path = [frame_placement(talos, q, "left_sole_link") for q in motion.q[::20]]
    z = np.array([M.translation[2] for M in path])
    tilt = np.array([pin.rpy.matrixToRpy(M.rotation)[:2] for M in path])
    assert np.abs(z).max() < 1e-3
    assert np.abs(tilt).max() < 2e-3 and np.abs(tilt[-1]).max() < 1e-4  # from half_sitting's 1.7 mrad to flat
    assert path[-1].translation[0] - start[0] == pytest.approx(0.05, abs=5e-3)
    assert motion.hqp_failures == 0
    check_physics(motion, talos)


def test_contact_switch_keeps_the_robot_up(talos):
    """The weight moves onto the right foot, the left foot lifts 5 cm at 1.2 s and lands at 2.2 s: the
    load moves over the transitions, the torques change smoothly, the robot stays up and the landed
    sole stays still."""
    reference = ReferenceTrajectory(standing_reference(talos, 3.6), talos)
    stack = default_stack(talos, reference)
    stack.replace_schedule(stack.schedule("left_sole_link").without(Window(1.2, 2.2)))
    stack.tasks = [e for e in stack.tasks if not e.task.name.startswith("swing:")]
    sole = talos.frame_id("left_sole_link")
    up = np.r_[0.0, 0.0, 0.05, 0.0, 0.0, 0.0]
    lift = add(lambda t: reference.frame_state(sole, t), keyframes([1.3, 1.6, 1.8, 2.15], [0 * up, up, up, 0 * up]))
    stack.add(OperationalTask("swing:left", sole, [1] * 6, lift, 400.0), 20, [Window(1.2, 2.2)])
    balance_over_right_foot(stack, reference, talos, [0.0, 1.0, 2.3, 3.3])
    motion = run_inverse_dynamics(talos, reference, stack)
    assert motion.hqp_failures == 0
    assert not motion.contact_active[1700, 0] and motion.contact_active[1700, 1]
    heights = [frame_placement(talos, q, "left_sole_link").translation[2] for q in motion.q[[1700, -1]]]
    assert heights[0] == pytest.approx(lift(1.7)[0][2], abs=2e-3) and heights[0] > 0.045
    assert abs(heights[1]) < 1e-3
    assert motion.q[:, 2].min() > reference.reference.q[0, 2] - 0.03
    assert np.abs(np.diff(motion.tau, axis=0)).max() < 20.0  # N·m per ms, no jump at the switches
    check_physics(motion, talos)


# ----- the command on the demo dance -----

def test_run_writes_a_consistent_motion_and_its_metrics(tmp_path, demo_bvh, talos):
    import json

    from dynamimic.cli import main

    out = tmp_path / "run"
    assert main(["run", "--mocap", str(demo_bvh), "-o", str(out), "--duration", "1.5"]) == 0
    motion = Motion.load(out / "motion.npz")
    T = len(motion.t)
    assert T == 1501 and motion.q.shape == (T, talos.nq) and motion.tau.shape == (T, talos.nv - 6)
    assert motion.f_vertices.shape == (T, 2, 4, 3) and motion.contact_active.all()
    assert np.allclose(np.linalg.norm(motion.q[:, 3:7], axis=1), 1.0)
    check_physics(motion, talos, stride=10)
    # the ZMP lies in the support polygon, and the soles stay put
    from conftest import qhull_margin
    from dynamimic.analysis.metrics import vertex_positions
    points = vertex_positions(motion, talos)
    margins = [qhull_margin(motion.zmp[k, :2], points[k].reshape(-1, 3)[:, :2]) for k in range(0, T, 10)]
    assert min(margins) >= -1e-6
    assert np.abs(points - points[0]).max() < 1e-3
    metrics = json.loads((out / "metrics.json").read_text())["dynamics"]
    for key in ("steps", "dt", "step_time_us_median", "realtime_factor", "max_dynamics_residual", "min_normal_force",
                "max_contact_drift_m", "min_zmp_margin_m", "posture_rms_rad", "hqp_failures"):
        assert key in metrics, key
    assert metrics["steps"] == T and metrics["hqp_failures"] == 0
    assert metrics["max_dynamics_residual"] < 1e-6 and metrics["max_contact_drift_m"] < 1e-3
    assert 0.0 < metrics["posture_rms_rad"] < 0.1


def test_a_step_that_breaks_the_physics_stops_the_run(talos, monkeypatch):
    """A solver answer that violates the dynamics/contact/force rows is never integrated (the CMU
    clips used to go on with -1400 N normal forces after a failed step): the run stops and says so."""
    from dynamimic.control.loop import DivergenceError
    from dynamimic.hqp import WorkingSetSolver
    from dynamimic.hqp.levels import make_solution

    reference = ReferenceTrajectory(standing_reference(talos, 0.2), talos)
    real = WorkingSetSolver.solve

    def broken(self, levels, n):
        x = real(self, levels, n).x.copy()
        x[talos.nv:] -= 1.0   # every force variable pushed below its bound
        return make_solution(levels, x)

    monkeypatch.setattr(WorkingSetSolver, "solve", broken)
    with pytest.raises(DivergenceError, match="breaks the dynamics, contact or force rows"):
        run_inverse_dynamics(talos, reference, default_stack(talos, reference))


@pytest.mark.parametrize("clip", ["cmu_05_02_dance.bvh", "cmu_05_09_dance.bvh"])
def test_the_first_seconds_of_two_cmu_dances_run_through_physically(clip, talos):
    """Two shared dances whose retargeted start leans 15-20 cm in front of turned-out soles (they fell
    within 0.2-0.8 s before the start was put over the soles and the balance target followed the weight
    share): the first 4 s run with no HQP failure and the physics holds, torques within the URDF's
    limits and soles still (loop.Performability). (Further on, the plain loop stops: 05_09 at 5.18 s
    with a stance sole sliding; bench/clips.py runs the clips to their end with the reshaping.)"""
    from conftest import MOCAP_DIR, require_shared_data
    from dynamimic.mocap import load_mocap
    from dynamimic.retarget.cache import cached_retarget

    require_shared_data()
    path = MOCAP_DIR / clip
    reference, _, _ = cached_retarget(load_mocap(path), talos, path, None)
    trajectory = ReferenceTrajectory(reference, talos)
    motion = run_inverse_dynamics(talos, trajectory, default_stack(talos, trajectory), duration=4.0, progress=False)
    assert motion.hqp_failures == 0
    check_physics(motion, talos, stride=50)
    assert motion.q[:, 2].min() > 0.8 * motion.q[0, 2]   # the base never sinks: the robot stays up


def test_a_motion_the_robot_cannot_perform_stops_the_run(talos):
    """A joint over its URDF torque limit for 50 ms, a sole in contact 1 cm from where its contact
    began, or a joint 5 mrad beyond its position limit is a fall (loop.Performability): brief torque
    excesses are not."""
    from types import SimpleNamespace

    from dynamimic.control.inverse_dynamics import DynamicsOptions, InverseDynamics
    from dynamimic.control.contacts import SoleContact
    from dynamimic.control.loop import TORQUE_EXCESS_SPAN, DivergenceError, Performability, start_configuration

    reference = ReferenceTrajectory(standing_reference(talos, 1.0), talos)
    stack = default_stack(talos, reference)
    options = DynamicsOptions()
    idyn = InverseDynamics(talos, stack, options, 1.0)
    idyn.update(0.0, start_configuration(talos, reference, stack), np.zeros(talos.nv))
    idyn._update_contacts(0.0)
    check = Performability(talos, options)
    knee = talos.actuated_joint_names.index("leg_left_4_joint")
    over = np.zeros(talos.nv - 6)
    over[knee] = 1.05 * talos.model.effortLimit[6 + knee]
    steps = int(round(TORQUE_EXCESS_SPAN / options.dt))
    for k in range(steps - 1):          # just short of the span, then back under: no fall
        check.check(k * options.dt, SimpleNamespace(tau=over), idyn)
    check.check(0.1, SimpleNamespace(tau=np.zeros_like(over)), idyn)
    for k in range(steps - 1):
        check.check(k * options.dt, SimpleNamespace(tau=over), idyn)
    with pytest.raises(DivergenceError, match="leg_left_4_joint has needed more than its torque limit for 50 ms"):
        check.check(1.0, SimpleNamespace(tau=over), idyn)
    contact = idyn.active["left_sole_link"]

    def made_at(offset):   # the left sole's contact as if made `offset` from where the sole is
        anchor = pin.SE3(contact.anchor.rotation, contact.anchor.translation + np.array(offset))
        idyn.active["left_sole_link"] = SoleContact(contact.surface, anchor, None, contact.kp)

    made_at([0.012, 0.0, 0.0])
    with pytest.raises(DivergenceError, match="left_sole_link has slid 12 mm"):
        Performability(talos, options).check(0.0, SimpleNamespace(tau=np.zeros_like(over)), idyn)
    made_at([0.0, 0.0, -0.012])
    with pytest.raises(DivergenceError, match="left_sole_link is in contact 12 mm above the floor"):
        Performability(talos, options).check(0.0, SimpleNamespace(tau=np.zeros_like(over)), idyn)
    idyn.active["left_sole_link"] = contact
    idyn.waiting["right_sole_link"] = 0.3
    Performability(talos, options).check(0.5, SimpleNamespace(tau=np.zeros_like(over)), idyn)
    with pytest.raises(DivergenceError, match="right_sole_link, due to land at 0.300 s, has not reached the floor"):
        Performability(talos, options).check(0.501, SimpleNamespace(tau=np.zeros_like(over)), idyn)
    idyn.waiting.clear()
    elbow = talos.actuated_joint_names.index("arm_left_4_joint")   # moves no sole
    q = idyn.state.q.copy()
    q[7 + elbow] = talos.model.lowerPositionLimit[7 + elbow] - 0.004   # within the tolerance: no fall
    idyn.update(0.0, q, np.zeros(talos.nv))
    Performability(talos, options).check(0.0, SimpleNamespace(tau=np.zeros_like(over)), idyn)
    q[7 + elbow] -= 0.002
    idyn.update(0.0, q, np.zeros(talos.nv))
    with pytest.raises(DivergenceError, match="arm_left_4_joint is 6 mrad beyond its position limit"):
        Performability(talos, options).check(0.0, SimpleNamespace(tau=np.zeros_like(over)), idyn)


@pytest.mark.parametrize("speed", [0.5, 2.0, 5.0, 8.0])
def test_the_braking_bound_stops_a_joint_at_its_limit(speed):
    """A joint 1 rad from its limit, driven at it as hard as the braking bound lets it (a task that wants
    it through the stop), integrated as the loop does: where the planned deceleration can stop it
    (v²/2a < 1 rad) it never passes the limit, brakes at most at that deceleration and comes to rest on
    the limit; where it cannot (8 rad/s), it overshoots by what that deceleration leaves, and comes back."""
    from dynamimic.control.inverse_dynamics import braking_bound

    dt, a = 1e-3, 20.0
    q, v, peak, hardest = 0.0, speed, 0.0, 0.0
    for _ in range(3000):
        accel = min(float(braking_bound(np.array([1.0 - q]), np.array([v]), a, dt)[0]), 1e3)
        v += accel * dt
        q += v * dt
        peak, hardest = max(peak, q), min(hardest, accel)
    assert hardest >= -a
    assert q == pytest.approx(1.0, abs=1e-6) and v == pytest.approx(0.0, abs=1e-3)
    stop = speed ** 2 / (2 * a)
    if stop < 1.0:
        assert peak <= 1.0 + 1e-12
    else:
        assert peak - 1.0 == pytest.approx(stop - 1.0, abs=0.01)


def test_the_update_leaves_the_drift_accelerations_of_a_zero_joint_acceleration(talos):
    """InverseDynamics.update calls computeAllTerms alone: the frames' classical accelerations it leaves
    (the drifts J̇ q̇ of the contact and task rows) are those of forwardKinematics(q, v, 0), to the bit."""
    from dynamimic.control.inverse_dynamics import DynamicsOptions, InverseDynamics

    reference = ReferenceTrajectory(standing_reference(talos, 1.0), talos)
    idyn = InverseDynamics(talos, default_stack(talos, reference), DynamicsOptions(), 1.0)
    rng = np.random.default_rng(11)
    q = pin.integrate(talos.model, talos.q_reference, 0.3 * rng.standard_normal(talos.nv))
    v = rng.standard_normal(talos.nv)
    idyn.update(0.0, q, v)
    model, data = talos.model, talos.model.createData()
    pin.forwardKinematics(model, data, q, v, np.zeros(talos.nv))
    pin.updateFramePlacements(model, data)
    for surface in talos.contacts:
        expected = pin.getFrameClassicalAcceleration(model, data, surface.frame_id, LWA).vector
        got = pin.getFrameClassicalAcceleration(model, idyn.data, surface.frame_id, LWA).vector
        assert np.linalg.norm(expected) > 1.0
        np.testing.assert_array_equal(got, expected)



def test_the_state_reads_pinocchio_s_data_of_the_step_through_its_views(talos):
    """InverseDynamics keeps views of its Pinocchio data (tasks.DataViews, made once): at every update
    the state's COM, frame poses and the views of M and b are those that a fresh Data computes for that
    (q, v), to the bit, and none of the views can be written through."""
    from dynamimic.control.inverse_dynamics import DynamicsOptions, InverseDynamics

    reference = ReferenceTrajectory(standing_reference(talos, 1.0), talos)
    idyn = InverseDynamics(talos, default_stack(talos, reference), DynamicsOptions(), 1.0)
    model, rng, sole = talos.model, np.random.default_rng(5), talos.contacts[0].frame_id
    previous = None
    for k in range(3):
        q = pin.integrate(model, talos.q_reference, 0.3 * rng.standard_normal(talos.nv))
        v = rng.standard_normal(talos.nv)
        state = idyn.update(0.01 * k, q, v)
        data = model.createData()
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacements(model, data)
        pin.centerOfMass(model, data, pin.KinematicLevel.ACCELERATION)
        views = state.views
        np.testing.assert_array_equal(np.array([views.com, views.vcom, views.acom]),
                                      np.array([data.com[0], data.vcom[0], data.acom[0]]))
        np.testing.assert_array_equal(views.Jcom, data.Jcom)
        R, p = state.pose(sole)
        np.testing.assert_array_equal(R, data.oMf[sole].rotation)
        np.testing.assert_array_equal(p, data.oMf[sole].translation)
        np.testing.assert_array_equal(idyn.views.M, data.M)
        np.testing.assert_array_equal(idyn.views.nle, data.nle)
        assert previous is None or not np.array_equal(previous, data.M)   # (the views did follow a change)
        previous = data.M.copy()
    for view in (idyn.views.M, idyn.views.nle, idyn.views.com, R):
        with pytest.raises(ValueError):
            view[0] = 0.0

def test_the_compiled_joint_limit_bounds_match_the_rule_written_out():
    """JointLimits.fill (compiled) against its rule in numpy: per joint the braking bounds toward both
    limits and the velocity bounds, the position's winning where they conflict; to the bit, on joints
    inside, at and past their limits, some too fast for the planned deceleration, and NaN let through."""
    from dynamimic.control.inverse_dynamics import JointLimits, braking_bound

    rng = np.random.default_rng(5)
    n, a, dt = 400, 20.0, 1e-3
    lower, upper = -rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 2.0, n)
    velocity = rng.uniform(2.0, 10.0, n)
    q = rng.uniform(lower - 0.1, upper + 0.1, n)
    q[:4] = lower[0], upper[1], lower[2] - 0.05, upper[3] + 0.05   # on and past a limit
    v = rng.normal(0.0, 6.0, n)
    # far past a limit and coming back faster than the velocity limit: the two bounds conflict
    velocity[4:6] = 2.0
    q[4], v[4], q[5], v[5] = lower[4] - 0.5, 3.0, upper[5] + 0.5, -3.0
    limits = JointLimits(lower, upper, velocity, a, dt)
    limits.fill(q, v)
    lo, hi = limits.lower.copy(), limits.upper.copy()
    limits.fill(np.r_[np.zeros(7), q], np.r_[np.zeros(6), v])   # a free-flyer robot's whole q and v
    np.testing.assert_array_equal(limits.lower, lo)

    pos_hi = braking_bound(upper - q, v, a, dt)
    pos_lo = np.minimum(-braking_bound(q - lower, -v, a, dt), pos_hi)
    lo_ref = np.maximum(pos_lo, (-velocity - v) / dt)
    hi_ref = np.minimum(pos_hi, (velocity - v) / dt)
    clash = lo_ref > hi_ref
    lo_ref[clash], hi_ref[clash] = pos_lo[clash], pos_hi[clash]
    assert clash.any() and (~clash).any()
    np.testing.assert_array_equal(lo, lo_ref)
    np.testing.assert_array_equal(hi, hi_ref)
    ramp = a * dt   # and the bound itself, as the docstring of inverse_dynamics gives it
    d = upper - q
    expected = np.maximum((np.sign(d) * (np.sqrt(ramp * ramp + 2.0 * a * np.abs(d)) - ramp) - v) / dt, -a)
    np.testing.assert_array_equal(pos_hi, expected)
    v[7] = np.nan
    limits.fill(q, v)
    lo, hi = limits.lower, limits.upper
    assert np.isnan(lo[7]) and np.isnan(hi[7]) and np.isfinite(np.delete(lo, 7)).all()


def test_a_posture_target_beyond_a_joint_limit_stops_at_the_limit(talos):
    """An elbow sent 0.6 rad past its limit by its posture target (ramped in over 0.8 s, so that it
    arrives fast) stops on the limit: never beyond it, within the torque limits, the physics exact."""
    elbow = "arm_left_4_joint"
    i = talos.joint_q_index(elbow)
    limit = talos.model.lowerPositionLimit[i]
    reference = ReferenceTrajectory(standing_reference(talos, 2.0, {elbow: limit - 0.6}), talos)
    motion = run_inverse_dynamics(talos, reference, default_stack(talos, reference))
    assert motion.q[:, i].min() >= limit - 1e-9
    assert motion.q[-1, i] == pytest.approx(limit, abs=1e-3)
    assert np.abs(motion.v[:, i - 1]).max() > 1.0    # it did arrive fast
    effort = talos.model.effortLimit[6:]
    assert np.all(np.abs(motion.tau) <= effort + 1e-6)
    assert motion.hqp_failures == 0
    check_physics(motion, talos)


def test_a_sole_lands_only_once_it_reaches_the_floor(talos):
    """At its scheduled landing a sole still 2 cm up gets no contact: its touch-down waits, and the
    contact is made (anchored on the floor) at the first step where it is 5 mm from the floor."""
    from dynamimic.control.inverse_dynamics import TOUCH_HEIGHT, DynamicsOptions, InverseDynamics

    reference = ReferenceTrajectory(standing_reference(talos, 2.0), talos)
    stack = Stack([ContactSchedule("left_sole_link", [Window(-np.inf, 0.5), Window(1.0, np.inf)]),
                   ContactSchedule("right_sole_link", [Window(-np.inf, np.inf)])])
    idyn = InverseDynamics(talos, stack, DynamicsOptions(), 2.0)
    q = reference.configuration(0.0)
    sole = talos.frame_id("left_sole_link")
    for t, height in ((0.0, 0.0), (0.7, 0.02), (1.0, 0.02), (1.001, 0.02), (1.002, 0.6 * TOUCH_HEIGHT)):
        raised = q.copy()
        raised[2] += height   # the whole robot up: the left sole's height is what the gate reads
        idyn.update(t, raised, np.zeros(talos.nv))
        idyn._update_contacts(t)
        assert idyn.data.oMf[sole].translation[2] == pytest.approx(height, abs=1e-9)
        landed = "left_sole_link" in idyn.active
        assert landed == (t in (0.0, 1.002))
        if 1.0 <= t < 1.002:
            assert idyn.waiting == {"left_sole_link": 1.0}
            assert stack.schedule("left_sole_link").next_landing(t) == pytest.approx(t + 1e-3)
    assert idyn.waiting == {}
    assert idyn.active["left_sole_link"].anchor.translation[2] == 0.0


def test_torque_limit_rows_are_in_shares_of_each_limit(talos):
    """The torque level's rows give τ / (margin × limit) for any x: an infeasible level's least-squares
    compromise then weighs a 3 N·m wrist's excess as much as a 300 N·m knee's, in proportion."""
    from dynamimic.control.inverse_dynamics import DynamicsOptions, InverseDynamics
    from dynamimic.control.loop import start_configuration

    reference = ReferenceTrajectory(standing_reference(talos, 1.0), talos)
    stack = default_stack(talos, reference)
    options = DynamicsOptions()
    idyn = InverseDynamics(talos, stack, options, 1.0)
    rng = np.random.default_rng(3)
    state = idyn.update(0.0, start_configuration(talos, reference, stack), rng.normal(0.0, 0.3, talos.nv))
    idyn._update_contacts(0.0)
    step = idyn.levels(state)
    n, dyn_A = step.n, step.physical.dynamics
    level = next(lvl for lvl in step.levels if lvl.name == "torque limits")
    limits = talos.model.effortLimit[6:]
    joints = np.flatnonzero(limits > 0)
    assert level.rows == joints.size
    for _ in range(3):
        x = rng.normal(0.0, 5.0, n)
        tau = dyn_A[6:] @ x + idyn.data.nle[6:]
        share = level.A @ x - 0.5 * (level.lb + level.ub)
        assert np.allclose(share, tau[joints] / (options.torque_margin * limits[joints]), rtol=1e-9, atol=1e-12)
        assert np.allclose(level.ub - level.lb, 2.0)


@pytest.mark.parametrize("friction", [0.8, None])
def test_the_compiled_physical_rows_match_the_model_written_out(talos, friction):
    """PhysicalRows (compiled) against eq. (1)-(3) written out here with Pinocchio and numpy, for two soles
    at a moving, bent configuration, the first 5 cm and 0.7 rad from its anchor: the dynamics' rows
    [M, −Σ Jᵀ G B · unit], the contacts' J q̈ = −J̇q̇ − kd J q̇ − kp [p − p_a; log3(R R_aᵀ)], G's moment
    rows [r_i]× per vertex, the torque rows in shares of each limit, and the vertices p + R v_i; and
    an answer read back (τ, the vertex forces, their normal force and moment for the ZMP)."""
    from dynamimic.control.contacts import SoleContact
    from dynamimic.control.inverse_dynamics import PhysicalRows
    from dynamimic.control.tasks import State

    model, data = talos.model, talos.model.createData()
    rng = np.random.default_rng(3)
    q = pin.integrate(model, talos.q_reference, 0.3 * rng.standard_normal(model.nv))
    v = rng.standard_normal(model.nv)
    pin.computeAllTerms(model, data, q, v)
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)
    contacts = []
    for k, surface in enumerate(talos.contacts):
        M = data.oMf[surface.frame_id]
        anchor = M if k else pin.SE3(pin.exp3(np.array([0.4, -0.5, 0.3])) @ M.rotation,
                                     M.translation + np.array([0.03, -0.04, 0.0]))
        contacts.append(SoleContact(surface, anchor, friction, kp=100.0))
    torque_rows = [6, 9, 20, model.nv - 1]
    scale = rng.uniform(0.01, 0.1, len(torque_rows))
    rows = PhysicalRows([c.sole_rows for c in contacts], model.nv, 110.0, torque_rows, scale)
    rows.fill(data.M, data.nle, v, [c.frame_terms(State(0.0, q, v, model, data)) for c in contacts])
    dyn_A, contact_A, rhs, torque_A, torque_lo, torque_hi, vertices = (
        rows.dynamics, rows.contacts, rows.contact_rhs, rows.torque, rows.torque_lo, rows.torque_hi, rows.positions)
    np.testing.assert_array_equal(rows.free_flyer_rhs, -data.nle[:6])

    n = model.nv + sum(c.n_forces for c in contacts)
    assert rows.variables == n and dyn_A.shape == (model.nv, n) and contact_A.shape == (12, model.nv)   # on q̈ alone
    np.testing.assert_array_equal(dyn_A[:, :model.nv], data.M)
    col = model.nv
    for k, c in enumerate(contacts):
        M = data.oMf[c.frame_id]
        J_ref = pin.getFrameJacobian(model, data, c.frame_id, LWA)
        acc = pin.getFrameClassicalAcceleration(model, data, c.frame_id, LWA).vector
        error = np.r_[M.translation - c.anchor.translation, pin.log3(M.rotation @ c.anchor.rotation.T)]
        assert np.linalg.norm(error[3:]) == pytest.approx(0.0 if k else np.linalg.norm([0.4, -0.5, 0.3]))
        np.testing.assert_allclose(contact_A[6 * k:6 * k + 6], J_ref, rtol=0, atol=1e-14)
        np.testing.assert_allclose(rhs[6 * k:6 * k + 6], -acc - c.kd * (J_ref @ v) - c.kp * error, rtol=1e-12, atol=1e-10)
        G = np.zeros((6, 3 * len(c.vertices)))
        for i, r in enumerate(c.vertices @ M.rotation.T):
            G[:3, 3 * i:3 * i + 3] = np.eye(3)
            G[3:, 3 * i:3 * i + 3] = pin.skew(r)
        np.testing.assert_allclose(dyn_A[:, col:col + c.n_forces], -J_ref.T @ G @ c.basis * 110.0, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(vertices[k], c.vertices @ M.rotation.T + M.translation, rtol=0, atol=1e-15)
        col += c.n_forces
    np.testing.assert_allclose(torque_A, dyn_A[torque_rows] * scale[:, None], rtol=1e-15, atol=0)
    np.testing.assert_allclose(torque_lo, -1.0 - data.nle[torque_rows] * scale, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(torque_hi, 1.0 - data.nle[torque_rows] * scale, rtol=1e-15, atol=1e-15)

    # an answer x read back: q̈, τ from the actuated rows, the vertex forces B ρ (N), their ZMP
    x = rng.normal(0.0, 1.0, n)
    a, tau, forces, zmp = rows.outcome(data.nle, x)
    np.testing.assert_array_equal(a, x[:model.nv])
    np.testing.assert_allclose(tau, dyn_A[6:] @ x + data.nle[6:], rtol=1e-12, atol=1e-9)
    col, total, about = model.nv, 0.0, np.zeros(2)
    for c, f, p in zip(contacts, forces, vertices):
        expected = (c.basis @ x[col:col + c.n_forces] * 110.0).reshape(-1, 3)
        np.testing.assert_allclose(f, expected, rtol=1e-12, atol=1e-9)
        total += expected[:, 2].sum()
        about += expected[:, 2] @ p[:, :2]
        col += c.n_forces
    np.testing.assert_allclose(zmp, about / total, rtol=1e-12)


@pytest.mark.parametrize("mask", [[1, 1, 1, 1, 1, 1], [1, 0, 1, 0, 1, 1], [0, 1, 0, 0, 0, 0]])
def test_the_compiled_task_rows_match_the_laws_written_out(talos, mask):
    """OperationalTask's rows (compiled: OperationalRows) against eq. (18)-(19) written out here with
    Pinocchio and numpy at a moving, bent configuration, the target's angles ±2π away from the frame's
    plus an error (which the rows wrap back); and PostureTask's PD (PosturePD) on joints out of order,
    with and without feed-forward."""
    from dynamimic.control.tasks import State

    model, data = talos.model, talos.model.createData()
    rng = np.random.default_rng(5)
    q = pin.integrate(model, talos.q_reference, 0.3 * rng.standard_normal(model.nv))
    v = rng.standard_normal(model.nv)
    pin.computeAllTerms(model, data, q, v)
    pin.updateFramePlacements(model, data)
    state = State(0.3, q, v, model, data)
    hand = talos.frame_id("arm_right_7_link")
    M = data.oMf[hand]
    rpy = pin.rpy.matrixToRpy(M.rotation)
    x_ref = np.r_[M.translation + [0.05, -0.02, 0.1], rpy + [2 * np.pi + 0.1, -2 * np.pi - 0.2, 0.3]]
    xd_ref, xdd_ref = rng.standard_normal(6), rng.standard_normal(6)
    task = OperationalTask("hand", hand, mask, lambda t: (x_ref, xd_ref, xdd_ref), 100.0)
    A, rhs = task.rows(0.3, state)

    J = pin.getFrameJacobian(model, data, hand, LWA)
    drift = pin.getFrameClassicalAcceleration(model, data, hand, LWA).vector
    vel = J @ v
    E_inv = pin.rpy.computeRpyJacobianInverse(rpy, LWA)
    rate = E_inv @ vel[3:]
    E_dot = pin.rpy.computeRpyJacobianTimeDerivative(rpy, rate, LWA)
    kp, kd = 100.0, 20.0
    A_ref = np.vstack([J[:3], E_inv @ J[3:]])
    rhs_ref = np.r_[xdd_ref[:3] + kd * (xd_ref[:3] - vel[:3]) + kp * (x_ref[:3] - M.translation) - drift[:3],
                    xdd_ref[3:] + kd * (xd_ref[3:] - rate) + kp * np.array([0.1, -0.2, 0.3])
                    - E_inv @ (drift[3:] - E_dot @ rate)]
    selected = np.flatnonzero(mask)
    np.testing.assert_allclose(A, A_ref[selected], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(rhs, rhs_ref[selected], rtol=1e-12, atol=1e-10)

    joints = np.array([20, 7, 8, 31, 6])
    q_ref, v_ref, a_ref = rng.standard_normal((3, joints.size))
    for feedforward in (False, True):
        posture = PostureTask("some joints", joints, lambda t: (q_ref, v_ref, a_ref), 50.0, feedforward)
        J_posture, rhs = posture.rows(0.3, state)
        expected = 50.0 * (q_ref - q[joints + 1]) + 2 * np.sqrt(50.0) * (v_ref - v[joints]) + (a_ref if feedforward else 0.0)
        np.testing.assert_allclose(rhs, expected, rtol=1e-14, atol=1e-12)
        np.testing.assert_array_equal(J_posture, np.eye(model.nv)[joints])


def test_the_compiled_com_rows_match_the_law_written_out(talos):
    """ComTask's PD (compiled: ComPD) against J_com q̈ = c̈* + λv (ċ* − ċ) + λp (c* − c) − drift written out in
    Python floats, to the bit, on each axis selection, with targets given as lists or as arrays; a target
    of the wrong size is refused."""
    from dynamimic.control.tasks import ComTask, State

    model, data = talos.model, talos.model.createData()
    rng = np.random.default_rng(6)
    q = pin.integrate(model, talos.q_reference, 0.3 * rng.standard_normal(model.nv))
    v = rng.standard_normal(model.nv)
    pin.computeAllTerms(model, data, q, v)
    pin.centerOfMass(model, data, pin.KinematicLevel.ACCELERATION)
    state = State(0.3, q, v, model, data)
    c, cd, cdd = data.com[0].tolist(), data.vcom[0].tolist(), data.acom[0].tolist()
    target = [rng.standard_normal(3).tolist() for _ in range(3)]
    kp = 70.0
    kd = 2.0 * np.sqrt(kp)
    for mask in ([1, 1, 1], [1, 1, 0], [0, 0, 1], [1, 0, 1]):
        axes = np.flatnonzero(mask)
        expected = [kd * (target[1][a] - cd[a]) + kp * (target[0][a] - c[a]) + (target[2][a] - cdd[a]) for a in axes]
        for given in (target, [np.array(x) for x in target]):
            task = ComTask("com", mask, lambda t: given, kp)
            J, rhs = task.rows(0.3, state)
            assert rhs.tolist() == expected
            np.testing.assert_array_equal(J, data.Jcom[axes])
    with pytest.raises(ValueError, match="3"):
        ComTask("com", [1, 1, 0], lambda t: ([0.0, 0.0], [0.0, 0.0], [0.0, 0.0]), kp).rows(0.3, state)


def test_the_reference_on_the_loop_grid_is_the_reference_evaluated_at_each_instant(talos):
    """on_grid tabulates the targets for many of the loop's instants at once: the numbers are those of
    one evaluation at each instant, to the bit, through the start blend and across the table's chunks,
    and they are read-only as the others; some joints' target (joints_of) gives the joints' entries."""
    from dataclasses import replace

    from dynamimic.control.reference import GRID_CHUNK

    base = held_posture(talos, 2.5)
    q = base.q.copy()
    q[:, 7:] += 0.1 * np.sin(np.outer(base.t, np.arange(1, talos.nq - 6)))   # every joint moving
    start = q[0].copy()
    start[7:] += 0.05
    one_at_a_time, gridded = (ReferenceTrajectory(replace(base, q=q), talos) for _ in range(2))
    for reference in (one_at_a_time, gridded):
        reference.start_from(start)
    gridded.on_grid(1e-3)
    sole = talos.contacts[0].frame_id
    some = [(cols, reference.joints_of(cols)) for cols in (np.array([20, 3, 4, 0]), slice(2, 9))
            for reference in (one_at_a_time, gridded)]   # joints out of order, and a run of them
    for k in (0, 1, 250, 499, 500, 501, GRID_CHUNK - 1, GRID_CHUNK, GRID_CHUNK + 1, 2 * GRID_CHUNK + 400, 2500):
        t = k * 1e-3
        for target in (lambda r: r.joints(t), lambda r: r.com_state(t), lambda r: r.frame_state(sole, t)):
            for a, b in zip(target(one_at_a_time), target(gridded)):
                np.testing.assert_array_equal(a, b)
        for cols, joints_of in some:   # (their own tables on the grid: the joints' entries)
            for a, b in zip(one_at_a_time.joints(t), joints_of(t)):
                np.testing.assert_array_equal(a[cols], b)
        assert gridded.joints(t)[0] is gridded.joints(t)[0]   # read from the table
        with pytest.raises(ValueError):
            gridded.joints(t)[1][0] = 0.0
    assert not np.array_equal(gridded.joints(0.25)[1], one_at_a_time._joints.state(0.25)[1])   # blended there


def test_trajectories_at_many_instants_are_those_at_each_instant(talos):
    """The trajectory helpers and an edit's target take an array of instants (ReferenceTrajectory.tabulated
    evaluates an edit's target so, a chunk of the loop's grid at once): the values at each instant are
    those of one evaluation there, to the bit, before, at, between and after keyframes and windows; and
    the tabulated target on the grid gives them too, read-only."""
    from dynamimic.control.edits import add_operational_edit, faded
    from dynamimic.control.tasks import sinusoid

    times = np.r_[0.0, 0.2, 0.2005, 0.5, 0.777, 1.0, 1.3, 1.6, 2.0, 2.4,
                  np.random.default_rng(2).uniform(0.0, 2.5, 3000)]   # (and many more: an evaluation that rounded
    # otherwise at many instants than at one would show at a fraction of them, as x ** 2 does, a square in
    # numpy and pow(x, 2) in Python, 1 ulp apart at 0.1 % of values)
    trajectories = [keyframes([0.2, 0.5, 1.6], [[0.0, 1.0], [0.3, -0.2], [0.1, 0.4]]), keyframes([0.5], [[2.0]]),
                    sinusoid([0.01, 0.02], 1.7, np.array([0.3, -1.0]), 0.1), constant([0.1, -0.3]),
                    faded(sinusoid([0.01], 2.0), Window(0.3, 1.5), 0.3), faded(constant([0.1]), Window(0.5, 0.5), 0.3),
                    faded(constant([0.1]), Window(0.6, 1.2), 0.3)]   # (a window of two ramps: no plateau)
    for trajectory in trajectories:
        many = trajectory(times)
        for k, t in enumerate(times):
            for a, b in zip(many, trajectory(float(t))):
                np.testing.assert_array_equal(a[k], b)
    # and the values themselves: held, at a keyframe, minimum jerk between (u = 0.25 of 0.5 -> 1.6)
    x, xd, xdd = trajectories[0](times)
    np.testing.assert_array_equal(x[[0, 1, 3, 8]], [[0.0, 1.0], [0.0, 1.0], [0.3, -0.2], [0.1, 0.4]])
    np.testing.assert_array_equal(xd[[0, 3, 8]], np.zeros((3, 2)))
    u, span = (0.775 - 0.5) / 1.1, 1.1
    blend = u ** 3 * (10 - 15 * u + 6 * u * u)
    np.testing.assert_allclose(trajectories[0](0.775)[0], [0.3 - 0.2 * blend, -0.2 + 0.6 * blend])
    np.testing.assert_allclose(trajectories[0](0.775)[1], np.array([-0.2, 0.6]) * 30 * u * u * (1 - u) ** 2 / span)
    s = 2 * np.pi * 1.7 * (times - 0.1)[:, None] + [0.3, -1.0]
    np.testing.assert_allclose(trajectories[2](times)[0], [0.01, 0.02] * np.sin(s), rtol=1e-14)
    peak = trajectories[-1](np.array([0.6, 0.9, 1.2]))
    np.testing.assert_allclose(peak[0][:, 0], [0.0, 0.1, 0.0], atol=1e-15)
    np.testing.assert_allclose(peak[1][:, 0], 0.0, atol=1e-12)

    reference = ReferenceTrajectory(standing_reference(talos, 2.5, {"arm_right_4_joint": -1.2}), talos)
    stack = Stack([ContactSchedule(c.frame, [Window(-np.inf, np.inf)]) for c in talos.contacts])
    add_operational_edit(stack, talos, reference, "hand", "arm_right_7_link", ["x", "z"],
                         [(Window(0.4, 1.2), sinusoid([0.02, 0.03], 1.5)), (Window(1.5, 2.2), constant([0.0, 0.1]))], 50.0)
    target = stack.tasks[-1].task.target
    hand = talos.frame_id("arm_right_7_link")
    beyond = np.r_[-0.5, times, 3.0]   # before and after the clip too
    for a, b in zip(reference.frame_states(hand, beyond), zip(*(reference.frame_state(hand, t) for t in beyond))):
        np.testing.assert_array_equal(a, np.array(b))
    instants = [k * 1e-3 for k in (0, 450, 1000, 1300, 1900, 2400)]   # the loop's
    one_at_a_time = {t: tuple(np.copy(a) for a in target(t)) for t in instants}
    reference.on_grid(1e-3)
    for t in instants:
        on_grid = target(t)
        assert on_grid[0] is target(t)[0]   # read from the table
        for a, b in zip(on_grid, one_at_a_time[t]):
            np.testing.assert_array_equal(a, b)
        with pytest.raises(ValueError):
            on_grid[0][0] = 0.0
    assert one_at_a_time[instants[1]][0][2] != one_at_a_time[instants[3]][0][2]   # the offset moves the target
