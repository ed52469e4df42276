"""Calibration (paper §V-B, eq. 29): W_T*_qi(t) = W_T_Wm · Wm_T_mi(t) · mi_T_qi.

* W_T_Wm turns the capture world so that the performer faces +x at the first frame with the hips
  above the origin, and puts the floor at z = 0 (the soles' stance height, set in `retarget`).
* Scaling to the robot's segment lengths: the targets are the points of a robot-sized skeleton that
  the human's rotations drive. Each mapped body i hangs from its mapped parent by the robot's own
  segment vector, measured in the calibration posture and carried in the frame of the human body
  that moves that segment (the body's parent in the captured skeleton, or the mapped parent for
  free rigid bodies):  p*_i(t) = p*_parent(t) + R_d(t) R_d(c)ᵀ v_i,  v_i = robot segment at calibration.
  The root (hips) follows the human hips scaled by the ratio of leg lengths. At the calibration frame
  every target therefore coincides with the robot's calibration posture; the segment lengths are the
  robot's at every frame.
* mi_T_qi, constant per body, is the rotation offset R_mi(c)ᵀ R_qi from the calibration frame, where the
  human shows the robot's calibration posture (a T-pose).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..mocap.bodies import BodyTrajectories
from ..robot.model import MocapLink, RobotModel


def _yaw_rotation(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class Calibration:
    links: list[MocapLink]          # parents before children
    T_world: np.ndarray             # W_T_Wm (4x4)
    root_scale: float               # robot leg length / human leg length
    drivers: list[int]              # body index whose rotation carries each segment (-1 for the root)
    segments: np.ndarray            # (L, 3) robot segment vectors in the driver's calibration frame
    rot_offsets: np.ndarray         # (L, 3, 3) R_mi(c)^T R_qi
    z_shift: float                  # added to every target height so stance soles are at z = 0
    calibration_source: str         # "tpose-frame0" or "first-frame"


def _heading(bodies: BodyTrajectories, frame_poses: np.ndarray, root: str) -> float:
    """Yaw of the performer's forward direction (left hip -> right hip, crossed with up) at one frame."""
    left = next((b for b in ("LeftUpLeg", "LHipJoint") if bodies.has(b)), None)
    right = next((b for b in ("RightUpLeg", "RHipJoint") if bodies.has(b)), None)
    if left and right:
        lateral = frame_poses[bodies.index(left), :3, 3] - frame_poses[bodies.index(right), :3, 3]
        forward = np.cross(lateral, [0.0, 0.0, 1.0])
    else:  # no hips: take the root body's x axis as forward
        forward = frame_poses[bodies.index(root), :3, 0]
    return float(np.arctan2(forward[1], forward[0]))


def _ordered_links(robot: RobotModel, bodies: BodyTrajectories) -> list[MocapLink]:
    missing = [link.body for link in robot.mocap_map if not bodies.has(link.body)]
    if missing:
        raise InputError(bodies.source, f"the mocap has no bodies {missing} that robot {robot.name} maps "
                         f"(bodies present: {', '.join(bodies.names)})")
    links = list(robot.mocap_map)
    if sum(link.parent is None for link in links) != 1:
        raise InputError(robot.source, "mocap_map must have exactly one body without parent")
    ordered, done = [], set()
    while len(ordered) < len(links):
        ready = [l for l in links if l.body not in done and (l.parent is None or l.parent in done)]
        if not ready:
            raise InputError(robot.source, "mocap_map parents form a cycle")
        ordered += ready
        done.update(l.body for l in ready)
    return ordered


def _driver(bodies: BodyTrajectories, link: MocapLink) -> int:
    """The captured body whose rotation moves the segment parent -> link.body."""
    if link.parent is None:
        return -1
    if bodies.parents is not None:
        return bodies.parents[bodies.index(link.body)]
    return bodies.index(link.parent)


def _leg_length(points: np.ndarray, links: list[MocapLink], k: int) -> float:
    order = {link.body: i for i, link in enumerate(links)}
    total = 0.0
    while links[k].parent is not None:
        p = order[links[k].parent]
        total += float(np.linalg.norm(points[k] - points[p]))
        k = p
    return total


def calibrate(bodies: BodyTrajectories, robot: RobotModel) -> Calibration:
    links = _ordered_links(robot, bodies)
    root = links[0]
    yaw = _heading(bodies, bodies.poses[0], root.body)
    T_world = np.eye(4)
    T_world[:3, :3] = _yaw_rotation(-yaw)
    origin = T_world[:3, :3] @ bodies.position(root.body)[0]
    floor = float(np.percentile(bodies.poses[:, :, 2, 3].min(axis=1), 5))
    T_world[:3, 3] = [-origin[0], -origin[1], -floor]
    bodies_w = bodies.transformed(T_world)

    has_tpose = bodies_w.calibration_poses is not None
    cal = bodies_w.calibration_poses if has_tpose else bodies_w.poses[0]
    # The robot in its calibration posture, its base on the human hips, turned to the human's heading.
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_calibration)
    place = pin.SE3(_yaw_rotation(_heading(bodies_w, cal, root.body)), cal[bodies_w.index(root.body), :3, 3])
    place = place * data.oMf[root.frame_id].inverse()
    robot_frames = [place * data.oMf[link.frame_id] for link in links]
    order = {link.body: k for k, link in enumerate(links)}
    drivers = [_driver(bodies_w, link) for link in links]
    segments = np.zeros((len(links), 3))
    rot_offsets = np.zeros((len(links), 3, 3))
    for k, link in enumerate(links):
        rot_offsets[k] = cal[bodies_w.index(link.body), :3, :3].T @ robot_frames[k].rotation
        if link.parent is not None:
            v = robot_frames[k].translation - robot_frames[order[link.parent]].translation
            segments[k] = cal[drivers[k], :3, :3].T @ v
    feet = [k for k, link in enumerate(links) if link.contact]
    human_p = np.array([cal[bodies_w.index(link.body), :3, 3] for link in links])
    robot_p = np.array([f.translation for f in robot_frames])
    if feet:
        root_scale = float(np.mean([_leg_length(robot_p, links, k) / max(_leg_length(human_p, links, k), 1e-3)
                                    for k in feet]))
    else:
        root_scale = 1.0
    return Calibration(links, T_world, root_scale, drivers, segments, rot_offsets, 0.0,
                       "tpose-frame0" if has_tpose else "first-frame")


def despike_rotations(R: np.ndarray, min_jump_deg: float = 10.0) -> np.ndarray:
    """Replace single-frame rotation spikes (T, 3, 3) by the midpoint of their neighbours.

    CMU captures have isolated one-frame jumps of 20-36 degrees (marker swaps): frame t is a spike when
    it is far from both neighbours (more than `min_jump_deg` and 3x the neighbours' distance to each
    other), which a real motion sampled at 100+ Hz does not do.
    """
    if len(R) < 3:
        return R
    rot = Rotation.from_matrix(R)
    prev, here, nxt = rot[:-2], rot[1:-1], rot[2:]
    d_prev = (prev.inv() * here).magnitude()
    d_next = (here.inv() * nxt).magnitude()
    d_skip = (prev.inv() * nxt).magnitude()
    spike = np.minimum(d_prev, d_next) > np.maximum(np.radians(min_jump_deg), 3.0 * d_skip)
    if not spike.any():
        return R
    out = R.copy()
    k = np.flatnonzero(spike)
    half = Rotation.from_rotvec(0.5 * (prev[k].inv() * nxt[k]).as_rotvec())
    out[k + 1] = (prev[k] * half).as_matrix()
    return out


def targets(bodies: BodyTrajectories, calib: Calibration):
    """Target positions (T, L, 3) and rotations (T, L, 3, 3) of eq. (29), and the bodies in W."""
    bodies_w = bodies.transformed(calib.T_world)
    poses = bodies_w.poses.copy()
    for b in {bodies_w.index(link.body) for link in calib.links} | {d for d in calib.drivers if d >= 0}:
        poses[:, b, :3, :3] = despike_rotations(poses[:, b, :3, :3])
    order = {link.body: k for k, link in enumerate(calib.links)}
    P = np.empty((bodies_w.frames, len(calib.links), 3))
    R = np.empty((bodies_w.frames, len(calib.links), 3, 3))
    for k, link in enumerate(calib.links):
        b = bodies_w.index(link.body)
        R[:, k] = poses[:, b, :3, :3] @ calib.rot_offsets[k]
        if link.parent is None:
            P[:, k] = calib.root_scale * poses[:, b, :3, 3]
        else:
            P[:, k] = P[:, order[link.parent]] + poses[:, calib.drivers[k], :3, :3] @ calib.segments[k]
    P[..., 2] += calib.z_shift
    return P, R, bodies_w
