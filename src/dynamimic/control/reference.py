"""The retargeted reference q*(t) made smooth for the 1 kHz loop (paper §IV-A, eq. 17).

The actuated joints are interpolated by C² cubic splines through the reference samples, which gives
q*, q̇* and q̈* at any time. Operational trajectories x_o(t) (eq. 18-19) come from forward kinematics of
the reference samples, splined the same way: position in the world and roll-pitch-yaw (unwrapped).
"""

from __future__ import annotations


import bisect
from dataclasses import replace

import numpy as np
import pinocchio as pin
from scipy.interpolate import CubicSpline
from scipy.signal import butter, filtfilt

from ..retarget.solver import ReferenceMotion
from ..robot.model import RobotModel
from .contacts import flat_on_floor
from .tasks import min_jerk


SMOOTHING_HZ = 8.0   # the retargeting's low-pass for the loop (ReferenceTrajectory)
START_BLEND = 0.5    # s: the loop's targets go from the start configuration to the reference's (ReferenceTrajectory)


class ReferenceTrajectory:
    """q*(t) and its derivatives for the loop. `smoothing_hz` low-passes the samples first (zero-phase
    Butterworth, order 4, on the joints, the base position and the base quaternion, renormalised): retargeted captures jump by up to a few
    tenths of a radian between frames (marker noise, IK branch changes), and a spline through a jump
    asks the posture PD for hundreds of rad/s². None keeps the samples as they are."""

    def __init__(self, reference: ReferenceMotion, robot: RobotModel, smoothing_hz: float | None = SMOOTHING_HZ,
                 start_blend: float = START_BLEND):
        if reference.q.shape[1] != robot.nq:
            raise ValueError(f"reference has {reference.q.shape[1]} coordinates, robot {robot.name} has {robot.nq}")
        self.robot = robot
        self.reference = _smoothed(reference, smoothing_hz)
        reference = self.reference
        self.t = reference.t - reference.t[0]
        self.duration = float(self.t[-1])
        self._joints = Spline(self.t, reference.q[:, 7:])
        self._joint_origin = (lambda: self._joints.value(0.0), lambda q: q[7:])   # (_origin's two ways)
        self._com_origin = (lambda: self._com.value(0.0), lambda q: _com_positions(self.robot, q[None])[0])
        self._frames: dict[int, Spline] = {}
        self._frame_origins: dict[int, tuple] = {}   # see _frame_origin
        self._com: Spline | None = None
        self._memos: dict = {}   # see _state
        self._dt: float | None = None   # the loop's step: see on_grid
        self._tables: dict = {}         # (target, chunk) -> its (x, ẋ, ẍ) at the chunk's instants
        # The loop starts at rest, a capture rarely does: over the first `start_blend` seconds every
        # target goes from its value in the start configuration to the reference,
        # x_b = x_start + s(t) (x(t) − x_start) with a minimum-jerk s, so targets start at rest where the
        # robot is instead of asking the PD to catch a moving reference (or a foot that the start put
        # flat on the floor back to the capture's tilt). `start_from` sets the start (default q*(0)).
        self.start_blend = min(start_blend, self.duration)
        self._start_q: np.ndarray | None = None
        self._start_values: dict = {}

    def start_from(self, q: np.ndarray) -> None:
        """The configuration the loop starts from: the origin of the start blend of every target. World
        targets built on this reference add the start's floor shift (loop.floor_shift), so the origin is
        taken in the reference's own world: the start lowered back by that shift."""
        self._start_q = np.array(q, dtype=float)
        self._start_q[2] -= q[2] - self.configuration(0.0)[2]
        self._start_values = {}
        self._memos, self._tables = {}, {}

    def on_grid(self, dt: float) -> None:
        """The loop's instants are k·dt: a target asked at one of them is then evaluated for GRID_CHUNK of
        them at once (Spline.states) and read from that table. One at a time, in the loop, each target
        cost ~15 µs a step: the solver's work between two steps evicts numpy's code from the caches."""
        self._dt, self._tables = dt, {}

    def _origin(self, key, at_zero, of_start) -> np.ndarray:
        """The start blend's origin of one target: of_start(start configuration), or at_zero() (the
        target's value at t = 0) before start_from; computed once."""
        if key not in self._start_values:
            self._start_values[key] = at_zero() if self._start_q is None else of_start(self._start_q)
        return self._start_values[key]

    def _state(self, key, spline: "Spline", origin: tuple, t: float):
        """(x, ẋ, ẍ) of one target at t (clipped to the clip): its spline blended from its start value
        (`origin`: _origin's two ways to it) over the start blend. Read-only: several tasks of a step ask
        for the same (every posture group for the joints, the balance and the height for the COM, a
        sole's position and orientation for its frame). On the loop's grid (on_grid) from a table; at
        other instants computed, the last few dozen kept."""
        dt = self._dt
        if dt is not None and 0.0 <= t <= self.duration:   # (a tabulated instant of the grid, inline: ~3 µs a step)
            k = round(t / dt)
            if k * dt == t:
                table = self._tables.get((key, k // GRID_CHUNK))
                if table is not None:
                    return table[k % GRID_CHUNK]
        t = self._clip(t)
        at = self._on_the_grid(t)
        if at is not None:
            table = self._tables.get((key, at[0])) or self._tabulate(
                key, at[0], lambda times: self._evaluate(key, spline, origin, times))
            return table[at[1]]
        if (key, t) not in self._memos:
            if len(self._memos) >= 32:
                self._memos.clear()
            value = self.blend(t, self._origin(key, *origin), spline.state(t))
            for a in value:
                a.setflags(write=False)
            self._memos[key, t] = value
        return self._memos[key, t]

    def tabulated(self, trajectory):
        """`trajectory` (t -> (x, ẋ, ẍ)), a target that depends on t alone (an edit's x_o + x_m) and takes an
        array of instants too (tasks.Trajectory), read on the loop's grid from tables of GRID_CHUNK
        instants, each chunk evaluated in one call, elsewhere called as it is. (One instant at a time in
        the loop, where the solver's work between two steps has evicted numpy's code from the caches,
        an edit's target cost 50-60 µs a step.)"""
        key = ("tabulated", trajectory)

        def target(t: float):
            at = self._on_the_grid(t)
            if at is None:
                return trajectory(t)
            chunk, i = at
            return (self._tables.get((key, chunk)) or self._tabulate(key, chunk, trajectory))[i]

        return target

    def _on_the_grid(self, t: float) -> tuple[int, int] | None:
        """(chunk, index in it) of an instant k·dt of the loop's grid (on_grid), else None."""
        if self._dt is None:
            return None
        k = round(t / self._dt)
        return divmod(k, GRID_CHUNK) if k * self._dt == t else None

    def _grid_times(self, chunk: int) -> np.ndarray:
        return (np.arange(GRID_CHUNK) + chunk * GRID_CHUNK) * self._dt

    def _tabulate(self, key, chunk: int, evaluate) -> list[tuple]:
        """One target's (x, ẋ, ẍ) at each instant k·dt of one chunk of the grid, `evaluate(times)` giving them
        as rows of arrays, kept read-only (a step then only picks its tuple); the tables of a few dozen
        targets and chunks kept."""
        x, xd, xdd = evaluate(self._grid_times(chunk))
        for a in (x, xd, xdd):
            a.setflags(write=False)
        if len(self._tables) >= 32:
            self._tables.clear()
        table = self._tables[key, chunk] = list(zip(x, xd, xdd))
        return table

    def _evaluate(self, key, spline: "Spline", origin: tuple, times: np.ndarray):
        """(x, ẋ, ẍ) of one target at each instant of `times` (from 0 on), rows of (len(times), dims) arrays,
        as _state computes them at one."""
        x, xd, xdd = spline.states(np.minimum(times, self.duration))
        blending = np.flatnonzero(times < self.start_blend)
        if blending.size:
            # min_jerk_blend's operations on all these instants at once: the rise's factors per instant as
            # it computes them (Python floats), then each array operation on the rows together (the same
            # numbers; one instant at a time, the first chunk of a target cost ~10 ms)
            x0 = self._origin(key, *origin)
            rises = [min_jerk(float(times[i]) / self.start_blend, self.start_blend) for i in blending.tolist()]
            s, ds, dds = (np.array(factor)[:, None] for factor in zip(*rises))
            dx, v, a = x[blending] - x0, xd[blending], xdd[blending]
            x[blending], xd[blending], xdd[blending] = x0 + s * dx, s * v + ds * dx, s * a + 2 * ds * v + dds * dx
        return x, xd, xdd

    def _clip(self, t: float) -> float:
        return min(max(t, 0.0), self.duration)

    def joints(self, t: float):
        """(q*, q̇*, q̈*) of the actuated joints at time t (held constant outside the clip)."""
        return self._state("joints", self._joints, self._joint_origin, t)

    def joints_of(self, cols: slice | np.ndarray):
        """t -> (q*, q̇*, q̈*) of some of the actuated joints (`cols`: their indices among them, a slice or an
        index array), joints(t)'s entries: a target of its own, with its own tables on the loop's grid
        (a posture task of joints out of order then reads its rows, where cutting them out of joints(t)
        made three copies a step)."""
        spline = _Columns(self._joints, cols)
        key = ("joints", spline)   # (its own: a key hashed at every step, which a tuple of the indices is not cheaply)
        origin = (lambda: self._joints.value(0.0)[cols], lambda q: q[7:][cols])
        return lambda t: self._state(key, spline, origin, t)

    def blend(self, t: float, x0, state):
        """(x, ẋ, ẍ) of a target blended from its start value x0 to `state` over the start blend."""
        return min_jerk_blend(t, self.start_blend, x0, state)

    def configuration(self, t: float) -> np.ndarray:
        """The full reference configuration at t: free flyer from the nearest earlier sample, joints splined."""
        k = int(np.searchsorted(self.t, self._clip(t), side="right")) - 1
        q = self.reference.q[max(k, 0)].copy()
        q[7:] = self._joints.value(self._clip(t))
        return q

    def frame(self, frame_id: int) -> "Spline":
        """x_o(t) of one frame: a spline of (x, y, z, roll, pitch, yaw) over the reference samples."""
        if frame_id not in self._frames:
            self._frames[frame_id] = Spline(self.t, _frame_poses(self.robot, self.reference.q, frame_id))
            self._frame_origins[frame_id] = self._frame_origin(frame_id)
        return self._frames[frame_id]

    def com_state(self, t: float):
        """(c, ċ, c̈) of the reference's centre of mass at t (splined over the samples)."""
        if self._com is None:
            self._com = Spline(self.t, _com_positions(self.robot, self.reference.q))
        return self._state("com", self._com, self._com_origin, t)

    def frame_state(self, frame_id: int, t: float):
        """(x_o, ẋ_o, ẍ_o) at t, 6-vectors (position, roll-pitch-yaw)."""
        return self._state(("frame", frame_id), self.frame(frame_id), self._frame_origins[frame_id], t)

    def frame_states(self, frame_id: int, times: np.ndarray):
        """(x_o, ẋ_o, ẍ_o) at each of the instants `times`, (len(times), 6) arrays: the values frame_state
        gives at each (clipped to the clip, as there)."""
        return self._evaluate(("frame", frame_id), self.frame(frame_id), self._frame_origins[frame_id],
                              np.clip(np.asarray(times, dtype=float), 0.0, self.duration))

    def _frame_origin(self, frame_id: int) -> tuple:
        """_origin's two ways to a frame's start pose, its roll-pitch-yaw unwrapped next to the spline's."""
        s = self.frame(frame_id)

        def pose_at_start(q):
            at_zero = s.value(0.0)
            pose = _frame_poses(self.robot, q[None], frame_id)[0]
            pose[3:] = at_zero[3:] + (pose[3:] - at_zero[3:] + np.pi) % (2 * np.pi) - np.pi
            return pose

        return lambda: s.value(0.0), pose_at_start


GRID_CHUNK = 1000   # instants of the loop's grid evaluated at once (ReferenceTrajectory.on_grid)


def min_jerk_blend(t: float, duration: float, x0, state):
    """x0 + s(t) (x(t) − x0) and its derivatives, s a minimum-jerk rise from 0 to 1 over `duration`."""
    if t >= duration:
        return state
    s, ds, dds = min_jerk(t / duration, duration)
    x, xd, xdd = state
    return x0 + s * (x - x0), s * xd + ds * (x - x0), s * xdd + 2 * ds * xd + dds * (x - x0)


class Spline:
    """A C² cubic spline through samples (scipy's CubicSpline, not-a-knot ends) whose value and first two
    derivatives come from one interval lookup and Horner's rule, at one instant or at many at once
    (`states`: the same operations element by element, so the same numbers)."""

    def __init__(self, t: np.ndarray, values: np.ndarray):
        spline = CubicSpline(t, values, axis=0)
        self._breaks = spline.x
        self.breaks = spline.x.tolist()   # for bisect: np.searchsorted costs ~4 µs a call
        # (segments, 4, dims): c0 (t − t_k)³ + c1 (t − t_k)² + c2 (t − t_k) + c3, a segment's block contiguous
        self.coef = np.ascontiguousarray(np.moveaxis(spline.c, 1, 0))

    def _segment(self, t: float):
        k = min(max(bisect.bisect_right(self.breaks, t) - 1, 0), len(self.coef) - 1)
        return self.coef[k], float(t - self.breaks[k])

    def value(self, t: float) -> np.ndarray:
        c, h = self._segment(t)
        return ((c[0] * h + c[1]) * h + c[2]) * h + c[3]

    def state(self, t: float):
        """(x, ẋ, ẍ) at t."""
        c, h = self._segment(t)
        return _horner(c[0], c[1], c[2], c[3], h)

    def states(self, t: np.ndarray):
        """(x, ẋ, ẍ) at each instant of t, rows of (len(t), dims) arrays."""
        k = np.clip(np.searchsorted(self._breaks, t, side="right") - 1, 0, len(self.coef) - 1)
        c = self.coef[k]
        return _horner(c[:, 0], c[:, 1], c[:, 2], c[:, 3], (t - self._breaks[k])[:, None])


class _Columns:
    """Some columns of a Spline's values, with its `value`, `state` and `states` (the same numbers: each
    column's are its own)."""

    def __init__(self, spline: Spline, cols: slice | np.ndarray):
        self._spline, self._cols = spline, cols

    def value(self, t: float) -> np.ndarray:
        return self._spline.value(t)[self._cols]

    def state(self, t: float):
        return tuple(a[self._cols] for a in self._spline.state(t))

    def states(self, t: np.ndarray):
        return tuple(a[:, self._cols] for a in self._spline.states(t))


def _horner(c0, c1, c2, c3, h):
    return ((c0 * h + c1) * h + c2) * h + c3, (3.0 * c0 * h + 2.0 * c1) * h + c2, 6.0 * c0 * h + 2.0 * c1


def standing_reference(robot: RobotModel, duration: float, fs: float = 100.0) -> ReferenceMotion:
    """The robot's reference posture (soles put flat on z = 0) held for `duration`, both soles in
    contact: the reference for balancing in place, and the start of hand-made references."""
    q = flat_on_floor(robot, robot.q_reference, [c.frame_id for c in robot.contacts])
    t = np.arange(0.0, duration + 1e-9, 1.0 / fs)
    contact = np.ones((len(t), len(robot.contacts)), dtype=bool)
    return ReferenceMotion(t, np.tile(q, (len(t), 1)), fs, robot.actuated_joint_names, contact,
                           [c.frame for c in robot.contacts])


def _smoothed(reference: ReferenceMotion, cutoff_hz: float | None) -> ReferenceMotion:
    if cutoff_hz is None or cutoff_hz >= 0.5 * reference.fs or len(reference.t) < 16:
        return reference
    b, a = butter(4, cutoff_hz / (0.5 * reference.fs))
    q = reference.q.copy()
    quat = q[:, 3:7]
    flip = np.cumprod(np.where(np.sum(quat[1:] * quat[:-1], axis=1) < 0.0, -1.0, 1.0))
    quat[1:] *= flip[:, None]  # one hemisphere, so that the components are smooth
    q = filtfilt(b, a, q, axis=0)
    q[:, 3:7] /= np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    return replace(reference, q=q)


def _com_positions(robot: RobotModel, qs: np.ndarray) -> np.ndarray:
    data = robot.model.createData()
    return np.array([pin.centerOfMass(robot.model, data, q) for q in qs])


def _frame_poses(robot: RobotModel, qs: np.ndarray, frame_id: int) -> np.ndarray:
    data = robot.model.createData()
    out = np.empty((len(qs), 6))
    for k, q in enumerate(qs):
        pin.framesForwardKinematics(robot.model, data, q)
        M = data.oMf[frame_id]
        out[k, :3] = M.translation
        out[k, 3:] = pin.rpy.matrixToRpy(M.rotation)
    out[:, 3:] = np.unwrap(out[:, 3:], axis=0)
    return out
