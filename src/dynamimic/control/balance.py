"""The balance task: the centre of mass follows the human's, kept inside the support.

A retargeted capture moves its COM with respect to its own feet, and those feet are not exactly where
the robot's are (a dancer's soles pivot and slide while "in contact"; the robot's stay where they
landed). Tracking the reference COM as it is pulls the robot's COM out of its support polygon as soon
as they part (the CMU clips diverged within 1 s that way). So at each step the target c_ref,xy is
projected into the polygon of the robot's soles in contact, shrunk by `margin` (its velocity and
acceleration set to zero when projected); c*_z = c_ref,z shifted by the start's floor shift.

(Following c_ref relative to the feet, c_ref + robot feet − reference feet, was tried: on the demo the
reference feet drift 1 cm during the weight shift, which took the ZMP out of the right foot.)
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from ..robot.model import RobotModel
from .reference import ReferenceTrajectory
from .stack import ContactSchedule
from .tasks import ComTask, State


class BalanceTask(ComTask):
    def __init__(self, name: str, robot: RobotModel, reference: ReferenceTrajectory,
                 schedules: list[ContactSchedule], kp: float, z_shift: float, margin: float = 0.04):
        super().__init__(name, [1, 1, 1], self._target, kp)
        self.robot, self.reference, self.schedules = robot, reference, schedules
        self.surfaces = {c.frame: c for c in robot.contacts}
        self.z_shift, self.margin = z_shift, margin
        self._state: State | None = None
        self._hull: tuple | None = None   # (frames, points, hull): the soles barely move while in contact

    def rows(self, t: float, state: State):
        self._state = state
        return super().rows(t, state)

    def _target(self, t: float):
        c, cd, cdd = (np.array(x, dtype=float) for x in self.reference.com_state(t))
        c[2] += self.z_shift
        frames = [s.frame for s in self.schedules if s.active(t)]
        if not frames or self._state is None:
            return c, cd, cdd
        data = self._state.data
        robot_pts = []
        for frame in frames:
            surface = self.surfaces[frame]
            M = data.oMf[surface.frame_id]
            robot_pts.append(surface.vertices @ M.rotation.T + M.translation)
        points = np.vstack(robot_pts)[:, :2]
        inside = _project_inside(c[:2], self._support(tuple(frames), points), self.margin)
        if inside is not None:
            c[:2] = inside
            cd[:2] = cdd[:2] = 0.0
        return c, cd, cdd


    def _support(self, frames: tuple, points: np.ndarray) -> ConvexHull:
        """The hull of the soles' vertices, recomputed when the contacts change or a vertex has moved
        more than HULL_TOLERANCE from where it was (a contact's drift is a fraction of a millimetre)."""
        if (self._hull is None or self._hull[0] != frames or self._hull[1].shape != points.shape
                or np.abs(self._hull[1] - points).max() > HULL_TOLERANCE):
            self._hull = (frames, points, ConvexHull(points))
        return self._hull[2]


HULL_TOLERANCE = 5e-4  # m


def _project_inside(p: np.ndarray, hull: ConvexHull, margin: float) -> np.ndarray | None:
    """None if p lies at least `margin` inside the hull, else the nearest such point (the hull shrunk
    by the margin, or its centroid if the margin leaves nothing)."""
    points = hull.points
    normals, offsets = hull.equations[:, :2], hull.equations[:, 2] + margin   # n·x + c + margin <= 0 inside
    if np.all(normals @ p + offsets <= 0):
        return None
    centre = points[hull.vertices].mean(axis=0)
    if np.any(normals @ centre + offsets > 0):
        return centre
    # the nearest point of the shrunk polygon: project onto the most violated edge until none is
    # (converges in a step or two for the 4-8 edges of the soles' hull); if not, the point of the
    # segment to the centre where it enters the polygon (bisection)
    q = p.copy()
    for _ in range(8):
        worst = np.argmax(normals @ q + offsets)
        excess = normals[worst] @ q + offsets[worst]
        if excess <= 1e-12:
            break
        q = q - excess * normals[worst]
    if np.any(normals @ q + offsets > 1e-9):
        lo, hi = 0.0, 1.0   # fall back on the segment towards the centre
        for _ in range(40):
            mid = (lo + hi) / 2
            if np.all(normals @ (centre + mid * (p - centre)) + offsets <= 0):
                lo = mid
            else:
                hi = mid
        q = centre + lo * (p - centre)
    return q
