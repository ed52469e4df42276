"""Tasks of the stack (paper §IV): each one turns the current state into rows J q̈ = r̈.

Every task has `rows(t, state) -> (J, rhs)`, J of shape (m, nv) acting on q̈, and a PD law
ë* = ẍ* + λv (ẋ* − ẋ) + λp (x* − x) with λv = 2√λp (critically damped, §III-B). Tasks know nothing of
contacts, levels or solvers: the stack ranks them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pinocchio as pin

from ._rows import ComPD, OperationalRows, PosturePD

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

# A trajectory: t -> (value, first derivative, second derivative), arrays of the task's size. The helpers
# below also take a 1-D array of instants, and give the three for each (a leading axis of instants):
# ReferenceTrajectory.tabulated evaluates an edit's target that way, many instants at once.
Trajectory = Callable[[float], tuple]


class DataViews:
    """numpy views of one Pinocchio Data's arrays, made once. eigenpy exposes Data's matrices by reference,
    so the views follow every update in place; reading them through the Data instead (data.M,
    data.com[0], data.oMf[i].rotation, ...) is a boost.python call each, ~1.5 µs in the loop, and a step
    made ~15 such reads. The views are read-only: they are Pinocchio's memory."""

    def __init__(self, data: pin.Data):
        self._data = data
        self.M, self.nle, self.Jcom = data.M, data.nle, data.Jcom
        self.com, self.vcom, self.acom = data.com[0], data.vcom[0], data.acom[0]
        for view in (self.M, self.nle, self.Jcom, self.com, self.vcom, self.acom):
            view.setflags(write=False)
        self._frames: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def frame(self, frame_id: int) -> tuple[np.ndarray, np.ndarray]:
        """(R, p): views of the frame's placement in data.oMf."""
        views = self._frames.get(frame_id)
        if views is None:
            M = self._data.oMf[frame_id]
            views = self._frames[frame_id] = (M.rotation, M.translation)
            for view in views:
                view.setflags(write=False)
        return views


@dataclass
class State:
    """The robot state at one step, with the Pinocchio data already filled by `InverseDynamics.update`
    (`views`: DataViews of that data, made here where not given)."""

    t: float
    q: np.ndarray
    v: np.ndarray
    model: pin.Model
    data: pin.Data
    views: DataViews | None = field(default=None, repr=False)
    _jacobians: dict = field(default_factory=dict, repr=False)    # see frame_jacobian
    _placements: dict = field(default_factory=dict, repr=False)   # see placement

    def __post_init__(self):
        if self.views is None:
            self.views = DataViews(self.data)

    def pose(self, frame_id: int) -> tuple[np.ndarray, np.ndarray]:
        """(R, p): the frame's placement (DataViews.frame: the contacts' rows, the balance target, the
        operational tasks, the contact gates and the loop's checks all read the soles')."""
        return self.views.frame(frame_id)

    def frame_jacobian(self, frame_id: int) -> tuple[np.ndarray, np.ndarray]:
        """(J, J̇ q̇): the frame's Jacobian (6 × nv) and classical acceleration drift, world-aligned, from
        Pinocchio once a step (a swinging sole's position and orientation tasks both need them)."""
        terms = self._jacobians.get(frame_id)
        if terms is None:
            model, data = self.model, self.data
            terms = self._jacobians[frame_id] = (pin.getFrameJacobian(model, data, frame_id, LWA),
                                                 pin.getFrameClassicalAcceleration(model, data, frame_id, LWA).vector)
        return terms

    def placement(self, frame_id: int) -> list[float]:
        """The frame's placement (pose) as 12 floats, R's rows then p."""
        placement = self._placements.get(frame_id)
        if placement is None:
            R, p = self.pose(frame_id)
            (r0, r1, r2), position = R.tolist(), p.tolist()
            placement = self._placements[frame_id] = r0 + r1 + r2 + position
        return placement


def derivative_gain(kp: float) -> float:
    return 2.0 * np.sqrt(kp)


def contiguous_index(indices) -> slice | np.ndarray:
    """A slice where the indices are consecutive (a joint group's usually are), else the index array:
    slicing takes a view where fancy indexing copies, and the loop indexes every group at every step."""
    indices = np.asarray(indices, dtype=int)
    if indices.size and np.array_equal(indices, np.arange(indices[0], indices[0] + indices.size)):
        return slice(int(indices[0]), int(indices[0]) + indices.size)
    return indices


class PostureTask:
    """Posture task, eq. (16)-(17): joints j..k follow q*(t).

    q̈_jk = λp (q*_jk − q_jk) + λv (q̇*_jk − q̇_jk) [+ q̈*_jk with feed-forward]. J_jk selects the joints'
    columns of v. Units: rad, rad/s, rad/s²; λp in 1/s².
    """

    def __init__(self, name: str, v_indices, target: Trajectory, kp: float, feedforward: bool = False):
        self.name = name
        self.v_indices = np.asarray(v_indices, dtype=int)
        self.target = target
        self.kp, self.kd = kp, derivative_gain(kp)
        self.feedforward = feedforward
        self._J: np.ndarray | None = None
        self._pd: tuple[tuple, PosturePD] | None = None   # ((kp, kd, feedforward), the compiled PD): see _rhs

    def __repr__(self):
        return f"PostureTask({self.name!r}, {len(self.v_indices)} joints, kp={self.kp:g}, feedforward={self.feedforward})"

    def rows(self, t: float, state: State):
        q_ref, v_ref, a_ref = self.target(t)
        nv = len(state.v)
        if self._J is None or self._J.shape[1] != nv:
            self._J = np.zeros((len(self.v_indices), nv))
            self._J[np.arange(len(self.v_indices)), self.v_indices] = 1.0
        return self._J, self._rhs().rhs(q_ref, v_ref, a_ref, state.q, state.v)

    def _rhs(self) -> PosturePD:
        """The PD law compiled (native/rows.cpp, the same numbers as numpy's), for the gains as they are."""
        key = (self.kp, self.kd, self.feedforward)
        if self._pd is None or self._pd[0] != key:
            # (1-dof joints after the free flyer: q index = v index + 1)
            self._pd = (key, PosturePD(self.kp, self.kd, self.v_indices + 1, self.v_indices, self.feedforward))
        return self._pd[1]


class OperationalTask:
    """Operational task, eq. (18)-(19): a frame's position (world) and roll-pitch-yaw, selected by Sx.

    Position rows: J_lin q̈ = p̈* + λv (ṗ* − ṗ) + λp (p* − p) − J̇_lin q̇ (classical acceleration drift).
    Orientation rows use the roll-pitch-yaw rates φ̇ = E(φ)⁻¹ ω (E from Pinocchio): φ̈ = E⁻¹ (ω̇ − Ė φ̇),
    so the rows are E⁻¹ J_ang q̈ = φ̈_des − E⁻¹ (J̇_ang q̇ − Ė φ̇); singular at pitch ±90°.
    `target(t)` gives (x*, ẋ*, ẍ*) as 6-vectors (x, y, z, roll, pitch, yaw); only the selected entries
    are used.
    """

    def __init__(self, name: str, frame_id: int, mask, target: Trajectory, kp: float):
        self.name = name
        self.frame_id = frame_id
        self.mask = np.array(mask, dtype=bool)
        if self.mask.shape != (6,) or not self.mask.any():
            raise ValueError(f"task {name!r}: the selection Sx needs 6 entries, at least one selected")
        self.mask.setflags(write=False)   # (a new selection is a new array: _compiled sees it)
        self.target = target
        self.kp, self.kd = kp, derivative_gain(kp)
        self._rows: tuple | None = None   # ((kp, kd, nv), the selection, its compiled rows): see _compiled

    def __repr__(self):
        return f"OperationalTask({self.name!r}, frame {self.frame_id}, Sx={self.mask.astype(int).tolist()}, kp={self.kp:g})"

    def rows(self, t: float, state: State):
        x_ref, xd_ref, xdd_ref = self.target(t)
        J, drift = state.frame_jacobian(self.frame_id)
        vel = J.dot(state.v)   # (ndarray.dot: on these small arrays, @ costs 1-2 µs more a product)
        R, p = state.pose(self.frame_id)
        rows = self._compiled(state.model.nv)
        rpy_terms = None
        if rows.orientation:
            rpy = pin.rpy.matrixToRpy(R)
            E_inv = pin.rpy.computeRpyJacobianInverse(rpy, LWA)
            rpy_rate = E_inv.dot(vel[3:])
            E_dot = pin.rpy.computeRpyJacobianTimeDerivative(rpy, rpy_rate, LWA)
            rpy_terms = (rpy, rpy_rate, E_inv.dot(J[3:]), E_inv.dot(drift[3:] - E_dot.dot(rpy_rate)))
        return rows.rows(J, vel, drift, p, x_ref, xd_ref, xdd_ref, rpy_terms)

    def _compiled(self, nv: int) -> OperationalRows:
        """The rows' arithmetic compiled (native/rows.cpp), for the gains and selection as they are."""
        key = (self.kp, self.kd, nv)
        if self._rows is None or self._rows[0] != key or self._rows[1] is not self.mask:
            self._rows = (key, self.mask, OperationalRows(self.kp, self.kd, self.mask.tolist(), nv))
        return self._rows[2]


class ComTask:
    """Centre-of-mass task: J_com q̈ = c̈* + λv (ċ* − ċ) + λp (c* − c) − drift, on the selected axes."""

    def __init__(self, name: str, mask, target: Trajectory, kp: float):
        self.name = name
        self.mask = np.asarray(mask, dtype=bool)
        self._axes = contiguous_index(np.flatnonzero(self.mask))
        self._axis_list = np.flatnonzero(self.mask).tolist()
        self.target = target
        self.kp, self.kd = kp, derivative_gain(kp)
        self._pd: tuple[tuple, ComPD] | None = None   # ((kp, kd), the compiled PD): see _rhs
        self._jacobian: tuple = (None, None)   # (DataViews, the axes' rows of its Jcom): see _com_jacobian

    def __repr__(self):
        return f"ComTask({self.name!r}, axes={self.mask.astype(int).tolist()}, kp={self.kp:g})"

    def rows(self, t: float, state: State):
        return self._com_rows(state, self.target(t))

    def _com_rows(self, state: State, target):
        """The rows from the target (c*, ċ*, c̈*), 3 entries each (the task's axes are picked from them)."""
        views = state.views
        return self._com_jacobian(views), self._rhs().rhs(*target, views.com, views.vcom, views.acom)

    def _com_jacobian(self, views: DataViews) -> np.ndarray:
        """The rows of J_com on the task's axes."""
        kept, J = self._jacobian
        if kept is not views:
            J = views.Jcom[self._axes]
            # (a slice of the view is a view too, which follows its Data's updates: kept; fancy indexing copies)
            self._jacobian = (views, J) if isinstance(self._axes, slice) else (None, None)
        return J

    def _rhs(self) -> ComPD:
        """The PD law compiled (native/rows.cpp, operation for operation as the Python floats it replaced:
        two COM tasks run at every step), for the gains as they are."""
        key = (self.kp, self.kd)
        if self._pd is None or self._pd[0] != key:
            self._pd = (key, ComPD(self.kp, self.kd, self._axis_list))
        return self._pd[1]


# ----- trajectories for targets and edits (x_n(t) = x_o(t) + x_m(t), §IV-B) -----

def instants(t):
    """t as the helpers below take it: a float as it is, an array of instants as a column (their
    values then get a leading axis of instants, by broadcasting)."""
    return t if np.ndim(t) == 0 else np.asarray(t, dtype=float)[:, None]


def constant(value) -> Trajectory:
    value = np.asarray(value, dtype=float)
    zero = np.zeros_like(value)

    def trajectory(t):
        if np.ndim(t) == 0:
            return value, zero, zero
        shape = (len(t),) + value.shape
        return np.broadcast_to(value, shape), np.zeros(shape), np.zeros(shape)

    return trajectory


def sinusoid(amplitude, frequency_hz: float, phase_rad: float = 0.0, t0: float = 0.0) -> Trajectory:
    """amplitude · sin(2π f (t − t0) + phase), per component."""
    amplitude = np.asarray(amplitude, dtype=float)
    w = 2.0 * np.pi * frequency_hz

    def trajectory(t):
        s = w * (instants(t) - t0) + phase_rad
        return amplitude * np.sin(s), amplitude * w * np.cos(s), -amplitude * w * w * np.sin(s)

    return trajectory


def min_jerk(u: float, span: float) -> tuple[float, float, float]:
    """s(u) = u³ (10 − 15u + 6u²), rising from 0 to 1 at rest at both ends, and its first two time
    derivatives for u = (t − t0) / span."""
    return (u ** 3 * (10 - 15 * u + 6 * u * u), 30 * u * u * (1 - u) ** 2 / span,
            60 * u * (1 - u) * (1 - 2 * u) / span ** 2)


def keyframes(times, values) -> Trajectory:
    """Minimum-jerk segments between keyframes: the value passes each keyframe at rest (zero velocity
    and acceleration), so an edit switched on or off never makes the reference acceleration jump;
    held before the first and after the last keyframe."""
    times = np.asarray(times, dtype=float)
    values = np.asarray(values, dtype=float)
    if times.ndim != 1 or len(times) < 1 or len(values) != len(times) or np.any(np.diff(times) <= 0):
        raise ValueError("keyframes need increasing times and one value per time")
    last = len(times) - 1

    def trajectory(t):
        at = np.atleast_1d(np.asarray(t, dtype=float))
        k = np.clip(np.searchsorted(times, at, side="right") - 1, 0, last)
        following = np.minimum(k + 1, last)
        moving = (at > times[0]) & (at < times[-1])   # held before the first keyframe and after the last
        span = np.where(moving, times[following] - times[k], 1.0)
        blend, rate, curve = min_jerk(np.where(moving, (at - times[k]) / span, 0.0), span)
        delta = values[following] - values[k]
        held = values[np.where(at <= times[0], 0, last)]
        moving, blend, rate, curve = (a.reshape(a.shape + (1,) * (values.ndim - 1)) for a in (moving, blend, rate, curve))
        out = (np.where(moving, values[k] + delta * blend, held), np.where(moving, delta * rate, 0.0),
               np.where(moving, delta * curve, 0.0))
        return out if np.ndim(t) else tuple(a[0] for a in out)

    return trajectory


def add(*trajectories: Trajectory) -> Trajectory:
    """The sum of trajectories (e.g. x_o(t) + x_m(t))."""
    def trajectory(t):
        parts = [tr(t) for tr in trajectories]
        return tuple(sum(p[i] for p in parts) for i in range(3))

    return trajectory
