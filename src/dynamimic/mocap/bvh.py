"""BVH reader: any hierarchy, any channel order, degrees, a unit scale, Y-up -> Z-up.

The cgspeed CMU conversions start with a synthetic T-pose at frame 0 (integer angles, root
position copied from frame 1). With ``tpose_frame0="auto"`` (the default) such a frame is detected,
removed from the motion and kept as the calibration posture (`BodyTrajectories.calibration_poses`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError
from .bodies import MAX_FRAME_TIME, MAX_FRAMES, MAX_VALUE, MIN_FRAME_TIME, BodyTrajectories

_ROT = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}
_POS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}

# (x, y, z) in a Y-up capture world -> (z, x, y) in the robot's Z-up world: a proper rotation that
# keeps Y-up +Z-facing skeletons (the cgspeed convention) facing +X.
Y_UP_TO_Z_UP = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

CMU_UNIT_M = 0.056444  # one CMU ASF length unit (1/0.45 inch) in metres


@dataclass
class BvhJoint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    channel_start: int = 0


@dataclass
class BvhFile:
    joints: list[BvhJoint]
    frame_time: float
    values: np.ndarray  # (T, channels) raw numbers as in the file
    path: str


def _fail(path, line_no, problem):
    raise InputError(f"{path}:{line_no}" if line_no else str(path), problem)


def _parse_floats(path, line_no, tokens, expected, what):
    if len(tokens) != expected:
        _fail(path, line_no, f"{what}: expected {expected} numbers, found {len(tokens)}")
    out = []
    for k, tok in enumerate(tokens):
        try:
            val = float(tok)
        except ValueError:
            _fail(path, line_no, f"{what}: value {k + 1} is {tok!r}, expected a number")
        if not (math.isfinite(val) and abs(val) <= MAX_VALUE):
            _fail(path, line_no, f"{what}: value {k + 1} is {tok!r}, expected a finite number of at most "
                  f"{MAX_VALUE:g} in size")
        out.append(val)
    return out


def parse_bvh(path: str | Path) -> BvhFile:
    """Parse the HIERARCHY and MOTION sections; every malformed case names its line."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()   # (a byte-order mark is no first line)
    except OSError as e:
        raise InputError(str(path), f"cannot read: {e.strerror}") from None
    except UnicodeDecodeError:
        raise InputError(str(path), "not a text file (expected a BVH file)") from None
    joints: list[BvhJoint] = []
    stack: list[tuple[int, bool]] = []  # open blocks: (joint index, is an End Site)
    pending: tuple[int, bool] | None = None  # a ROOT/JOINT/End Site waiting for its "{"
    n_channels = 0
    declared: dict[str, int] = {}   # joint name -> its line
    i = 0
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines) or lines[i].strip() != "HIERARCHY":
        _fail(path, i + 1, "expected 'HIERARCHY' as the first line of a BVH file")
    i += 1
    while i < len(lines):
        line_no, tokens = i + 1, lines[i].split()
        i += 1
        if not tokens:
            continue
        key = tokens[0]
        if key in ("ROOT", "JOINT", "End"):
            if key == "ROOT" and joints:
                _fail(path, line_no, "a second ROOT: only one skeleton per file is supported")
            if key != "ROOT" and not stack:
                _fail(path, line_no, f"{key} outside any ROOT block")
            if stack and stack[-1][1]:
                _fail(path, line_no, f"{key} inside an End Site block")
            if key != "End" and len(tokens) < 2:
                _fail(path, line_no, f"{key} without a name")
            parent = stack[-1][0] if stack else -1
            name = f"{joints[parent].name}_End" if key == "End" else " ".join(tokens[1:])
            if name in declared:
                _fail(path, line_no, f"joint {name!r} is declared twice (first at line {declared[name]}); "
                      "joint names must be unique")
            declared[name] = line_no
            joints.append(BvhJoint(name, parent, np.zeros(3)))
            pending = (len(joints) - 1, key == "End")
        elif key == "{":
            if pending is None:
                _fail(path, line_no, "'{' without a ROOT, JOINT or End Site before it")
            stack.append(pending)
            pending = None
        elif key == "}":
            if not stack:
                _fail(path, line_no, "'}' without a matching '{'")
            stack.pop()
        elif key == "OFFSET":
            if not stack:
                _fail(path, line_no, "OFFSET outside a joint block")
            joints[stack[-1][0]].offset = np.array(_parse_floats(path, line_no, tokens[1:], 3, "OFFSET"))
        elif key == "CHANNELS":
            if not stack or stack[-1][1]:
                _fail(path, line_no, "CHANNELS outside a joint block")
            try:
                count = int(tokens[1])
            except (IndexError, ValueError):
                _fail(path, line_no, "CHANNELS: expected a channel count, then the channel names")
            names = tokens[2:]
            if len(names) != count:
                _fail(path, line_no, f"CHANNELS: the count says {count} but {len(names)} names follow")
            for name in names:
                if name not in _ROT and name not in _POS:
                    _fail(path, line_no, f"unknown channel {name!r}; expected one of "
                          f"{', '.join(list(_POS) + list(_ROT))}")
            joint = joints[stack[-1][0]]
            joint.channels = names
            joint.channel_start = n_channels
            n_channels += count
        elif key == "MOTION":
            break
        else:
            _fail(path, line_no, f"unexpected {key!r} in HIERARCHY")
    else:
        _fail(path, len(lines), "no MOTION section (file truncated?)")
    if stack or pending is not None:
        _fail(path, i, "MOTION starts before every block of the HIERARCHY is closed")
    if not joints:
        _fail(path, i, "HIERARCHY has no ROOT")
    frames, frame_time, i = _parse_motion_header(path, lines, i)
    values = np.empty((frames, n_channels))
    row = 0
    while row < frames:
        if i >= len(lines):
            _fail(path, len(lines), f"MOTION truncated: the header says {frames} frames, found {row}")
        tokens = lines[i].split()
        i += 1
        if not tokens:
            continue
        values[row] = _parse_floats(path, i, tokens, n_channels, f"frame {row}")
        row += 1
    if any(line.strip() for line in lines[i:]):
        extra = next(k for k in range(i, len(lines)) if lines[k].strip())
        _fail(path, extra + 1, f"more frame lines than the {frames} that the header announces")
    return BvhFile(joints, frame_time, values, str(path))


def _parse_motion_header(path, lines, i):
    def header(label):
        nonlocal i
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            _fail(path, len(lines), f"MOTION truncated: expected '{label}'")
        text = lines[i].strip()
        i += 1
        if not text.startswith(label):
            _fail(path, i, f"expected '{label} <number>', found {text[:40]!r}")
        return text[len(label):].strip(), i

    raw, line_no = header("Frames:")
    try:
        frames = int(raw)
    except ValueError:
        _fail(path, line_no, f"Frames: {raw!r} is not a whole number")
    if not 2 <= frames <= MAX_FRAMES:
        _fail(path, line_no, f"Frames: {frames}, expected 2 to {MAX_FRAMES}")
    if frames > len(lines) - i:   # (before any array of that size is made)
        _fail(path, line_no, f"Frames: {frames}, but only {len(lines) - i} lines follow (file truncated?)")
    raw, line_no = header("Frame Time:")
    try:
        frame_time = float(raw)
    except ValueError:
        _fail(path, line_no, f"Frame Time: {raw!r} is not a number")
    if not (MIN_FRAME_TIME <= frame_time <= MAX_FRAME_TIME):   # (False for NaN)
        _fail(path, line_no, f"Frame Time: {raw}, expected {MIN_FRAME_TIME:g} to {MAX_FRAME_TIME:g} s "
              f"(a capture at {1 / MAX_FRAME_TIME:g} to {1 / MIN_FRAME_TIME:g} Hz)")
    return frames, frame_time, i


def bvh_forward_kinematics(bvh: BvhFile, scale: float) -> np.ndarray:
    """(T, J, 4, 4) world poses of every joint and End Site, in the file's axes, lengths x scale."""
    T, J = bvh.values.shape[0], len(bvh.joints)
    poses = np.zeros((T, J, 4, 4))
    poses[:, :, 3, 3] = 1.0
    for j, joint in enumerate(bvh.joints):
        local_R = np.broadcast_to(np.eye(3), (T, 3, 3))
        local_p = np.broadcast_to(joint.offset * scale, (T, 3)).copy()
        rot_axes = "".join(_ROT[c] for c in joint.channels if c in _ROT)
        if rot_axes:
            cols = [joint.channel_start + k for k, c in enumerate(joint.channels) if c in _ROT]
            # Uppercase axes = intrinsic rotations applied in channel order: R = R_c1 R_c2 R_c3.
            local_R = Rotation.from_euler(rot_axes, bvh.values[:, cols], degrees=True).as_matrix()
        for k, c in enumerate(joint.channels):
            if c in _POS:
                local_p[:, _POS[c]] += bvh.values[:, joint.channel_start + k] * scale
        if joint.parent < 0:
            poses[:, j, :3, :3] = local_R
            poses[:, j, :3, 3] = local_p
        else:
            parent = poses[:, joint.parent]
            poses[:, j, :3, :3] = parent[:, :3, :3] @ local_R
            poses[:, j, :3, 3] = parent[:, :3, 3] + np.einsum("tij,tj->ti", parent[:, :3, :3], local_p)
    return poses


def detect_tpose_frame0(bvh: BvhFile) -> bool:
    """True when frame 0 looks like the cgspeed synthetic T-pose: integer angles, root copied from frame 1."""
    if bvh.values.shape[0] < 3:
        return False
    root = bvh.joints[0]
    pos_cols = [root.channel_start + k for k, c in enumerate(root.channels) if c in _POS]
    rot_cols = [j.channel_start + k for j in bvh.joints for k, c in enumerate(j.channels) if c in _ROT]
    f0, f1 = bvh.values[0], bvh.values[1]
    integer_angles = np.allclose(f0[rot_cols], np.round(f0[rot_cols]), atol=1e-6)
    root_copied = np.allclose(f0[pos_cols], f1[pos_cols], atol=1e-9)
    return bool(integer_angles and root_copied)


def guess_scale(bvh: BvhFile) -> float:
    """Metres per file unit: CMU units for cgspeed CMU skeletons, else judged from the leg length."""
    names = {j.name for j in bvh.joints}
    if {"LHipJoint", "RHipJoint", "LowerBack"} <= names:
        return CMU_UNIT_M
    # Leg length (root to lowest point of the rest pose) of an adult is 0.7-1.1 m.
    rest = bvh_forward_kinematics(BvhFile(bvh.joints, bvh.frame_time, np.zeros((1, bvh.values.shape[1])), bvh.path), 1.0)
    heights = rest[0, :, :3, 3] @ np.array([0.0, 1.0, 0.0])
    leg = float(heights[0] - heights.min())
    for unit, scale in (("m", 1.0), ("cm", 0.01), ("mm", 0.001), ("inch", 0.0254)):
        if 0.6 <= leg * scale <= 1.2:
            return scale
    raise InputError(bvh.path, f"cannot guess the length unit (rest-pose leg length {leg:g} file units); "
                     "pass the scale in metres per unit explicitly (--bvh-scale)")


def read_bvh(path: str | Path, scale: float | None = None, tpose_frame0: str | bool = "auto",
             up: str = "y") -> BodyTrajectories:
    """Read a BVH file into `BodyTrajectories` (Z-up world, metres).

    Args:
        scale: metres per file unit; None guesses it (CMU units for cgspeed skeletons).
        tpose_frame0: "auto" detects the cgspeed T-pose frame 0, True always treats frame 0 as the
            calibration T-pose, False keeps it as motion.
        up: the file's up axis, "y" (BVH default) or "z".
    """
    bvh = parse_bvh(path)
    if scale is None:
        scale = guess_scale(bvh)
    if not (math.isfinite(scale) and scale > 0):
        raise InputError(str(path), f"scale {scale!r}: expected a positive number of metres per unit")
    poses = bvh_forward_kinematics(bvh, scale)
    if up == "y":
        C = np.eye(4)
        C[:3, :3] = Y_UP_TO_Z_UP
        poses = np.einsum("ij,tbjk->tbik", C, poses)
    elif up != "z":
        raise InputError(str(path), f"up axis {up!r}: expected 'y' or 'z'")
    has_tpose = detect_tpose_frame0(bvh) if tpose_frame0 == "auto" else bool(tpose_frame0)
    if has_tpose and poses.shape[0] < 2:
        raise InputError(str(path), "frame 0 is the calibration T-pose but no motion frame follows it")
    names = [j.name for j in bvh.joints]
    calib = poses[0] if has_tpose else None
    motion = poses[1:] if has_tpose else poses
    return BodyTrajectories(names, motion, 1.0 / bvh.frame_time, str(path), calib, [j.parent for j in bvh.joints])


def write_bvh(path: str | Path, joints: list[BvhJoint], values: np.ndarray, frame_time: float) -> None:
    """Write a BVH file (used by the demo generator and by tests)."""
    children: dict[int, list[int]] = {}
    for j, joint in enumerate(joints):
        children.setdefault(joint.parent, []).append(j)
    out = ["HIERARCHY"]

    def emit(j, depth):
        pad = "  " * depth
        joint = joints[j]
        is_end = not joint.channels and not children.get(j)
        head = "End Site" if is_end else ("ROOT " if joint.parent < 0 else "JOINT ") + joint.name
        out.append(pad + head)
        out.append(pad + "{")
        out.append(pad + "  OFFSET " + " ".join(f"{v:.6f}" for v in joint.offset))
        if not is_end:
            out.append(pad + f"  CHANNELS {len(joint.channels)} " + " ".join(joint.channels))
        for c in children.get(j, []):
            emit(c, depth + 1)
        out.append(pad + "}")

    emit(0, 0)
    out += ["MOTION", f"Frames: {len(values)}", f"Frame Time: {frame_time:.7f}"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in values]
    Path(path).write_text("\n".join(out) + "\n")
