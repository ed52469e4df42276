"""The swing-foot task: a sole whose contact is off follows the reference's foot, from where it lifted
to where the reference puts it next to the stance sole.

The reference's feet are the human's, in the reference's world. The robot's stance sole stands where
the robot put it, which drifts away from the human's as the clip goes on (a dancer's soles pivot and
slide while "in contact"; the robot's do not). Tracking the reference foot in the world then asks for
the human's steps from where the human stood, and for a jump at lift-off wherever the robot's foot is
not where the human's is (kp = 400 on that gap). So the target is x_ref(t) + o(t), the offset o going
(minimum jerk, over the swing) from where the robot's foot is at lift-off, o_0 = x_robot − x_ref, to
the landing offset: the stance sole's own offset in x-y (the step relative to the stance sole is the
human's), and z, roll, pitch that put the sole flat on the floor at touch-down. The yaw offset stays
o_0's.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .reference import ReferenceTrajectory
from .stack import ContactSchedule
from .tasks import OperationalTask, State, min_jerk


class SwingTask(OperationalTask):
    def __init__(self, name: str, frame_id: int, schedule: ContactSchedule, reference: ReferenceTrajectory,
                 stance: dict[int, ContactSchedule], kp: float):
        super().__init__(name, frame_id, [1] * 6, self._target, kp)
        self.schedule, self.reference, self.stance = schedule, reference, stance
        self._swing: tuple | None = None   # (lift-off t, landing t, o_0, landing offset)

    def rows(self, t: float, state: State):
        if self._swing is None or not (self._swing[0] <= t <= self._swing[1]):
            self._swing = self._plan(t, state)
        return super().rows(t, state)

    def _plan(self, t: float, state: State) -> tuple:
        data = state.data
        x_ref = self.reference.frame_state(self.frame_id, t)[0]
        robot = _pose(data.oMf[self.frame_id], x_ref)
        start = robot - x_ref
        landing = next((w.start for w in self.schedule.windows if w.start > t), np.inf)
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

    def _target(self, t: float):
        x, xd, xdd = self.reference.frame_state(self.frame_id, t)
        t0, t1, start, end = self._swing
        if np.isfinite(t1) and t1 > t0:  # from start (t0) to end (t1), at rest at both ends
            s, rate, curve = min_jerk(min((t - t0) / (t1 - t0), 1.0), t1 - t0)
            o, od, odd = start + s * (end - start), rate * (end - start), curve * (end - start)
        else:
            o, od, odd = start, np.zeros(6), np.zeros(6)
        return x + o, xd + od, xdd + odd


def _pose(M: pin.SE3, near: np.ndarray) -> np.ndarray:
    """(x, y, z, roll, pitch, yaw) of a placement, its angles unwrapped next to `near`'s."""
    rpy = pin.rpy.matrixToRpy(M.rotation)
    rpy = near[3:] + (rpy - near[3:] + np.pi) % (2 * np.pi) - np.pi
    return np.concatenate([M.translation, rpy])
