"""The swing-foot tasks: a sole whose contact is off follows the reference's foot, from where it lifted
to where the reference puts it next to the stance sole, and lands there at rest.

The reference's feet are the human's, in the reference's world. The robot's stance sole stands where
the robot put it, which drifts away from the human's as the clip goes on (a dancer's soles pivot and
slide while "in contact"; the robot's do not). Tracking the reference foot in the world then asks for
the human's steps from where the human stood, and for a jump at lift-off wherever the robot's foot is
not where the human's is (kp = 400 on that gap). So the target is x_ref(φ(t)) + o(t), the offset o going
(minimum jerk, over the swing) from where the robot's foot is at lift-off, o_0 = x_robot − x_ref, to
the landing offset: the stance sole's own offset in x-y (the step relative to the stance sole is the
human's), and z, roll, pitch that put the sole flat on the floor at touch-down. The yaw offset stays
o_0's.

φ warps the swing's time so that the target lands at rest. A captured foot is still moving where its
contact phase begins (after the 8 Hz smoothing, 0.5-0.9 m/s at 05_02's, 05_09's and the walk's
landings), and a rigid contact made at that speed is a slide: the contact rows brake the sole over
~0.1 s, 1-2 cm from where it touched. φ(t) = t0 + T w(u), u = (t − t0)/T over the swing [t0, t0 + T],
w(u) = u + u² − u³: w(0) = 0, w(1) = 1, w'(0) = 1 (the lift-off keeps the reference's speed),
w'(1) = 0 (the target arrives at rest), w' ≥ 0 between (the target never goes back).

Two tasks track the target, the position (loop.SWING_FOOT_PRIORITY, above the COM height) and the
orientation (SWING_ORIENTATION_PRIORITY, below it): the human's foot turns further than Talos' hip
yaw and ankle allow (05_02 at 4.7 s: both hip yaws at their limits, the yaw row asked 115 rad/s²), and
in one level the least-squares compromise gave up the sole's height for that turn.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import pinocchio as pin

from .reference import ReferenceTrajectory
from .stack import ContactSchedule
from .tasks import OperationalTask, State, min_jerk

POSITION, ORIENTATION = (1, 1, 1, 0, 0, 0), (0, 0, 0, 1, 1, 1)


class SwingTrajectory:
    """The target of one sole's swings (see the module's doc), planned at each lift-off from the robot's
    state there."""

    def __init__(self, frame_id: int, schedule: ContactSchedule, reference: ReferenceTrajectory,
                 stance: dict[int, ContactSchedule]):
        self.frame_id, self.schedule, self.reference, self.stance = frame_id, schedule, reference, stance
        self._swing: tuple | None = None   # (start t, planned landing t, o_0, landing offset)
        self._planned = None               # its target (_swing_target), read on the loop's grid from tables
        self._lift_off = np.nan            # the schedule's lift-off that began the planned swing
        self._last: tuple | None = None    # (t, target): the position and orientation tasks ask for the same t

    def update(self, t: float, state: State) -> None:
        """Plan the swing at its first instant. A swing is known by its lift-off, not by its planned span:
        a touch-down that the inverse dynamics delays keeps the plan (the target waits at its landing
        pose, at rest)."""
        lift_off = max((w.end for w in self.schedule.windows if w.end < t), default=-np.inf)
        if self._swing is None or lift_off != self._lift_off:
            self._swing, self._lift_off, self._last = self._plan(t, state), lift_off, None
            # (one instant at a time, a swing's target cost ~50 µs a step: a dozen numpy operations and
            # an off-grid reference pose; tabulated, a chunk of the grid is one vectorised call)
            self._planned = self.reference.tabulated(partial(_swing_target, self.reference, self.frame_id, self._swing))

    def _plan(self, t: float, state: State) -> tuple:
        data = state.data
        x_ref = self.reference.frame_state(self.frame_id, t)[0]
        robot = _pose(data.oMf[self.frame_id], x_ref)
        start = robot - x_ref
        landing = self.schedule.next_landing(t)
        if not np.isfinite(landing):
            return t, np.inf, start, start
        end = start.copy()
        x_land = self.reference.frame_state(self.frame_id, landing)[0]
        end[2:5] = -x_land[2:5]  # z = 0, roll = pitch = 0 at touch-down
        on_floor = [f for f, s in self.stance.items() if s.active(t) and s.active(landing)]
        if on_floor:  # the human's step relative to the stance sole
            f = on_floor[0]
            s_ref = self.reference.frame_state(f, t)[0]
            end[:2] = data.oMf[f].translation[:2] - s_ref[:2]
        return t, landing, start, end

    def __call__(self, t: float):
        if self._last is None or self._last[0] != t:
            self._last = (t, self._planned(t))
        return self._last[1]


def _swing_target(reference: ReferenceTrajectory, frame_id: int, swing: tuple, t):
    """The target of the planned `swing` (SwingTrajectory._plan) at t, or at each of an array of instants
    (rows of (len(t), 6) arrays: the same operations on each, so the same numbers)."""
    times = np.atleast_1d(np.asarray(t, dtype=float))
    t0, t1, start, end = swing
    if not (np.isfinite(t1) and t1 > t0):   # the sole never lands again: the reference as it is
        x, xd, xdd = reference.frame_states(frame_id, times)
        out = (x + start, xd, xdd)
    else:
        span = t1 - t0
        u = np.minimum(np.maximum((times - t0) / span, 0.0), 1.0)
        moving = u < 1.0   # else landed, or a touch-down that waits: the landing pose, at rest
        warp = np.where(moving, u + u * u - u ** 3, 1.0)
        rate = np.where(moving, 1.0 + 2.0 * u - 3.0 * u * u, 0.0)[:, None]
        curve = np.where(moving, (2.0 - 6.0 * u) / span, 0.0)[:, None]
        x, xd, xdd = reference.frame_states(frame_id, t0 + span * warp)
        xd, xdd = xd * rate, xdd * rate * rate + xd * curve
        s, s_rate, s_curve = (a[:, None] for a in min_jerk(u, span))   # the offset from start to end, at rest at both ends
        out = (x + start + s * (end - start), xd + s_rate * (end - start), xdd + s_curve * (end - start))
    return out if np.ndim(t) else tuple(a[0] for a in out)


class SwingTask(OperationalTask):
    """Some axes (`POSITION` or `ORIENTATION`) of a sole tracking its swing trajectory."""

    def __init__(self, name: str, trajectory: SwingTrajectory, axes, kp: float):
        super().__init__(name, trajectory.frame_id, axes, trajectory, kp)
        self.trajectory = trajectory

    def rows(self, t: float, state: State):
        self.trajectory.update(t, state)
        return super().rows(t, state)


def _pose(M: pin.SE3, near: np.ndarray) -> np.ndarray:
    """(x, y, z, roll, pitch, yaw) of a placement, its angles unwrapped next to `near`'s."""
    rpy = pin.rpy.matrixToRpy(M.rotation)
    rpy = near[3:] + (rpy - near[3:] + np.pi) % (2 * np.pi) - np.pi
    return np.concatenate([M.translation, rpy])
