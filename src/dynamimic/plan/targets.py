"""What the plan follows at each knot: the kinematic reference, started at rest where the robot stands.

The reference q*(t) (the retargeting, low-passed as the 1 kHz stack reads it) is sampled at the knots
on the configuration manifold. Over the first `start_blend` s it goes from the start configuration to
q*(t) (minimum jerk, as control.reference does for the loop): a reference that starts at a non-zero
velocity saturates the torques at the first knots. Its velocities are central differences of those
samples, so that the state reference is consistent with the configurations. The mapped bodies' world
positions and the frames' rotations come from forward kinematics of the samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..control.tasks import min_jerk
from ..robot.model import RobotModel


@dataclass
class KnotTargets:
    t: np.ndarray                    # (N,) s
    q: np.ndarray                    # (N, nq)
    v: np.ndarray                    # (N, nv)
    positions: dict[int, np.ndarray]   # frame id -> (N, 3) world positions
    rotations: dict[int, np.ndarray]   # frame id -> (N, 3, 3)


def knot_targets(robot: RobotModel, reference_q, times: np.ndarray, start_q: np.ndarray, start_blend: float,
                 position_frames: list[int], rotation_frames: list[int], anchors: np.ndarray) -> KnotTargets:
    """`reference_q(t)` gives q*(t) on the manifold; `times` the knots' instants; `anchors` (knots, 3) the
    planar transform (x, y, yaw) that carries the reference onto the robot's footholds at each knot
    (ContactPlan.anchors)."""
    model, data = robot.model, robot.model.createData()
    q = np.array([_anchored(reference_q(t), anchor) for t, anchor in zip(times, anchors)])
    for k, t in enumerate(times):
        if t < start_blend:
            q[k] = pin.interpolate(model, start_q, q[k], float(min_jerk(t / start_blend, start_blend)[0]))
    dt = times[1] - times[0] if len(times) > 1 else 1.0
    v = np.zeros((len(times), model.nv))
    for k in range(len(times)):
        a, b = max(k - 1, 0), min(k + 1, len(times) - 1)
        if b > a:
            v[k] = pin.difference(model, q[a], q[b]) / ((b - a) * dt)
    v[0] = 0.0   # the start is at rest
    positions = {f: np.empty((len(times), 3)) for f in position_frames}
    rotations = {f: np.empty((len(times), 3, 3)) for f in rotation_frames}
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(model, data, qk)
        for f in position_frames:
            positions[f][k] = data.oMf[f].translation
        for f in rotation_frames:
            rotations[f][k] = data.oMf[f].rotation
    return KnotTargets(np.asarray(times), q, v, positions, rotations)


def _anchored(q: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """q with its free flyer carried by the planar transform (x, y, yaw)."""
    T = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, anchor[2]), np.array([anchor[0], anchor[1], 0.0]))
    base = T * pin.XYZQUATToSE3(q[:7])
    q = q.copy()
    q[:7] = pin.SE3ToXYZQUAT(base)
    return q


def manifold_sampler(robot: RobotModel, t: np.ndarray, q: np.ndarray):
    """t -> the configuration interpolated on the manifold between the samples (t, q), held at the ends."""
    model = robot.model
    t = t - t[0]

    def at(time: float) -> np.ndarray:
        if time <= t[0]:
            return q[0].copy()
        if time >= t[-1]:
            return q[-1].copy()
        k = int(np.searchsorted(t, time, side="right")) - 1
        return pin.interpolate(model, q[k], q[k + 1], float((time - t[k]) / (t[k + 1] - t[k])))

    return at
