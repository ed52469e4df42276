"""Per-frame kinematic optimisation (paper §V-A, eq. 20-28).

At each frame, q*(t) = argmin_q  Σ_i w_p,i ‖p*_i − p_i(q)‖² + w_o,i θ_i²   s.t.  q_min ≤ q ≤ q_max,
over the whole configuration (free flyer included), θ_i the angle of R_i(q) R*_i⁻¹ (eq. 24-27, computed
as ‖log3‖). It is solved by Gauss-Newton steps on the manifold: each step is a small QP (daqp) with
the joint limits (eq. 21) as exact bounds and the sole vertices kept above the floor, using
Pinocchio's frame Jacobians. Each frame starts from the previous frame's solution.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import daqp
import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..io import read_npz, write_npz
from ..mocap.bodies import BodyTrajectories
from ..progress import progress as progress_over
from ..robot.model import RobotModel
from .calibration import Calibration, calibrate, targets
from .contacts import detect_contacts

_FREE = 1e9  # "unbounded" for daqp's simple bounds on the free-flyer coordinates


@dataclass
class ReferenceMotion:
    """The robot's reference trajectory q*(t) and its contact phases."""

    t: np.ndarray            # (T,) s
    q: np.ndarray            # (T, nq) Pinocchio order, quaternion x y z w
    fs: float
    joint_names: list[str]   # names of q[7:]
    contact: np.ndarray      # (T, C) bool, in the order of the robot's contact surfaces
    contact_frames: list[str]

    def save(self, path) -> None:
        write_npz(Path(path), t=self.t, q=self.q, fs=self.fs, joint_names=np.array(self.joint_names),
                  contact=self.contact, contact_frames=np.array(self.contact_frames))

    @classmethod
    def load(cls, path) -> "ReferenceMotion":
        """Read a reference.npz; a missing file or array, or a non-finite q, is an InputError."""
        keys = ("t", "q", "fs", "joint_names", "contact", "contact_frames")
        t, q, fs, names, contact, frames = read_npz(path, "reference.npz", keys).values()
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
            raise InputError(f"{path}: q", "contains NaN or infinite values")
        return cls(t, q, float(fs), [str(s) for s in names], contact, [str(s) for s in frames])


class FrameIK:
    """Gauss-Newton with bounds for one frame; holds the Pinocchio data and the constant matrices."""

    def __init__(self, robot: RobotModel, calib: Calibration, reg_weight: float = 1e-3,
                 smooth_weight: float = 2e-2, damping: float = 1e-4, tol: float = 1e-4):
        self.model = robot.model
        self.data = robot.model.createData()
        self.links = calib.links
        self.sw_p = np.sqrt([link.w_position for link in self.links])
        self.sw_o = np.sqrt([link.w_orientation for link in self.links])
        self.q_ref = robot.q_reference
        self.tol = tol
        nv = robot.nv
        # Regularisation of the actuated joints: a weak pull toward the reference posture (it fixes the
        # joints that no target sees) and a pull toward the previous frame (it keeps redundant joints,
        # e.g. the two forearm twists, from hopping between equivalent solutions); + Levenberg damping.
        self.reg = np.full(nv, reg_weight)
        self.smooth = np.full(nv, smooth_weight)
        self.reg[:6] = self.smooth[:6] = 0.0
        self.H_extra = np.diag(self.reg + self.smooth + damping)
        self.soles = [(c.frame_id, c.vertices) for c in robot.contacts]
        self.n_floor = sum(len(v) for _, v in self.soles)

    def residual(self, P: np.ndarray, R: np.ndarray):
        """Weighted residual and Jacobian at the current data (after computeJointJacobians)."""
        rows_r, rows_J = [], []
        for k, link in enumerate(self.links):
            M = self.data.oMf[link.frame_id]
            J = pin.getFrameJacobian(self.model, self.data, link.frame_id, pin.LOCAL_WORLD_ALIGNED)
            if self.sw_p[k] > 0:
                rows_r.append(self.sw_p[k] * (P[k] - M.translation))
                rows_J.append(self.sw_p[k] * J[:3])
            if self.sw_o[k] > 0:
                rows_r.append(self.sw_o[k] * pin.log3(R[k] @ M.rotation.T))
                rows_J.append(self.sw_o[k] * J[3:])
        return np.concatenate(rows_r), np.vstack(rows_J)

    def floor_rows(self):
        """Sole vertex heights z_v and their Jacobians: z_v + J_v dq >= 0 keeps them above the floor."""
        A = np.empty((self.n_floor, self.model.nv))
        z = np.empty(self.n_floor)
        row = 0
        for fid, verts in self.soles:
            M = self.data.oMf[fid]
            J = pin.getFrameJacobian(self.model, self.data, fid, pin.LOCAL_WORLD_ALIGNED)
            for r in verts @ M.rotation.T:  # vertex offsets in the world frame
                z[row] = M.translation[2] + r[2]
                A[row] = J[2] + r[1] * J[3] - r[0] * J[4]  # z row of v + ω × r
                row += 1
        return A, z

    def solve(self, q: np.ndarray, P: np.ndarray, R: np.ndarray, max_iter: int = 4):
        """Return (q, iterations) from the warm start q (the previous frame); q stays within the limits."""
        model, data = self.model, self.data
        lo, hi = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
        q_prev = q.copy()
        step = np.inf
        for it in range(max_iter + 1):
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            if step < self.tol or it == max_iter:
                break
            r, J = self.residual(P, R)
            A_floor, z_floor = self.floor_rows()
            H = J.T @ J + self.H_extra
            f = -J.T @ r
            f[6:] += self.reg[6:] * (q[7:] - self.q_ref[7:]) + self.smooth[6:] * (q[7:] - q_prev[7:])
            upper = np.concatenate([np.full(6, _FREE), hi - q[7:], np.full(self.n_floor, _FREE)])
            lower = np.concatenate([np.full(6, -_FREE), lo - q[7:], -z_floor])
            dq, _, exitflag, _ = daqp.solve(H, f, A_floor, upper, lower)
            if exitflag < 1:  # numerical trouble: take the unconstrained damped step, then clip
                dq = np.linalg.solve(H, -f)
            q = pin.integrate(model, q, dq)
            q[7:] = np.clip(q[7:], lo, hi)
            step = float(np.max(np.abs(dq)))
        return q, it


def _initial_configuration(robot: RobotModel, P_root: np.ndarray, R_root: np.ndarray) -> np.ndarray:
    q = robot.q_reference.copy()
    q[:3] = P_root
    q[3:7] = pin.Quaternion(R_root).normalized().coeffs()
    return q


def _foot_contact(bodies_w: BodyTrajectories, foot: str) -> np.ndarray:
    """(T,) bool: the foot is down when its heel (the foot body) or its toes (its descendants in the
    captured skeleton) are low and slow; a foot rolling from heel to toe stays in contact."""
    points = [bodies_w.index(foot)]
    if bodies_w.parents is not None:
        for b, parent in enumerate(bodies_w.parents):
            if parent in points:
                points.append(b)
    flags = detect_contacts(bodies_w.poses[:, points][..., :3, 3], bodies_w.fs)
    return flags.any(axis=1)


def retarget(bodies: BodyTrajectories, robot: RobotModel, progress: bool | None = None,
             max_iter: int = 4) -> tuple[ReferenceMotion, dict]:
    """Retarget a capture to the robot: q*(t), contact phases, and the figures of retarget.json."""
    calib = calibrate(bodies, robot)
    P, R, bodies_w = targets(bodies, calib)
    foot_links = {link.contact: k for k, link in enumerate(calib.links) if link.contact}
    contact_frames = [c.frame for c in robot.contacts]
    contact = np.zeros((bodies.frames, len(contact_frames)), dtype=bool)
    driven = [f for f in contact_frames if f in foot_links]
    if driven:
        flags = np.stack([_foot_contact(bodies_w, calib.links[foot_links[f]].body) for f in driven], axis=1)
        for j, f in enumerate(driven):
            contact[:, contact_frames.index(f)] = flags[:, j]
        # Floor at z = 0: the stance height of the soles' targets (the human ankle sits above the floor).
        stance_z = np.concatenate([P[flags[:, j], foot_links[f], 2] for j, f in enumerate(driven)])
        calib.z_shift = -float(np.median(stance_z)) if stance_z.size else -float(P[:, list(foot_links.values()), 2].min())
        P[..., 2] += calib.z_shift

    ik = FrameIK(robot, calib)
    T = bodies.frames
    q_all = np.empty((T, robot.nq))
    pos_err = np.empty((T, len(calib.links)))
    rot_err = np.empty((T, len(calib.links)))
    iterations = 0
    q = _initial_configuration(robot, P[0, 0], R[0, 0])
    # The first frame has no previous frame: re-solve it from its own result until the pull toward the
    # "previous" frame no longer moves it (otherwise the initial guess leaks into frame 0 and the
    # reference starts with a jump between frames 0 and 1).
    for _ in range(20):
        q_next, it = ik.solve(q, P[0], R[0], max_iter=50)
        iterations += it
        converged = np.max(np.abs(pin.difference(robot.model, q, q_next))) < 1e-6
        q = q_next
        if converged:
            break
    start = time.perf_counter()
    for t in progress_over(range(T), "retarget", "frame", progress, leave=False):
        q, it = ik.solve(q, P[t], R[t], max_iter=max_iter)
        iterations += it
        q_all[t] = q
        for k, link in enumerate(calib.links):
            M = ik.data.oMf[link.frame_id]
            pos_err[t, k] = np.linalg.norm(P[t, k] - M.translation)
            rot_err[t, k] = np.linalg.norm(pin.log3(R[t, k] @ M.rotation.T))
    elapsed = time.perf_counter() - start

    reference = ReferenceMotion(np.arange(T) / bodies.fs, q_all, bodies.fs, robot.actuated_joint_names,
                                contact, contact_frames)
    report = retarget_report(robot, calib, reference, pos_err, rot_err, elapsed, iterations)
    return reference, report


def _stats(x: np.ndarray) -> dict:
    return {"mean": float(np.mean(x)), "p95": float(np.percentile(x, 95)), "max": float(np.max(x))}


def retarget_report(robot, calib, ref: ReferenceMotion, pos_err, rot_err, elapsed, iterations) -> dict:
    w_p = np.array([link.w_position > 0 for link in calib.links])
    w_o = np.array([link.w_orientation > 0 for link in calib.links])
    qa = ref.q[:, 7:]
    lo, hi = robot.q_lower[7:], robot.q_upper[7:]
    steps = np.abs(np.diff(qa, axis=0))
    return {
        "robot": robot.name,
        "frames": int(len(ref.t)),
        "fs": float(ref.fs),
        "compute_fps": float(len(ref.t) / elapsed),
        "mean_iterations": float(iterations / len(ref.t)),
        "calibration": calib.calibration_source,
        "root_scale": calib.root_scale,
        "position_error_m": _stats(pos_err[:, w_p]),
        "rotation_error_deg": _stats(np.degrees(rot_err[:, w_o])),
        "per_body_position_error_p95_m": {link.body: float(np.percentile(pos_err[:, k], 95))
                                           for k, link in enumerate(calib.links) if w_p[k]},
        "joint_limit_violations": int(np.count_nonzero((qa < lo) | (qa > hi))),
        "max_joint_step_rad": float(steps.max()) if len(steps) else 0.0,
        "contact_fraction": {f: float(ref.contact[:, i].mean()) for i, f in enumerate(ref.contact_frames)},
    }
