"""The embedded demo: a short "pop dance" on a human skeleton, written as a BVH file.

The project ships no mocap from elsewhere, so it makes its own. The dancer uses the cgspeed CMU
body names, centimetres, Y up, facing +Z, and a T-pose at frame 0 (the calibration posture), like
the CMU conversions. What it does (times in seconds, `duration` = 10 s by default):

* knee bounce at 2.7 Hz (the paper's salient knee frequency) in two windows, 1-4 s and 6-9 s: the hips
  drop by up to 2 cm while both feet stay planted (legs solved analytically);
* a weight shift onto the right foot between 4 and 7 s (hips move 6 cm toward the right foot);
* arm waves: the left arm sways at 0.8 Hz, the right arm goes up and down at 1 Hz (within Talos' joint speed limits);
* a torso twist of ±20° at 0.5 Hz and a small head nod.

Everything is a smooth function of time, so the file is deterministic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .bvh import BvhJoint, write_bvh

BOUNCE_HZ = 2.7
# Peak-to-peak hip drop: 2 cm at 2.7 Hz keeps the vertical COM acceleration near 0.3 g, so the soles
# stay loaded and inside the friction cones (5 cm unloaded them at each down-stroke).
BOUNCE_DEPTH_CM = 2.0
RIGHT_ARM_HZ = 1.0
_POS = ["Xposition", "Yposition", "Zposition"]
_ROT = ["Zrotation", "Yrotation", "Xrotation"]

# (name, parent, offset in cm); rest pose = T-pose (legs vertical, arms horizontal), left = +X.
_SKELETON = [
    ("Hips", None, (0, 0, 0)),
    ("LeftUpLeg", "Hips", (9, -5, 0)), ("LeftLeg", "LeftUpLeg", (0, -43, 0)),
    ("LeftFoot", "LeftLeg", (0, -42, 0)), ("LeftToeBase", "LeftFoot", (0, -5, 13)),
    ("RightUpLeg", "Hips", (-9, -5, 0)), ("RightLeg", "RightUpLeg", (0, -43, 0)),
    ("RightFoot", "RightLeg", (0, -42, 0)), ("RightToeBase", "RightFoot", (0, -5, 13)),
    ("Spine", "Hips", (0, 10, 0)), ("Spine1", "Spine", (0, 15, 0)),
    ("Neck", "Spine1", (0, 15, 0)), ("Head", "Neck", (0, 8, 0)),
    ("LeftShoulder", "Spine1", (3, 12, 0)), ("LeftArm", "LeftShoulder", (14, 0, 0)),
    ("LeftForeArm", "LeftArm", (28, 0, 0)), ("LeftHand", "LeftForeArm", (25, 0, 0)),
    ("RightShoulder", "Spine1", (-3, 12, 0)), ("RightArm", "RightShoulder", (-14, 0, 0)),
    ("RightForeArm", "RightArm", (-28, 0, 0)), ("RightHand", "RightForeArm", (-25, 0, 0)),
]
_END_SITES = {"LeftToeBase": (0, 0, 6), "RightToeBase": (0, 0, 6), "Head": (0, 12, 0),
              "LeftHand": (8, 0, 0), "RightHand": (-8, 0, 0)}
_THIGH, _SHIN = 43.0, 42.0
_STAND_HIPS = 96.0  # hips height (cm): hip joints at 91, ankles at 8 -> knees slightly bent


def _window(t, t0, t1, ramp=0.4):
    """Smooth 0 -> 1 -> 0 envelope on [t0, t1] with cosine ramps."""
    up = np.clip((t - t0) / ramp, 0, 1)
    down = np.clip((t1 - t) / ramp, 0, 1)
    return 0.5 * (1 - np.cos(np.pi * np.minimum(up, down)))


def _skeleton() -> list[BvhJoint]:
    joints: list[BvhJoint] = []
    index = {}
    for name, parent, offset in _SKELETON:
        channels = _POS + _ROT if parent is None else list(_ROT)
        joints.append(BvhJoint(name, -1 if parent is None else index[parent], np.array(offset, float), channels))
        index[name] = len(joints) - 1
        if name in _END_SITES:
            joints.append(BvhJoint(f"{name}_End", index[name], np.array(_END_SITES[name], float), []))
    start = 0
    for j in joints:
        j.channel_start = start
        start += len(j.channels)
    return joints


def _leg_rotations(hip: np.ndarray, ankle: np.ndarray):
    """World rotations of thigh and shin (rest direction -Y) reaching `ankle` from `hip`, knee forward."""
    T = len(hip)
    d = ankle - hip
    dist = np.minimum(np.linalg.norm(d, axis=1), _THIGH + _SHIN - 1e-6)
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    fwd = np.array([0.0, 0.0, 1.0]) - u[:, 2:3] * u
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    alpha = np.arccos(np.clip((_THIGH**2 + dist**2 - _SHIN**2) / (2 * _THIGH * dist), -1, 1))
    thigh = np.cos(alpha)[:, None] * u + np.sin(alpha)[:, None] * fwd
    knee = hip + _THIGH * thigh
    shin = (ankle - knee) / np.linalg.norm(ankle - knee, axis=1, keepdims=True)
    hinge = np.cross(fwd, u)
    hinge /= np.linalg.norm(hinge, axis=1, keepdims=True)

    def frame(direction):
        y = -direction
        return np.stack([hinge, y, np.cross(hinge, y)], axis=2).reshape(T, 3, 3)

    return frame(thigh), frame(shin)


def demo_dance_channels(fs: float = 200.0, duration: float = 10.0):
    """(joints, values) of the demo dance; values[0] is the T-pose calibration frame."""
    joints = _skeleton()
    col = {j.name: j.channel_start for j in joints if j.channels}
    t = np.arange(int(round(duration * fs))) / fs
    T = len(t)
    bounce = _window(t, 1.0, 4.0) + _window(t, 6.0, 9.0)
    shift = _window(t, 4.0, 7.0, ramp=0.6)
    hips = np.zeros((T, 3))
    hips[:, 0] = -6.0 * shift                                     # toward the right foot (-X)
    hips[:, 1] = _STAND_HIPS - BOUNCE_DEPTH_CM * bounce * 0.5 * (1 - np.cos(2 * np.pi * BOUNCE_HZ * t))
    hips[:, 2] = 1.0 * np.sin(2 * np.pi * 0.25 * t)
    values = np.zeros((T, sum(len(j.channels) for j in joints)))
    values[:, col["Hips"]:col["Hips"] + 3] = hips

    def set_rot(name, R):
        values[:, col[name] + 3 * (name == "Hips"):][:, :3] = Rotation.from_matrix(R).as_euler("ZYX", degrees=True)

    R_hips = Rotation.from_euler("Y", 5.0 * np.sin(2 * np.pi * 0.5 * t)[:, None], degrees=True).as_matrix()
    set_rot("Hips", R_hips)
    for side, sx in (("Left", 1.0), ("Right", -1.0)):
        hip = hips + np.einsum("tij,j->ti", R_hips, [9.0 * sx, -5.0, 0.0])
        ankle = np.tile([10.0 * sx, 8.0, 0.0], (T, 1))
        R_thigh, R_shin = _leg_rotations(hip, ankle)
        set_rot(f"{side}UpLeg", np.einsum("tji,tjk->tik", R_hips, R_thigh))
        set_rot(f"{side}Leg", np.einsum("tji,tjk->tik", R_thigh, R_shin))
        set_rot(f"{side}Foot", np.transpose(R_shin, (0, 2, 1)))  # feet flat, facing +Z
    twist = Rotation.from_euler("Y", 20.0 * np.sin(2 * np.pi * 0.5 * t)[:, None], degrees=True)
    set_rot("Spine1", (Rotation.from_matrix(R_hips).inv() * twist).as_matrix())
    set_rot("Head", Rotation.from_euler("X", 8.0 * np.sin(2 * np.pi * 1.0 * t)[:, None], degrees=True).as_matrix())
    # Arms: Z rotation lowers (left, negative) or lowers (right, positive) the arm from horizontal.
    left = -55.0 + 25.0 * np.sin(2 * np.pi * 0.8 * t)
    right = 55.0 - 30.0 * np.clip(np.sin(2 * np.pi * RIGHT_ARM_HZ * t), -1, 1) * _window(t, 2.0, 8.5)
    set_rot("LeftArm", Rotation.from_euler("ZY", np.c_[left, -10.0 + 0 * t], degrees=True).as_matrix())
    set_rot("RightArm", Rotation.from_euler("ZY", np.c_[right, 10.0 + 0 * t], degrees=True).as_matrix())
    set_rot("LeftForeArm", Rotation.from_euler("Y", (-30.0 - 15.0 * np.sin(2 * np.pi * 0.8 * t))[:, None], degrees=True).as_matrix())
    set_rot("RightForeArm", Rotation.from_euler("Y", np.full((T, 1), 30.0), degrees=True).as_matrix())
    tpose = np.zeros((1, values.shape[1]))
    tpose[0, :3] = values[0, :3]  # like cgspeed: the T-pose copies the root position of frame 1
    return joints, np.vstack([tpose, values])


def write_demo_dance(path: str | Path, fs: float = 200.0, duration: float = 10.0) -> Path:
    """Write the demo dance BVH (centimetres, like many BVH exporters) and return its path."""
    joints, values = demo_dance_channels(fs, duration)
    write_bvh(path, joints, values, 1.0 / fs)
    return Path(path)
