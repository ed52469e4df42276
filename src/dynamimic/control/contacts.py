"""Rigid planar contacts with the vertex model (paper §II-B, eq. 2-9).

A sole in contact carries one force f_i ∈ R³ (world frame, exerted by the floor on the robot) at each of
its vertices. The vertex forces are the paper's (φc, f⊥) in another basis: the wrench at the sole
origin is φc = G f with G = [I … I; [r_1]× … [r_np]×] (eq. 3, r_i the lever arms in world axes), and
f⊥ = (f_1z, …, f_npz) ≥ 0 is eq. (4). Leaving f_x, f_y free spans exactly the paper's free rows of (6)
(f_cx, f_cy, τ_cz).

The optional friction pyramid |f_x|, |f_y| ≤ μ f_z (beyond the paper) is written with generators:
f_i = Σ_k ρ_ik g_k, g_k = (±μ, 0, 1), (0, ±μ, 1), ρ ≥ 0. The solver's variables are then the ρ, and the
cone is simple bounds. (As rows on f, a vertex with zero force has five active constraints in three
unknowns, a degenerate corner on which the active-set QP reported false infeasibility.)
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..robot.model import ContactSurface
from ._rows import SoleRows

CLEAR_HEIGHT = 0.02       # m: the least height of a sole put flat off the floor at the start (flat_on_floor)
MAX_CORNER_DEPTH = 0.01   # m: how deep a corner of a sole in the air may start under the floor

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class SoleContact:
    """One sole held at its anchor: the placement it had when the contact was made.

    Contact rows, eq. (2) with a stabilisation: J_c q̈ = −J̇_c q̇ − λp e − λv J_c q̇, e the 6D error of the
    sole from its anchor (position, log of the rotation, world axes). λp = 0 gives the paper's exact
    eq. (2); a small λp only removes the drift that the 1 ms integration accumulates.
    """

    def __init__(self, surface: ContactSurface, anchor: pin.SE3, friction: float | None, kp: float = 100.0):
        self.surface = surface
        self.frame_id = surface.frame_id
        self.vertices = surface.vertices
        self._anchor = anchor
        self.anchor_position = tuple(anchor.translation.tolist())   # (x, y, z), read at every step
        self.kp, self.kd = kp, 2.0 * np.sqrt(kp)
        per_vertex = _pyramid(friction) if friction is not None else np.eye(3)
        self.per_vertex = per_vertex.shape[1]
        nv = len(self.vertices)
        # B (3np × n_forces): the solver's force variables -> vertex forces (applied per vertex by SoleRows)
        self.basis = np.kron(np.eye(nv), per_vertex)
        self.sole_rows = SoleRows(self.vertices, per_vertex, anchor.translation, anchor.rotation, self.kp, self.kd)
        # lower bounds of the variables: ρ >= 0, or f_z >= 0 with f_x, f_y free
        self.lower = np.zeros(self.n_forces) if friction is not None else np.tile([-np.inf, -np.inf, 0.0], nv)
        # per vertex: the row giving f_z from the variables
        self.normal_rows = np.kron(np.eye(nv), per_vertex[2])

    @property
    def anchor(self) -> pin.SE3:
        """Where the sole is held; fixed (the compiled rows keep it): a contact made elsewhere is a new one."""
        return self._anchor

    @property
    def n_forces(self) -> int:
        """Number of force variables."""
        return self.per_vertex * len(self.vertices)

    def frame_terms(self, state) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(J_c, J̇_c q̇, p, R) of the sole at the state (tasks.State, its Pinocchio data filled): its Jacobian
        (6 × nv) and classical acceleration drift, world-aligned, and its placement. The contact's rows,
        eq. (2) and (3), are built from them by the compiled `sole_rows` (inverse_dynamics.PhysicalRows)."""
        J, drift = state.frame_jacobian(self.frame_id)
        R, p = state.pose(self.frame_id)
        return J, drift, p, R


def _pyramid(mu: float) -> np.ndarray:
    """Generators (columns) of the linearised friction cone |f_x|, |f_y| <= μ f_z."""
    return np.array([[mu, -mu, 0.0, 0.0], [0.0, 0.0, mu, -mu], [1.0, 1.0, 1.0, 1.0]])


def flat_on_floor(robot, q: np.ndarray, frame_ids: list[int]) -> np.ndarray:
    """q moved so that the given soles lie flat on z = 0, their x, y and yaw unchanged, and the robot's
    other soles that have a corner more than MAX_CORNER_DEPTH under the floor flat at their height, at
    least CLEAR_HEIGHT (a captured foot in the air can be tilted so far: 05_02 starts with one 60° off
    flat and a corner 5 cm under; a toe-off grazing the floor is left as it is).

    First a vertical shift by the given soles' mean height, then, for what is left (a sole tilted, or
    the soles at different heights), damped Gauss-Newton steps on the whole configuration: the least
    motion in the velocity metric, joints kept within their limits."""
    if not frame_ids:
        return q
    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, q)
    q = q.copy()
    q[2] -= np.mean([data.oMf[f].translation[2] for f in frame_ids])
    pin.framesForwardKinematics(model, data, q)
    heights = _flat_heights(robot, data, frame_ids)
    for _ in range(30):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        rows, errors = [], []
        for f, height in heights.items():
            M = data.oMf[f]
            flat = pin.rpy.rpyToMatrix(0.0, 0.0, pin.rpy.matrixToRpy(M.rotation)[2])
            rows.append(pin.getFrameJacobian(model, data, f, LWA)[2:6])   # z and the rotation
            errors.append(np.r_[height - M.translation[2], pin.log3(flat @ M.rotation.T)])
        J, e = np.vstack(rows), np.concatenate(errors)
        if np.abs(e).max() < 1e-10:
            break
        q = pin.integrate(model, q, J.T @ np.linalg.solve(J @ J.T + 1e-10 * np.eye(len(e)), e))
        q[7:] = np.clip(q[7:], robot.q_lower[7:], robot.q_upper[7:])
    return q


def _flat_heights(robot, data, frame_ids: list[int]) -> dict[int, float]:
    """The soles flat_on_floor puts flat, each with its height: the given ones on the floor, those in
    the air with a corner MAX_CORNER_DEPTH under it at their height, at least CLEAR_HEIGHT."""
    heights = {f: 0.0 for f in frame_ids}
    for c in robot.contacts:
        M = data.oMf[c.frame_id]
        if c.frame_id not in heights and min(M.act(vertex)[2] for vertex in c.vertices) < -MAX_CORNER_DEPTH:
            heights[c.frame_id] = max(CLEAR_HEIGHT, M.translation[2])
    return heights
