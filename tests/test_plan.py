"""The look-ahead (dynamimic.plan): Crocoddyl's dynamics against Pinocchio's, the contact plan, and a plan's
knots checked independently (dynamics, wrench cones, torque limits, landings)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dynamimic.control.reference import standing_reference


def test_crocoddyl_matches_pinocchio(talos):
    """Crocoddyl's contact forward dynamics on one Talos state, both soles held (6D, no Baumgarte term),
    against the KKT system built from Pinocchio's own terms: catches a libcrocoddyl built against another
    libpinocchio's Model layout (pin 4.1.0 under crocoddyl 3.2.1: gravity read as 0, wrong frames)."""
    import crocoddyl

    model = talos.model
    rng = np.random.default_rng(3)
    q = pin.integrate(model, talos.q_reference, 0.1 * rng.standard_normal(model.nv))
    v = 0.3 * rng.standard_normal(model.nv)
    u = 20.0 * rng.standard_normal(model.nv - 6)
    state = crocoddyl.StateMultibody(model)
    actuation = crocoddyl.ActuationModelFloatingBase(state)
    contacts = crocoddyl.ContactModelMultiple(state, actuation.nu)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    for c in talos.contacts:
        contacts.addContact(c.frame, crocoddyl.ContactModel6D(state, c.frame_id, data.oMf[c.frame_id],
                                                             pin.ReferenceFrame.LOCAL, actuation.nu, np.zeros(2)))
    costs = crocoddyl.CostModelSum(state, actuation.nu)
    frame = talos.frame_id("arm_left_7_link")
    costs.addCost("hand", crocoddyl.CostModelResidual(
        state, crocoddyl.ResidualModelFramePlacement(state, frame, pin.SE3.Identity(), actuation.nu)), 1.0)
    dam = crocoddyl.DifferentialActionModelContactFwdDynamics(state, actuation, contacts, costs, 0.0, True)
    dam_data = dam.createData()
    dam.calc(dam_data, np.concatenate([q, v]), u)

    # the KKT system: M a − Jᵀ λ = Sᵀu − b, J a = −(spatial drift of each sole, LOCAL)
    M = pin.crba(model, data, q)
    b = pin.nonLinearEffects(model, data, q, v)
    pin.computeJointJacobians(model, data, q)
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)
    J = np.vstack([pin.getFrameJacobian(model, data, c.frame_id, pin.ReferenceFrame.LOCAL) for c in talos.contacts])
    drift = np.concatenate([pin.getFrameAcceleration(model, data, c.frame_id, pin.ReferenceFrame.LOCAL).vector
                            for c in talos.contacts])
    kkt = np.block([[M, -J.T], [J, np.zeros((len(J), len(J)))]])
    solution = np.linalg.solve(kkt, np.concatenate([np.r_[np.zeros(6), u] - b, -drift]))
    assert np.abs(dam_data.xout - solution[:model.nv]).max() < 1e-8 * max(1.0, np.abs(solution[:model.nv]).max())
    assert np.linalg.norm(model.gravity.linear - [0, 0, -9.81]) < 1e-12
    # the hand's placement residual is Pinocchio's log6 of its placement
    r = dam_data.costs.costs["hand"].residual.r
    assert np.abs(r - pin.log6(data.oMf[frame]).vector).max() < 1e-10


def stepping_reference(robot, lift: float, land: float, duration: float, shift=(0.0, 0.0)):
    """Standing, the left sole off the floor over [lift, land] in the phases; after the landing the
    whole reference moved by `shift` (x, y) over 0.3 s (a reference that travels)."""
    motion = standing_reference(robot, duration)
    left = motion.contact_frames.index("left_sole_link")
    motion.contact[(motion.t > lift) & (motion.t < land), left] = False
    ramp = np.clip((motion.t - land) / 0.3, 0.0, 1.0)
    motion.q[:, 0] += shift[0] * ramp
    motion.q[:, 1] += shift[1] * ramp
    return motion


@pytest.fixture(scope="module")
def step_plan(talos):
    from dynamimic.plan import plan_motion

    return plan_motion(talos, stepping_reference(talos, 0.6, 1.2, 2.0))


def test_the_contact_plan_keeps_a_foot_down_where_the_robot_would_fly(talos):
    from dynamimic.control.stack import ContactSchedule, Window
    from dynamimic.plan.contacts import make_contact_plan

    q = standing_reference(talos, 2.0).q[0]
    schedules = [ContactSchedule("left_sole_link", [Window(-np.inf, 1.0), Window(1.5, np.inf)]),
                 ContactSchedule("right_sole_link", [Window(-np.inf, 1.0), Window(1.4, np.inf)])]
    plan = make_contact_plan(talos, schedules, lambda t: q, 0.01, 201, q)
    table = plan.contact_table()
    assert table.any(axis=1).all()   # a sole on the floor at every knot
    assert any("does not fly" in c["change"] for c in plan.changes)


def test_a_foothold_out_of_reach_is_moved_into_it_and_the_change_is_recorded(talos):
    from dynamimic.control.stack import ContactSchedule, Window
    from dynamimic.plan.contacts import MAX_STEP, MIN_WIDTH, make_contact_plan

    q = standing_reference(talos, 3.0).q[0]
    far = q.copy()
    far[0] += 1.5   # the reference's left sole (and all) 1.5 m ahead when it lands
    schedules = [ContactSchedule("left_sole_link", [Window(-np.inf, 1.0), Window(1.5, np.inf)]),
                 ContactSchedule("right_sole_link", [Window(-np.inf, np.inf)])]
    plan = make_contact_plan(talos, schedules, lambda t: far if t > 1.2 else q, 0.01, 301, q)
    right, landed = plan.stances[1][0].foothold, plan.stances[0][1].foothold
    local = right.rotation.T @ (landed.translation - right.translation)
    assert np.hypot(local[0], local[1]) <= MAX_STEP + 1e-9 and local[1] >= MIN_WIDTH - 1e-9
    assert landed.translation[2] == 0.0
    assert any(c["change"].startswith("foothold moved") for c in plan.changes)


CONE_SLACK_N = 1.0   # N, about 0.1 % of Talos' weight


def test_a_plans_knots_satisfy_the_dynamics_cones_and_torque_limits(talos, step_plan):
    """Recomputed here with Pinocchio (RNEA with the soles' wrenches as external forces), not read from
    Crocoddyl: the residual, the friction and centre-of-pressure cones of the soles in contact (μ of the
    robot YAML, the sole's rectangle) and |τ| within the URDF's limits, at every knot."""
    plan = step_plan
    model, data = talos.model, talos.model.createData()
    table = plan.contacts.contact_table()
    for k in range(len(plan.tau)):
        fext = pin.StdVec_Force()
        for _ in range(model.njoints):
            fext.append(pin.Force.Zero())
        for j, c in enumerate(talos.contacts):
            f = plan.wrenches[k, j]
            if not table[k, j]:
                assert np.all(f == 0.0)
                continue
            frame = model.frames[c.frame_id]
            fext[frame.parentJoint] += frame.placement.act(pin.Force(f))
            half = np.abs(c.vertices[:, :2]).max(axis=0)
            # (the cones are barriers: the answer may graze them, by at most CONE_SLACK here)
            assert np.hypot(f[0], f[1]) <= talos.friction * f[2] + CONE_SLACK_N
            assert max(abs(f[3]) - half[1] * f[2], abs(f[4]) - half[0] * f[2]) <= CONE_SLACK_N * half[0]
        tau = pin.rnea(model, data, plan.q[k], plan.v[k], plan.a[k], fext)
        assert np.abs(tau[:6]).max() < 1e-6 and np.abs(tau[6:] - plan.tau[k]).max() < 1e-6
        assert np.all(np.abs(plan.tau[k]) <= model.effortLimit[6:] + 1e-9)
    assert plan.info["violations"]["shooting_defect"]["max"] < 1e-6


def test_a_planned_step_lifts_and_lands_flat_where_it_was_planned(talos, step_plan):
    """The swing carries the sole over the floor (every corner of it), and it lands on its foothold,
    flat and at rest, and stays there: the plan's contact holds a sole that is already where it
    stands, not one that its Baumgarte term must still pull in."""
    plan = step_plan
    model, data = talos.model, talos.model.createData()
    left = talos.contact("left_sole_link")
    lifted, landed = plan.contacts.stances[0]
    heights, corners = [], []
    for k in range(lifted.last, landed.first + 1):
        pin.framesForwardKinematics(model, data, plan.q[k])
        M = data.oMf[left.frame_id]
        heights.append(M.translation[2])
        corners.append(min(M.act(vertex)[2] for vertex in left.vertices))
    assert max(heights) > 0.02   # the sole was carried, not dragged
    assert min(corners) > -1e-3
    for k in range(landed.first, landed.last + 1):
        pin.forwardKinematics(model, data, plan.q[k], plan.v[k])
        pin.updateFramePlacements(model, data)
        placed = data.oMf[left.frame_id]
        assert np.linalg.norm(placed.translation - landed.foothold.translation) < 2e-3
        assert np.linalg.norm(pin.log3(placed.rotation.T @ landed.foothold.rotation)) < 0.01
        speed = pin.getFrameVelocity(model, data, left.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear
        assert np.linalg.norm(speed) < 0.02


def test_a_plans_knots_stay_within_the_joint_limits(talos, step_plan):
    model = talos.model
    assert np.all(step_plan.q[:, 7:] >= model.lowerPositionLimit[7:] - 1e-3)
    assert np.all(step_plan.q[:, 7:] <= model.upperPositionLimit[7:] + 1e-3)
    assert np.all(np.abs(step_plan.v[:, 6:]) <= model.velocityLimit[6:] + 1e-2)


def test_a_sole_in_the_air_at_the_start_is_put_flat_and_clear_of_the_floor(talos):
    """A capture can start on one foot with the other tilted so far that a corner of the robot's sole
    is under the floor (05_02: 60° off flat, 5 cm under): the start lifts and flattens it, the sole
    down stays put."""
    from dynamimic.control.contacts import CLEAR_HEIGHT, flat_on_floor

    model, data = talos.model, talos.model.createData()
    left, right = talos.contact("left_sole_link"), talos.contact("right_sole_link")
    q = talos.q_reference.copy()
    names = talos.actuated_joint_names
    q[7 + names.index("leg_left_5_joint")] += 0.8    # the left ankle pitched 0.8 rad: a corner 4 cm under
    started = flat_on_floor(talos, q, [right.frame_id])
    pin.framesForwardKinematics(model, data, started)
    up, down = data.oMf[left.frame_id], data.oMf[right.frame_id]
    assert min(up.act(vertex)[2] for vertex in left.vertices) >= CLEAR_HEIGHT - 1e-6
    assert abs(up.rotation[2, 2] - 1.0) < 1e-9 and abs(down.rotation[2, 2] - 1.0) < 1e-9
    assert abs(down.translation[2]) < 1e-9


def test_the_stack_tracks_a_plan_through_its_step(talos, step_plan):
    """The 1 kHz stack on the plan (its phases, COM and feed-forward): the step is taken when planned,
    the robot stays up, the physics holds, and it stays within centimetres of the plan."""
    from dynamimic.control import DynamicsOptions, ReferenceTrajectory, default_stack, run_inverse_dynamics
    from test_dynamics import check_physics

    from dynamimic.plan import TRACKED

    reference = ReferenceTrajectory(step_plan.as_reference(talos), talos, **TRACKED)
    motion = run_inverse_dynamics(talos, reference, default_stack(talos, reference, planned=True),
                                  DynamicsOptions(gate_lift_offs=False))
    left = motion.contact_frames.index("left_sole_link")
    off = motion.t[~motion.contact_active[:, left]]
    lifted, landed = step_plan.contacts.stances[0]
    # (the plan lands the sole on the floor: the stack's touch-down needs no wait for it)
    assert abs(off[0] - lifted.last * 0.01) < 0.02 and abs(off[-1] - landed.first * 0.01) < 0.02
    assert motion.hqp_failures == 0
    check_physics(motion, talos, stride=25)
    knots = np.round(step_plan.t / 0.001).astype(int)
    assert np.abs(motion.q[knots, :3] - step_plan.q[:, :3]).max() < 0.01


def test_a_plan_that_cannot_exist_names_the_time_and_the_reason(talos):
    """A 2 m step in 0.2 s: the swing is too short to take and the base cannot follow: a PlanError that
    says when and why, no motion."""
    from dynamimic.plan import PlanError, plan_motion

    with pytest.raises(PlanError) as error:
        plan_motion(talos, stepping_reference(talos, 0.8, 1.0, 2.0, shift=(2.0, 0.0)))
    message = str(error.value)
    assert "at t = " in message and "cannot follow" in message
    assert 0.5 <= error.value.t <= 1.5
