"""The validation of a motion: the reshaped motion and, for comparison, the kinematic reference alone
(the paper's Fig. 3b: q*(t) played by the joint servos with no dynamics reshaping)."""

from __future__ import annotations

import numpy as np

from ..control.loop import contact_schedules, start_configuration
from ..control.reference import ReferenceTrajectory
from ..control.stack import Stack
from ..robot.model import RobotModel
from .mujoco_model import build_simulation
from .replay import Replay, ServoGains, replay, replay_metrics


def kinematic_targets(motion, reference: ReferenceTrajectory) -> tuple[np.ndarray, np.ndarray]:
    """q*(t), q̇*(t) at the motion's instants (the base columns are the motion's; the servos ignore them)."""
    q, v = motion.q.copy(), motion.v.copy()
    for k, t in enumerate(motion.t):
        q[k, 7:], v[k, 6:], _ = reference.joints(float(t))
    return q, v


def validate(robot: RobotModel, motion, reference: ReferenceTrajectory | None = None,
             gains: ServoGains = ServoGains()) -> tuple[dict, dict[str, Replay]]:
    """{"reshaped": metrics, "kinematic": metrics (if a reference is given)} and the replays themselves.
    Both start from the motion's first state, so they differ only in what the servos are given."""
    sim = build_simulation(robot, float(motion.t[1] - motion.t[0]))
    runs = {"reshaped": (motion.q, motion.v, motion.tau)}
    if reference is not None:
        q_star, v_star = kinematic_targets(motion, reference)
        runs["kinematic"] = (q_star, v_star, None)
    metrics, replays = {}, {}
    for name, (q, v, tau) in runs.items():
        result = replay(sim, motion.t, q, v, tau, gains, q_start=motion.q[0], v_start=motion.v[0])
        replays[name] = result
        metrics[name] = replay_metrics(result, q, motion.contact_active, sim.torque_limit)
    return metrics, replays


def validate_kinematic(robot: RobotModel, reference: ReferenceTrajectory, dt: float = 1e-3,
                       duration: float | None = None, gains: ServoGains = ServoGains()) -> dict:
    """The kinematic reference alone, without any inverse dynamics (for a clip whose dynamic run
    failed, or before running one): from rest in the first reference configuration with the soles in
    contact on the floor, the servos track q*(t); contacts from the retargeting's phases."""
    duration = reference.duration if duration is None else min(duration, reference.duration)
    t = np.arange(int(round(duration / dt)) + 1) * dt
    schedules = contact_schedules(robot, reference)
    q0 = start_configuration(robot, reference, Stack(schedules))
    q, v = np.tile(q0, (len(t), 1)), np.zeros((len(t), robot.nv))
    for k, tk in enumerate(t):
        q[k, 7:], v[k, 6:], _ = reference.joints(float(tk))
    active = np.array([[s.active(float(tk)) for s in schedules] for tk in t])
    sim = build_simulation(robot, dt)
    result = replay(sim, t, q, v, None, gains, q_start=q0, v_start=np.zeros(robot.nv))
    return replay_metrics(result, q, active, sim.torque_limit)
