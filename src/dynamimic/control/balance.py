"""The balance task: the centre of mass goes where the human's weight is, over the robot's soles.

A retargeted capture's COM is not over the robot's soles: the human's feet reach further forward than
the robot's (CMU subject 5 dances hold the reference COM 20 cm in front of both soles), and a dancer's
soles pivot and slide while "in contact" where the robot's stay where they landed. Tracking the
reference COM, even projected into the support polygon, left the COM at the polygon's edge, from where
no ZMP can bring it back, and the CMU clips fell within 2 s.

So the target is the human's weight distribution carried over to the robot's soles: the point of the
segment between the two soles' centres nearest to the reference COM (λ ∈ [0, 1] along it: the share of
the weight on the second sole), moved across the segment as the reference COM is, by ACROSS_LIMIT at
most. Before a sole lifts, the target moves onto the stance sole, to a point `margin` inside it (the
nearest, or near it: `projected` in native/balance.cpp): its share rises smoothly over SHIFT_PREVIEW s
and is complete SHIFT_LEAD s before lift-off, for a COM still between the feet when one lifts is
outside the support, and kp·(distance) asks for more than the ZMP can give. The hull of the soles in
contact keeps it there while the other is off. Over the reference's start blend the x-y target goes
from the start's COM to this point; it is always kept `margin` inside the hull of the soles in contact.
Where the soles in contact change, or a weight shift is called off (the stack kept down a sole whose
lift-off it postponed), the target joins the rule's point over SWITCH_BLEND s (minimum jerk), on top of
the joins still fading: at a landing the rule's point for two soles can lie 20 cm from the stance sole
where the target was (05_12 at 1.61 s: the target jumped 21 cm, the robot swung its upper body to its
joint limits to follow, and fell 1.8 s later). The task has the x-y rows only: the height is a level of
its own below it (`height_target`), so that a height out of reach does not spoil the balance.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from ..hqp import Level, solve
from ..robot.model import RobotModel
from ._rows import BalanceTarget, projected
from .reference import ReferenceTrajectory
from .stack import ContactSchedule
from .tasks import ComTask, State


BALANCE_MARGIN = 0.04  # m: how far inside the soles' hull the COM target is kept
# m: how far the target may lie off the segment between the soles' centres, as the reference COM does
# (the demo dance leans 2-5.5 cm forward, as Talos stands; the 20 cm forward lean of CMU subject 5
# over human feet is not the robot's to copy)
ACROSS_LIMIT = 0.05
SHIFT_PREVIEW = 0.6    # s: the weight moves onto the stance sole over this time before the other lifts
SHIFT_LEAD = 0.1       # s: ... and is there this long before lift-off (the lifting sole's load ramp)
SWITCH_BLEND = 0.3     # s: after the soles in contact or the stance change, the target joins the rule's over this time
MAX_STEP = 0.01        # s: calls of the target this close are consecutive steps of one run
HULL_TOLERANCE = 5e-4  # m: a support's hull is made again where a sole moved this much (an entry of its placement)
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class BalanceTask(ComTask):
    """The balance target (the module's doc). Compiled (native/balance.cpp, BalanceTarget, which keeps its
    memory of the previous steps): it runs at every control step on 2-vectors, where even Python floats
    took ~30 µs of a standing step. The soles' hulls are made here (_hull), when it asks."""

    def __init__(self, name: str, robot: RobotModel, reference: ReferenceTrajectory,
                 schedules: list[ContactSchedule], kp: float, margin: float = BALANCE_MARGIN):
        self._own_target = self._target   # (one bound method, for `rows` to know it by identity)
        super().__init__(name, [1, 1, 0], self._own_target, kp)
        self.robot, self.reference, self.schedules = robot, reference, schedules
        self.margin = margin
        soles = [c.frame for c in robot.contacts]
        unknown = [s.frame for s in schedules if s.frame not in soles]
        if unknown:
            raise ValueError(f"balance task {name!r}: contact schedules for {unknown}, not soles of robot {robot.name}")
        self._state: State | None = None
        self._poses: tuple = (None, [])   # (the DataViews, the soles' (R, p) views there): see _arguments
        self._compiled = BalanceTarget([c.vertices.mean(axis=0).tolist() for c in robot.contacts],
                                       [soles.index(s.frame) for s in schedules], reference.start_blend, ACROSS_LIMIT,
                                       SHIFT_PREVIEW, SHIFT_LEAD, SWITCH_BLEND, MAX_STEP, HULL_TOLERANCE)

    def rows(self, t: float, state: State):
        self._state = state
        if self.target is not self._own_target:   # a target given in its place: the ComTask's way
            return super().rows(t, state)
        views = state.views   # (the target and the COM's PD toward it in one compiled call)
        return self._com_jacobian(views), self._compiled.rows(*self._arguments(t), views.vcom, views.acom, self.kp, self.kd)

    def _target(self, t: float):
        if self._state is None:
            return self.reference.com_state(t)
        return tuple(np.array(x) for x in self._compiled.target(*self._arguments(t)))

    def _arguments(self, t: float) -> tuple:
        """BalanceTarget's arguments at t: the reference COM's (c, ċ, c̈), per schedule the end of its contact
        window at t (None: none), the soles' (R, p), the COM now, and the hulls' callback."""
        c, cd, cdd = self.reference.com_state(t)
        state = self._state
        ends = []
        for schedule in self.schedules:
            window = schedule.window_at(t)
            ends.append(None if window is None else window.end)
        views, poses = self._poses
        if views is not state.views:   # (views follow their Data's updates: made once for it)
            self._poses = state.views, [state.pose(c.frame_id) for c in self.robot.contacts]
            poses = self._poses[1]
        return t, c, cd, cdd, ends, poses, state.views.com, self._hull

    def _hull(self, soles: list[int]) -> tuple[list[tuple[float, float, float]], tuple[float, float]]:
        """The edges and the centre of the hull of these soles' vertices (_hull_edges): BalanceTarget asks
        for a support's hull when a sole has moved more than HULL_TOLERANCE since it last did."""
        contacts = [self.robot.contacts[i] for i in soles]
        placements = [self._state.placement(c.frame_id) for c in contacts]
        points = np.vstack([c.vertices @ np.reshape(M[:9], (3, 3)).T + M[9:] for c, M in zip(contacts, placements)])
        return _hull_edges(ConvexHull(points[:, :2]), self.margin)


def height_target(reference: ReferenceTrajectory, z_shift: float):
    """The COM height of the reference, shifted by the start's floor shift (loop.floor_shift)."""
    def target(t: float):
        c, cd, cdd = reference.com_state(t)
        return [0.0, 0.0, float(c[2]) + z_shift], cd, cdd
    return target


def _hull_edges(hull: ConvexHull, margin: float) -> tuple[list[tuple[float, float, float]], tuple[float, float]]:
    """The hull's edges shrunk by `margin`, (n_x, n_y, c + margin) with n·x + c + margin <= 0 inside, and
    the centre of its vertices."""
    centre = hull.points[hull.vertices].mean(axis=0)
    return [(nx, ny, c + margin) for nx, ny, c in hull.equations.tolist()], (float(centre[0]), float(centre[1]))


def over_the_soles(robot: RobotModel, q: np.ndarray, frame_ids: list[int], margin: float = BALANCE_MARGIN) -> np.ndarray:
    """q moved so that the ground projection of its COM lies `margin` inside the hull of the given
    soles, which stay where they are: the least motion (velocity metric) within the joint limits.

    A retargeted capture can start with the COM 20 cm in front of both soles (CMU 05_09, 05_12: the
    performer leans over feet that the robot's shorter soles do not reach); the loop starts at rest, so
    a start outside the support falls from the first step. Solved by Gauss-Newton steps on the strict
    hierarchy soles ≺ joint limits ≺ COM ≺ least motion. Returns q unchanged when the COM is inside.
    """
    if not frame_ids:
        return q
    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, q)
    anchors = [data.oMf[f].copy() for f in frame_ids]
    soles = [c for c in robot.contacts if c.frame_id in frame_ids]
    hull = ConvexHull(np.vstack([c.vertices @ M.rotation.T + M.translation for c, M in zip(soles, anchors)])[:, :2])
    q = q.copy()
    nv = model.nv
    for _ in range(50):
        com = pin.centerOfMass(model, data, q)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        e_soles = np.concatenate([np.concatenate([data.oMf[f].translation - M.translation,
                                                  pin.log3(data.oMf[f].rotation @ M.rotation.T)])
                                  for f, M in zip(frame_ids, anchors)])
        if projected(com[:2].tolist(), *_hull_edges(hull, margin)) is None and np.abs(e_soles).max() < 1e-8:
            return q
        # aim a hair deeper inside, and move at most 5 cm a step (the rows are linearised)
        target = projected(com[:2].tolist(), *_hull_edges(hull, margin + 1e-3))
        step = np.zeros(2) if target is None else np.array(target) - com[:2]
        step *= min(1.0, 0.05 / max(np.linalg.norm(step), 1e-12))
        J_soles = np.vstack([pin.getFrameJacobian(model, data, f, LWA) for f in frame_ids])
        limits = np.zeros((nv - 6, nv))
        limits[:, 6:] = np.eye(nv - 6)
        levels = [Level.equality(J_soles, -e_soles, "soles"),
                  Level(limits, robot.q_lower[7:] - q[7:], robot.q_upper[7:] - q[7:], "joint limits"),
                  Level.equality(pin.jacobianCenterOfMass(model, data, q)[:2], step, "com"),
                  Level.equality(np.eye(nv), np.zeros(nv), "least motion")]
        q = pin.integrate(model, q, solve(levels, nv).x)
    raise RuntimeError(f"robot {robot.name}: no configuration found with the COM over the soles in contact")
