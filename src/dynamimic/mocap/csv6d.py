"""6D rigid-body CSV: what a marker-cluster capture system (the paper's, §V) gives.

Format (one header line, then one row per body per sample, comma-separated):

    time,body,x,y,z,qx,qy,qz,qw
    0.000,Hips,0.01,0.00,0.98,0,0,0,1
    0.000,LeftFoot,...

* time in seconds, uniformly sampled; every body appears exactly once at every time;
* x, y, z in metres in a Z-up world; qx..qw the body's world orientation (unit quaternion, scalar last).
* Rows whose body is prefixed ``calib:`` (e.g. ``calib:Hips``) give the calibration posture (T-pose),
  optional; their time is ignored.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError
from .bodies import MAX_FRAME_TIME, MAX_VALUE, MIN_FRAME_TIME, BodyTrajectories

HEADER = ["time", "body", "x", "y", "z", "qx", "qy", "qz", "qw"]
CALIB_PREFIX = "calib:"


def _pose(values) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = values[:3]
    T[:3, :3] = Rotation.from_quat(np.asarray(values[3:]) / np.linalg.norm(values[3:])).as_matrix()
    return T


def read_csv6d(path: str | Path) -> BodyTrajectories:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(str(path), "not a text file (expected a 6D CSV file)") from None
    except OSError as e:
        raise InputError(str(path), f"cannot read: {e.strerror}") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or [c.strip() for c in rows[0]] != HEADER:
        raise InputError(f"{path}:1", f"expected the header '{','.join(HEADER)}'")
    samples: dict[float, dict[str, np.ndarray]] = {}
    calib: dict[str, np.ndarray] = {}
    last_time = -math.inf
    for line_no, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(HEADER):
            raise InputError(f"{path}:{line_no}", f"expected {len(HEADER)} fields, found {len(row)}")
        numbers = []
        for name, cell in zip(HEADER, row):
            if name == "body":
                continue
            try:
                v = float(cell)
            except ValueError:
                raise InputError(f"{path}:{line_no}", f"field {name!r} is {cell!r}, expected a number") from None
            if not (math.isfinite(v) and abs(v) <= MAX_VALUE):
                raise InputError(f"{path}:{line_no}", f"field {name!r} is {cell!r}, expected a finite number of "
                                 f"at most {MAX_VALUE:g} in size")
            numbers.append(v)
        body = row[1].strip()
        quat = np.array(numbers[4:])
        if abs(np.linalg.norm(quat) - 1.0) > 1e-3:
            raise InputError(f"{path}:{line_no}", f"quaternion norm {np.linalg.norm(quat):.4f}, expected 1")
        if body.startswith(CALIB_PREFIX):
            calib[body[len(CALIB_PREFIX):]] = _pose(numbers[1:])
            continue
        if samples and numbers[0] not in samples and numbers[0] < last_time:
            raise InputError(f"{path}:{line_no}", f"time {numbers[0]} comes after time {last_time}: rows "
                             "in time order expected")
        last_time = max(last_time, numbers[0])
        frame = samples.setdefault(numbers[0], {})
        if body in frame:
            raise InputError(f"{path}:{line_no}", f"body {body!r} appears twice at time {numbers[0]}")
        frame[body] = _pose(numbers[1:])
    if len(samples) < 2:
        raise InputError(str(path), "expected at least two time samples")
    times = np.array(sorted(samples))
    names = sorted(samples[times[0]])
    for t in times:
        if sorted(samples[t]) != names:
            missing = set(names) ^ set(samples[t])
            raise InputError(str(path), f"time {t}: bodies {sorted(missing)} missing or extra; every time "
                             "must list the same bodies")
    dt = np.diff(times)
    if np.any(np.abs(dt - dt.mean()) > 1e-3 * dt.mean() + 1e-9):
        raise InputError(str(path), "time is not uniformly sampled")
    if not MIN_FRAME_TIME <= dt.mean() <= MAX_FRAME_TIME:
        raise InputError(str(path), f"samples {dt.mean():g} s apart, expected {MIN_FRAME_TIME:g} to {MAX_FRAME_TIME:g} s")
    poses = np.array([[samples[t][n] for n in names] for t in times])
    calib_poses = None
    if calib:
        if sorted(calib) != names:
            raise InputError(str(path), f"calibration rows must list the bodies {names}")
        calib_poses = np.array([calib[n] for n in names])
    return BodyTrajectories(names, poses, 1.0 / dt.mean(), str(path), calib_poses)


def write_csv6d(path: str | Path, bodies: BodyTrajectories) -> None:
    """Write `bodies` in the format above (calibration rows first if present)."""
    lines = [",".join(HEADER)]

    def row(t, name, T):
        q = Rotation.from_matrix(T[:3, :3]).as_quat()
        return ",".join([f"{t:.6f}", name] + [f"{v:.9g}" for v in (*T[:3, 3], *q)])

    if bodies.calibration_poses is not None:
        lines += [row(0.0, CALIB_PREFIX + n, T) for n, T in zip(bodies.names, bodies.calibration_poses)]
    for k, t in enumerate(bodies.times):
        lines += [row(t, n, bodies.poses[k, b]) for b, n in enumerate(bodies.names)]
    Path(path).write_text("\n".join(lines) + "\n")
