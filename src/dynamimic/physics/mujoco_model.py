"""The MuJoCo twin of a `RobotModel`, compiled from the same URDF (no hand-written copy).

MuJoCo shares no code with Pinocchio, which is the point: a motion that stays up here was not made
consistent by construction. What is added to the URDF:

* a free joint on the root body, a floor plane, and one box per sole whose bottom face is the sole's
  contact rectangle (its corners are the vertices of the robot YAML), so the contacts are those of the
  inverse dynamics' vertex model; only these boxes and the floor collide with each other for support,
  every other robot geom may touch the floor only to signal a fall (robot geoms never collide with
  one another: the motion keeps no self-collision constraint);
* per actuated joint, a torque motor (the feed-forward) and a position servo (the joint controller,
  gains set by `replay`), their sum limited at the joint to the URDF's effort limit;
* joint damping and dry friction from the URDF set to zero, because the Pinocchio model that the
  motion was computed on has neither (the joint servos of `replay` stand for what a robot does about them).

Conventions differ and are mapped by joint name: MuJoCo orders joints by its body tree (torso, head,
arms, legs), writes the base quaternion w x y z, and its free-joint linear velocity is in the world
frame (Pinocchio's is in the base frame).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from ..robot.model import RobotModel, example_robot_data_dir

SOLE_BOX_HALF_HEIGHT = 0.005  # m: thin, so the box stays inside the foot above the sole plane
# Floor contact: MuJoCo's default (time constant 20 ms) lets Talos sink 5 mm and rock on its soles
# like on a mattress until it topples; 4 ms (four 1 ms steps, MuJoCo's advice is at least two) makes the
# floor rigid to within a millimetre. The cone is the exact (elliptic) Coulomb cone, which contains the
# inverse dynamics' inscribed pyramid.
CONTACT_SOLREF = [0.004, 1.0]
ROBOT_GROUP, FLOOR_GROUP = 2, 1   # contype bits: robot geoms collide with the floor, not with each other

_COMPILER = '<mujoco><compiler strippath="false" balanceinertia="true" fusestatic="false"/></mujoco>'


@dataclass
class SimulatedRobot:
    robot: RobotModel
    model: mujoco.MjModel
    qpos_address: np.ndarray     # MuJoCo qpos index of each joint of q[7:] (Pinocchio order)
    dof_address: np.ndarray      # MuJoCo dof index of each joint of v[6:]
    sole_bodies: list[int]       # MuJoCo body of each robot.contacts sole
    sole_geoms: list[int]
    floor_geom: int
    base_body: int
    torque_limit: np.ndarray     # per joint of v[6:]; actuators: feed-forward ones in this order, then servos

    def to_mujoco(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qpos = np.zeros(self.model.nq)
        qvel = np.zeros(self.model.nv)
        qpos[:3] = q[:3]
        qpos[3:7] = q[[6, 3, 4, 5]]
        qpos[self.qpos_address] = q[7:]
        rotation = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
        qvel[:3] = rotation @ v[:3]
        qvel[3:6] = v[3:6]
        qvel[self.dof_address] = v[6:]
        return qpos, qvel

    def from_mujoco(self, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.empty(self.robot.nq)
        v = np.empty(self.robot.nv)
        q[:3] = qpos[:3]
        q[3:7] = qpos[[4, 5, 6, 3]]
        q[7:] = qpos[self.qpos_address]
        rotation = pin.Quaternion(qpos[3], qpos[4], qpos[5], qpos[6]).toRotationMatrix()
        v[:3] = rotation.T @ qvel[:3]
        v[3:6] = qvel[3:6]
        v[6:] = qvel[self.dof_address]
        return q, v


def _urdf_for_mujoco(robot: RobotModel) -> str:
    text = robot.urdf_path.read_text()
    text = text.replace("package://example-robot-data/robots", str(example_robot_data_dir()))
    text, found = re.subn(r"(<robot\b[^>]*>)", lambda m: m.group(1) + _COMPILER, text, count=1)
    if not found:
        raise ValueError(f"{robot.urdf_path}: no <robot> element")
    return text


def build_simulation(robot: RobotModel, timestep: float = 1e-3) -> SimulatedRobot:
    spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(robot))
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    root = spec.worldbody.first_body()
    root.add_freejoint()
    for joint in spec.joints:
        joint.damping = np.zeros(3)
        joint.frictionloss = 0.0
    foot_bodies = {spec.body(c.frame).parent.name for c in robot.contacts}
    for geom in spec.geoms:
        # The feet's own meshes would add contacts outside the vertex model: the sole boxes replace them.
        on_foot = geom.parent.name in foot_bodies
        geom.contype = 0 if on_foot else ROBOT_GROUP
        geom.conaffinity = 0 if on_foot else FLOOR_GROUP
    mu = robot.friction
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                                    contype=FLOOR_GROUP, conaffinity=FLOOR_GROUP, friction=[mu, 0.005, 1e-4],
                                    solref=CONTACT_SOLREF)
    for c in robot.contacts:
        lo, hi = c.vertices.min(axis=0), c.vertices.max(axis=0)
        centre = (lo + hi) / 2
        spec.body(c.frame).add_geom(
            name=f"{c.frame}:box", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, SOLE_BOX_HALF_HEIGHT],
            pos=[centre[0], centre[1], centre[2] + SOLE_BOX_HALF_HEIGHT], contype=ROBOT_GROUP,
            conaffinity=FLOOR_GROUP, friction=[mu, 0.005, 1e-4], solref=CONTACT_SOLREF, mass=0.0,
            rgba=[0.9, 0.5, 0.1, 1])
    limits = robot.model.effortLimit[6:]
    for name, limit in zip(robot.actuated_joint_names, limits):
        joint = spec.joint(name)
        joint.actfrclimited = True
        joint.actfrcrange = [-limit, limit]
        spec.add_actuator(name=f"{name}:feedforward", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    for name in robot.actuated_joint_names:
        # force = kp (ctrl - q) - kd q̇, with kp and kd written by `replay`; implicitfast integrates
        # the damping implicitly, so stiff servos on light links stay stable at 1 kHz.
        servo = spec.add_actuator(name=f"{name}:servo", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        servo.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        servo.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    model = spec.compile()

    def joint(name):
        return model.joint(name)

    names = robot.actuated_joint_names
    return SimulatedRobot(
        robot=robot, model=model,
        qpos_address=np.array([joint(n).qposadr[0] for n in names]),
        dof_address=np.array([joint(n).dofadr[0] for n in names]),
        sole_bodies=[model.body(c.frame).id for c in robot.contacts],
        sole_geoms=[model.geom(f"{c.frame}:box").id for c in robot.contacts],
        floor_geom=model.geom("floor").id, base_body=model.body(root.name).id,
        torque_limit=np.asarray(limits, dtype=float))


def mass_matrix(sim: SimulatedRobot, q: np.ndarray) -> np.ndarray:
    """MuJoCo's joint-space mass matrix at the Pinocchio configuration q, in Pinocchio's velocity
    coordinates: with v_pin = T v_mj, ½ v_mjᵀ M_mj v_mj = ½ v_pinᵀ M_pin v_pin, so M_pin = T⁻ᵀ M_mj T⁻¹."""
    data = mujoco.MjData(sim.model)
    data.qpos[:], _ = sim.to_mujoco(q, np.zeros(sim.robot.nv))
    mujoco.mj_forward(sim.model, data)
    full = np.zeros((sim.model.nv, sim.model.nv))
    mujoco.mj_fullM(sim.model, data, full)
    # T⁻¹ maps v_pin to v_mj: the columns of the identity sent through to_mujoco.
    t_inv = np.column_stack([sim.to_mujoco(q, e)[1] for e in np.eye(sim.robot.nv)])
    return t_inv.T @ full @ t_inv
