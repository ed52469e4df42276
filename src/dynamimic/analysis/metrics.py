"""Figures of metrics.json, recomputed from the saved arrays of a Motion alone.

The dynamics residual does not reuse the controller's matrices: each vertex force becomes a spatial
force on its sole's parent joint and pinocchio.rnea(q, v, a, f_ext) gives the torques it needs; the
residual is that minus (0, τ).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..control.loop import phase_schedules
from ..robot.model import RobotModel


def dynamics_residuals(motion, robot: RobotModel, rotations: np.ndarray | None = None) -> np.ndarray:
    """Per step, max |rnea(q, v, a, f_ext) − (0, τ)| in N·m (N on the free flyer's linear rows).

    Each vertex force, rotated into its sole's parent joint frame, acts at the vertex's (constant)
    position in that frame: f_ext of that joint is (Σ f, Σ p × f) there. `rotations`: the parent
    joints' (parent_placements), where already computed."""
    model = robot.model
    data = model.createData()
    parents, local_vertices = _vertices_on_parents(motion, robot)
    if rotations is None:
        rotations = parent_placements(motion, robot)[0]
    # the wrenches of every step at once, world -> joint frame (f @ R: Rᵀ f per vertex), summed per joint
    f = np.einsum("tcvi,tcij->tcvj", motion.f_vertices, rotations) * motion.contact_active[:, :, None, None]
    moments = np.cross(np.asarray(local_vertices)[None], f).sum(axis=2)
    joints = sorted(set(parents))
    wrenches = np.zeros((len(motion.t), len(joints), 6))
    for j, parent in enumerate(parents):
        wrenches[:, joints.index(parent)] += np.concatenate([f[:, j].sum(axis=1), moments[:, j]], axis=1)
    fext = pin.StdVec_Force()
    for _ in range(model.njoints):
        fext.append(pin.Force.Zero())
    tau = np.empty((len(motion.t), model.nv))
    for k in range(len(motion.t)):
        for i, joint in enumerate(joints):
            fext[joint] = pin.Force(wrenches[k, i])
        tau[k] = pin.rnea(model, data, motion.q[k], motion.v[k], motion.a[k], fext)
    return np.maximum(np.abs(tau[:, :6]).max(axis=1), np.abs(tau[:, 6:] - motion.tau).max(axis=1))


def parent_placements(motion, robot: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """(T, C, 3, 3) rotations and (T, C, 3) positions, world, of each contact's sole parent joint: one
    forward kinematics a step (vertex_positions and dynamics_residuals both need them)."""
    model = robot.model
    data = model.createData()
    parents, _ = _vertices_on_parents(motion, robot)
    rotations = np.empty((len(motion.t), len(parents), 3, 3))
    positions = np.empty((len(motion.t), len(parents), 3))
    for k in range(len(motion.t)):
        pin.forwardKinematics(model, data, motion.q[k])
        for j, parent in enumerate(parents):
            M = data.oMi[parent]
            rotations[k, j] = M.rotation
            positions[k, j] = M.translation
    return rotations, positions


def vertex_positions(motion, robot: RobotModel, placements: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(T, C, np, 3) world positions of the contact vertices (`placements`: parent_placements' answer,
    where already computed)."""
    rotations, positions = parent_placements(motion, robot) if placements is None else placements
    _, local_vertices = _vertices_on_parents(motion, robot)
    return np.einsum("tcij,cvj->tcvi", rotations, np.asarray(local_vertices)) + positions[:, :, None]


def _vertices_on_parents(motion, robot: RobotModel) -> tuple[list[int], list[np.ndarray]]:
    """Per contact, its sole's parent joint and the vertices in that joint's frame (constant: only joint
    placements need computing per step, not every frame's)."""
    frames = [robot.model.frames[robot.frame_id(f)] for f in motion.contact_frames]
    return ([frame.parentJoint for frame in frames],
            [vertices @ frame.placement.rotation.T + frame.placement.translation
             for vertices, frame in zip(motion.contact_vertices, frames)])


# m: a vertex this close to the outer side of a line through two others still counts as on its inner
# side (round-off on collinear edges: two soles side by side share their front and back lines)
_ON_LINE = 1e-12


def support_margins(points_xy: np.ndarray, vertices_xy: np.ndarray, valid: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Per instant, the distance from the point to the edge of the convex hull of the vertices, positive
    inside, negative outside (then: to the farthest edge line it is beyond): points (T, 2), vertices
    (T, V, 2), of which those `valid` (T, V) make the support (NaN where fewer than two distinct ones
    do). Every instant at once: a run has one hull a step, and Qhull took ~150 µs for each (1.5 s of a
    10 s motion's metrics).

    The hull's edge lines are the lines through two vertices with every vertex on their inner side
    (left of a → b: counter-clockwise), so the margin is the smallest signed distance from the point to
    such a line, positive on the inner side: Qhull's −max(n·x + c) over its facets, the same lines."""
    T, V = valid.shape
    a_idx, b_idx = np.nonzero(~np.eye(V, dtype=bool))   # every ordered pair of vertices
    out = np.empty(T)
    for s in range(0, T, chunk):
        P, ok, x = vertices_xy[s:s + chunk], valid[s:s + chunk], points_xy[s:s + chunk]
        a, d = P[:, a_idx], P[:, b_idx] - P[:, a_idx]   # (t, E, 2)
        length = np.hypot(d[..., 0], d[..., 1])
        rel = P[:, None] - a[:, :, None]   # (t, E, V, 2): each vertex from a
        side = d[..., None, 0] * rel[..., 1] - d[..., None, 1] * rel[..., 0]   # |d| × distance, left > 0
        edge = (ok[:, a_idx] & ok[:, b_idx] & (length > 0)
                & np.all((side >= -_ON_LINE * length[..., None]) | ~ok[:, None], axis=2))
        to_point = x[:, None] - a
        distance = (d[..., 0] * to_point[..., 1] - d[..., 1] * to_point[..., 0]) / np.where(edge, length, 1.0)
        margin = np.where(edge, distance, np.inf).min(axis=1)
        out[s:s + chunk] = np.where(edge.any(axis=1), margin, np.nan)
    return out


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
    """The `dynamics` object of metrics.json (docs/reference.md describes each field)."""
    dt = float(motion.t[1] - motion.t[0]) if dt is None else dt
    placements = parent_placements(motion, robot)
    positions = vertex_positions(motion, robot, placements)
    residuals = dynamics_residuals(motion, robot, placements[0])
    active = motion.contact_active
    fz = motion.f_vertices[..., 2]
    T, C, nvtx = fz.shape
    margins = support_margins(motion.zmp[:, :2], positions[..., :2].reshape(T, C * nvtx, 2),
                              np.repeat(active, nvtx, axis=1))[active.any(axis=1)]
    out = {
        "steps": int(len(motion.t)),
        "dt": dt,
        "max_dynamics_residual": float(residuals.max()),
        "min_normal_force": float(fz[active].min()) if active.any() else None,
        "max_friction_violation_n": float(np.max(np.abs(motion.f_vertices[..., :2]) - robot.friction * fz[..., None],
                                                 where=active[..., None, None], initial=-np.inf)) if active.any() else None,
        "max_contact_drift_m": phase_drift(positions.mean(axis=2), active),
        "min_zmp_margin_m": float(margins.min()) if margins.size else None,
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
