"""The MuJoCo check: the twin model agrees with Pinocchio, and replays behave as the physics says."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from dynamimic.analysis.metrics import vertex_positions
from dynamimic.cli import main
from dynamimic.control import ReferenceTrajectory, default_stack, run_inverse_dynamics
from dynamimic.control.loop import Motion
from dynamimic.physics.mujoco_model import build_simulation, mass_matrix
from dynamimic.physics.replay import replay, replay_metrics
from dynamimic.physics.validate import validate

from conftest import CMU_CLIPS, MOCAP_DIR, require_shared_data
from test_dynamics import standing_reference

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
VALIDATION_FIELDS = {"fell", "fall_time_s", "fall_reason", "simulated_s", "max_foot_slip_m", "tracking_rms_rad",
                     "max_torque_ratio", "torque_saturated_fraction", "feedforward_share"}


@pytest.fixture(scope="module")
def sim(talos):
    return build_simulation(talos)


def random_configuration(robot, rng):
    q = pin.randomConfiguration(robot.model, np.maximum(robot.q_lower, -3), np.minimum(robot.q_upper, 3))
    q[:3] = rng.normal(size=3)
    return q


def test_mass_matrix_equals_crba(talos, sim):
    rng = np.random.default_rng(3)
    data = talos.model.createData()
    for _ in range(5):
        q = random_configuration(talos, rng)
        expected = pin.crba(talos.model, data, q)
        expected = np.triu(expected) + np.triu(expected, 1).T
        assert np.abs(mass_matrix(sim, q) - expected).max() < 1e-9


def test_state_mapping_agrees_on_positions_and_velocities(talos, sim):
    """Same q, v in both: every mapped frame at the same place, moving at the same velocity."""
    rng = np.random.default_rng(4)
    q = random_configuration(talos, rng)
    v = rng.normal(size=talos.nv)
    qpos, qvel = sim.to_mujoco(q, v)
    back_q, back_v = sim.from_mujoco(qpos, qvel)
    assert np.allclose(back_q, q) and np.allclose(back_v, v)
    data = mujoco.MjData(sim.model)
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(sim.model, data)
    pdata = talos.model.createData()
    pin.forwardKinematics(talos.model, pdata, q, v)
    pin.updateFramePlacements(talos.model, pdata)
    velocity = np.zeros(6)
    for link in talos.mocap_map:
        body = sim.model.body(link.frame).id
        assert np.allclose(data.xpos[body], pdata.oMf[link.frame_id].translation, atol=1e-9)
        mujoco.mj_objectVelocity(sim.model, data, mujoco.mjtObj.mjOBJ_XBODY, body, velocity, 0)  # body origin, world axes
        expected = pin.getFrameVelocity(talos.model, pdata, link.frame_id, LWA)
        assert np.allclose(velocity[3:], expected.linear, atol=1e-9)
        assert np.allclose(velocity[:3], expected.angular, atol=1e-9)


def gravity_compensation(robot, q):
    """τ and 8 vertical vertex forces that hold q still: the base rows of rnea(q, 0, 0) = Jᵀ f (least
    norm over the vertex forces), the joint rows then give τ."""
    model, data = robot.model, robot.model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    rows = []
    for c in robot.contacts:
        J = pin.getFrameJacobian(model, data, c.frame_id, LWA)
        R = data.oMf[c.frame_id].rotation
        for p in c.vertices:
            rows.append((J[:3] - np.cross(R @ p, J[3:].T).T)[2])
    Jz = np.array(rows)
    g = pin.rnea(model, data, q, np.zeros(model.nv), np.zeros(model.nv))
    fz = np.linalg.lstsq(Jz[:, :6].T, g[:6], rcond=None)[0]
    assert fz.min() > 0
    return g[6:] - Jz[:, 6:].T @ fz


def test_standing_with_gravity_compensation_stays_up(talos, sim):
    q = held = standing_reference(talos, 0.1).q[0]
    tau = gravity_compensation(talos, q)
    t = np.arange(5001) * 1e-3
    Q, V = np.tile(held, (len(t), 1)), np.zeros((len(t), talos.nv))
    result = replay(sim, t, Q, V, np.tile(tau, (len(t), 1)))
    m = replay_metrics(result, Q, np.ones((len(t), 2), bool), sim.torque_limit)
    assert not m["fell"] and m["simulated_s"] == pytest.approx(5.0)
    assert m["max_foot_slip_m"] < 1e-3
    assert m["tracking_rms_rad"] < 1e-3
    assert m["feedforward_share"] > 0.9   # the servos only correct


@pytest.fixture(scope="module")
def posture_motion(talos):
    """2 s of inverse dynamics: the arms and torso move to a new posture and back is not needed."""
    target = {"arm_left_1_joint": 0.4, "arm_right_4_joint": -1.2, "torso_1_joint": 0.3, "leg_left_4_joint": 0.5}
    reference = ReferenceTrajectory(standing_reference(talos, 2.0, target), talos)
    return run_inverse_dynamics(talos, reference, default_stack(talos, reference)), reference


def test_mujoco_forward_dynamics_reproduces_the_motion(talos, sim, posture_motion):
    """MuJoCo, given the motion's τ and vertex forces (floor contact off), gives back the motion's q̈:
    the rigid-body dynamics of the motion are confirmed by a second engine."""
    motion, _ = posture_motion
    model = sim.model
    saved = model.opt.disableflags
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    n = len(sim.dof_address)
    gains, bias = model.actuator_gainprm.copy(), model.actuator_biasprm.copy()
    model.actuator_gainprm[n:], model.actuator_biasprm[n:] = 0.0, 0.0   # servos off
    try:
        data = mujoco.MjData(model)
        points = vertex_positions(motion, talos)
        for k in range(0, len(motion.t), 97):
            data.qpos[:], data.qvel[:] = sim.to_mujoco(motion.q[k], motion.v[k])
            data.ctrl[:] = 0.0
            data.ctrl[:n] = motion.tau[k]
            data.qfrc_applied[:] = 0.0
            mujoco.mj_forward(model, data)   # positions and cdof, which mj_applyFT needs
            for c, body in enumerate(sim.sole_bodies):
                for f, p in zip(motion.f_vertices[k, c], points[k, c]):
                    mujoco.mj_applyFT(model, data, f, np.zeros(3), p, body, data.qfrc_applied)
            mujoco.mj_forward(model, data)
            # MuJoCo's free-joint linear velocity is the world one, R v: its rate adds ω × v
            t_inv = np.column_stack([sim.to_mujoco(motion.q[k], e)[1] for e in np.eye(talos.nv)])
            a = np.linalg.solve(t_inv, data.qacc)
            a[:3] -= np.cross(motion.v[k, 3:6], motion.v[k, :3])
            assert np.abs(a - motion.a[k]).max() < 1e-6 * max(1.0, np.abs(motion.a[k]).max())
    finally:
        model.opt.disableflags = saved
        model.actuator_gainprm[:], model.actuator_biasprm[:] = gains, bias


def test_reshaped_motion_stays_up_and_the_kinematic_reference_needs_more(talos, posture_motion):
    motion, reference = posture_motion
    metrics, replays = validate(talos, motion, reference)
    reshaped, kinematic = metrics["reshaped"], metrics["kinematic"]
    assert set(reshaped) >= VALIDATION_FIELDS and set(kinematic) >= VALIDATION_FIELDS
    assert not reshaped["fell"]
    assert reshaped["max_foot_slip_m"] < 2e-3
    assert reshaped["max_torque_ratio"] <= 1.0
    assert reshaped["tracking_rms_rad"] < 5e-3
    # The servos alone, on q*, track worse: they lack the dynamics the feed-forward carries.
    assert kinematic["tracking_rms_rad"] > 2 * reshaped["tracking_rms_rad"]
    assert len(replays["reshaped"].t) == len(motion.t)


def test_validate_command_writes_every_field(tmp_path, talos, posture_motion):
    motion, reference = posture_motion
    motion.save(tmp_path / "motion.npz")
    reference.reference.save(tmp_path / "reference.npz")
    assert main(["validate", str(tmp_path / "motion.npz")]) == 0
    out = json.loads((tmp_path / "validation.json").read_text())
    assert set(out) == {"reshaped", "kinematic"}
    for m in out.values():
        assert set(m) >= VALIDATION_FIELDS


def test_validate_refuses_a_broken_motion_file(tmp_path, capsys):
    bad = tmp_path / "motion.npz"
    np.savez(bad, t=np.arange(3.0), q=np.full((3, 39), np.nan))
    assert main(["validate", str(bad)]) == 2
    assert "missing" in capsys.readouterr().err
    assert not (tmp_path / "validation.json").exists()


def test_video_renders_or_says_why(tmp_path, talos, posture_motion):
    from dynamimic.physics.video import RenderingUnavailable, render_video

    motion, reference = posture_motion
    short = Motion(motion.t[:300], motion.q[:300], motion.v[:300], motion.a[:300], motion.tau[:300],
                   motion.contact_frames, motion.contact_vertices, motion.f_vertices[:300],
                   motion.contact_active[:300], motion.zmp[:300], motion.com[:300], motion.joint_names)
    try:
        path = render_video(talos, short, tmp_path / "m.mp4", reference, fps=20, size=(128, 160))
    except RenderingUnavailable as e:
        pytest.skip(f"no OpenGL here: {e}")
    import imageio_ffmpeg

    frames = imageio_ffmpeg.read_frames(str(path))
    meta = next(frames)
    assert meta["size"] == (160, 128) and sum(1 for _ in frames) == 6


@pytest.mark.parametrize("clip", CMU_CLIPS or ["(no clips)"])
def test_kinematic_validation_runs_on_the_shared_clips(clip, talos):
    """Each shared clip's q* replayed by the servos alone writes every field (which clips stay up is a
    figure for the notes, not a test)."""
    require_shared_data()
    from dynamimic.control import ReferenceTrajectory
    from dynamimic.mocap import load_mocap
    from dynamimic.physics.validate import validate_kinematic
    from dynamimic.retarget.cache import cached_retarget

    path = MOCAP_DIR / clip
    reference, _, _ = cached_retarget(load_mocap(path), talos, path, None)
    m = validate_kinematic(talos, ReferenceTrajectory(reference, talos), duration=1.0)
    assert set(m) >= VALIDATION_FIELDS
    assert m["simulated_s"] > 0 and np.isfinite(m["tracking_rms_rad"]) and np.isfinite(m["max_foot_slip_m"])
    assert m["fell"] == (m["fall_time_s"] is not None)
