"""How close the final motion stays to the demonstration: metrics.json's `fidelity`.

The mapped bodies (the robot YAML's mocap map) of the motion against those of the kinematic reference
q*(t) (the retargeting as the stack reads it), at the reference's samples (the motion's nearest step):
the distance in the world frame, and relative to the root (each position in its own base frame, so a
robot that travels less than the human, or leans otherwise, is judged on its pose alone).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..robot.model import RobotModel


def body_errors(robot: RobotModel, motion, reference) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, world errors, root-relative errors): (S,), (S, bodies), (S, bodies) in m, at the reference's
    samples within the motion."""
    model, data = robot.model, robot.model.createData()
    frames = [link.frame_id for link in robot.mocap_map]
    t_ref = reference.t - reference.t[0]
    dt = float(motion.t[1] - motion.t[0])
    samples = np.flatnonzero(t_ref <= motion.t[-1] + 1e-9)
    steps = np.minimum(np.round(t_ref[samples] / dt).astype(int), len(motion.t) - 1)

    def bodies(q):
        pin.framesForwardKinematics(model, data, q)
        base = data.oMi[1]
        world = np.array([data.oMf[f].translation for f in frames])
        return world, (world - base.translation) @ base.rotation

    world = np.empty((len(samples), len(frames)))
    relative = np.empty_like(world)
    for i, (k, s) in enumerate(zip(samples, steps)):
        w_ref, r_ref = bodies(reference.q[k])
        w, r = bodies(motion.q[s])
        world[i] = np.linalg.norm(w - w_ref, axis=1)
        relative[i] = np.linalg.norm(r - r_ref, axis=1)
    return t_ref[samples], world, relative


def fidelity(robot: RobotModel, motion, reference, held_s: float) -> dict:
    """metrics.json's `fidelity`: mean and p95 of the errors over bodies and samples, per body, and the
    share of the motion held back by the reshaping."""
    _, world, relative = body_errors(robot, motion, reference)

    def figures(errors):
        return {"mean_m": round(float(errors.mean()), 5), "p95_m": round(float(np.percentile(errors, 95)), 5),
                "per_body": {link.body: {"mean_m": round(float(errors[:, j].mean()), 5),
                                         "p95_m": round(float(np.percentile(errors[:, j], 95)), 5)}
                             for j, link in enumerate(robot.mocap_map)}}

    duration = float(motion.t[-1] - motion.t[0])
    return {"world": figures(world), "root_relative": figures(relative),
            "held_share": round(min(1.0, held_s / duration), 4) if duration > 0 else 0.0}
