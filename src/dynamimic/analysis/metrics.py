"""Figures of metrics.json, recomputed from the saved arrays of a Motion alone.

The dynamics residual does not reuse the controller's matrices: each vertex force becomes a spatial
force on its sole's parent joint and pinocchio.rnea(q, v, a, f_ext) gives the torques it needs; the
residual is that minus (0, τ).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from ..control.loop import phase_schedules
from ..robot.model import RobotModel


def dynamics_residuals(motion, robot: RobotModel) -> np.ndarray:
    """Per step, max |rnea(q, v, a, f_ext) − (0, τ)| in N·m (N on the free flyer's linear rows).

    Each vertex force, rotated into its sole's parent joint frame, acts at the vertex's (constant)
    position in that frame: f_ext of that joint is (Σ f, Σ p × f) there."""
    model = robot.model
    data = model.createData()
    parents, local_vertices = _vertices_on_parents(motion, robot)
    fext = pin.StdVec_Force()
    for _ in range(model.njoints):
        fext.append(pin.Force.Zero())
    out = np.empty(len(motion.t))
    for k in range(len(motion.t)):
        q = motion.q[k]
        pin.forwardKinematics(model, data, q)
        for parent in parents:
            fext[parent] = pin.Force.Zero()
        for j, parent in enumerate(parents):
            if motion.contact_active[k, j]:
                f = motion.f_vertices[k, j] @ data.oMi[parent].rotation   # world -> joint frame
                p = local_vertices[j]
                moment = (p[:, [1, 2, 0]] * f[:, [2, 0, 1]] - p[:, [2, 0, 1]] * f[:, [1, 2, 0]]).sum(axis=0)
                fext[parent] = fext[parent] + pin.Force(f.sum(axis=0), moment)
        tau = pin.rnea(model, data, q, motion.v[k], motion.a[k], fext)
        out[k] = max(np.abs(tau[:6]).max(), np.abs(tau[6:] - motion.tau[k]).max())
    return out


def vertex_positions(motion, robot: RobotModel) -> np.ndarray:
    """(T, C, np, 3) world positions of the contact vertices."""
    model = robot.model
    data = model.createData()
    parents, local_vertices = _vertices_on_parents(motion, robot)
    out = np.empty(motion.f_vertices.shape)
    for k in range(len(motion.t)):
        pin.forwardKinematics(model, data, motion.q[k])
        for j, parent in enumerate(parents):
            M = data.oMi[parent]
            out[k, j] = local_vertices[j] @ M.rotation.T + M.translation
    return out


def _vertices_on_parents(motion, robot: RobotModel) -> tuple[list[int], list[np.ndarray]]:
    """Per contact, its sole's parent joint and the vertices in that joint's frame (constant: only joint
    placements need computing per step, not every frame's)."""
    frames = [robot.model.frames[robot.frame_id(f)] for f in motion.contact_frames]
    return ([frame.parentJoint for frame in frames],
            [vertices @ frame.placement.rotation.T + frame.placement.translation
             for vertices, frame in zip(motion.contact_vertices, frames)])


def support_margin(point_xy: np.ndarray, vertices_xy: np.ndarray) -> float:
    """Distance from a point to the edge of the convex hull of vertices: positive inside, negative outside."""
    hull = ConvexHull(vertices_xy)
    # hull.equations: n·x + c <= 0 inside, n unit; the margin is the smallest distance to an edge line
    return float(-np.max(hull.equations[:, :2] @ point_xy + hull.equations[:, 2]))


def phase_drift(points: np.ndarray, active: np.ndarray) -> float:
    """Largest distance of a point from where it was when its current active phase began: points
    (T, C, d), active (T, C). The drift of a sole in contact (here: its vertices' centre; in the MuJoCo
    replay: its horizontal slip)."""
    worst = 0.0
    for c in range(points.shape[1]):
        start = None
        for k in range(len(points)):
            if not active[k, c]:
                start = None
                continue
            if start is None:
                start = points[k, c]
            worst = max(worst, float(np.linalg.norm(points[k, c] - start)))
    return worst


def swings_changed(motion, robot: RobotModel, reference) -> list[dict]:
    """The swings of the retargeting's phases that the run took late or not at all, read from the
    motion's contacts (control/steps.py plans some of these changes, the lift-off check makes the
    others): per swing, the sole, the phases' lift-off and landing, and the run's lift-off (None:
    the sole stayed down)."""
    out = []
    for j, schedule in enumerate(phase_schedules(robot, reference)):
        down = motion.contact_active[:, j]
        ends = [w.end for w in schedule.windows]
        starts = [w.start for w in schedule.windows[1:]] + [np.inf]
        for lift, landing in zip(ends, starts):
            swing = (motion.t > lift) & (motion.t < landing)
            if not np.isfinite(lift) or not swing.any():
                continue
            off = motion.t[swing & ~down]
            taken = float(off[0]) if off.size else None
            if taken is None or taken > lift + 2 * (motion.t[1] - motion.t[0]):
                out.append({"frame": schedule.frame, "lift_off_s": float(lift),
                            "landing_s": float(landing) if np.isfinite(landing) else None, "run_lift_off_s": taken})
    return out


def dynamics_metrics(motion, robot: RobotModel, reference=None, step_times: np.ndarray | None = None,
                     dt: float | None = None) -> dict:
    """The `dynamics` object of metrics.json (see the README for each field)."""
    dt = float(motion.t[1] - motion.t[0]) if dt is None else dt
    positions = vertex_positions(motion, robot)
    residuals = dynamics_residuals(motion, robot)
    active = motion.contact_active
    fz = motion.f_vertices[..., 2]
    margins = []
    for k in range(len(motion.t)):
        if active[k].any():
            margins.append(support_margin(motion.zmp[k, :2], positions[k][active[k]].reshape(-1, 3)[:, :2]))
    out = {
        "steps": int(len(motion.t)),
        "dt": dt,
        "max_dynamics_residual": float(residuals.max()),
        "min_normal_force": float(fz[active].min()) if active.any() else None,
        "max_friction_violation_n": float(np.max(np.abs(motion.f_vertices[..., :2]) - robot.friction * fz[..., None],
                                                 where=active[..., None, None], initial=-np.inf)) if active.any() else None,
        "max_contact_drift_m": phase_drift(positions.mean(axis=2), active),
        "min_zmp_margin_m": float(min(margins)) if margins else None,
        "hqp_failures": int(motion.hqp_failures),
        "contact_fraction": {f: float(active[:, j].mean()) for j, f in enumerate(motion.contact_frames)},
        "max_torque_ratio": float(np.abs(motion.tau / np.where(robot.model.effortLimit[6:] > 0,
                                                                 robot.model.effortLimit[6:], np.inf)).max()),
    }
    if reference is not None:
        q_ref = np.array([reference.joints(t)[0] for t in motion.t])
        out["posture_rms_rad"] = float(np.sqrt(np.mean((motion.q[:, 7:] - q_ref) ** 2)))
        out["swings_changed"] = swings_changed(motion, robot, reference)
    if step_times is not None and step_times.size:
        out["step_time_us_median"] = float(np.median(step_times) * 1e6)
        out["step_time_us_p95"] = float(np.percentile(step_times, 95) * 1e6)
        out["realtime_factor"] = float(dt * len(step_times) / step_times.sum())
    return out
