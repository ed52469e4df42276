"""The balance task: the centre of mass goes where the human's weight is, over the robot's soles.

A retargeted capture's COM is not over the robot's soles: the human's feet reach further forward than
the robot's (CMU subject 5 dances hold the reference COM 20 cm in front of both soles), and a dancer's
soles pivot and slide while "in contact" where the robot's stay where they landed. Tracking the
reference COM, even projected into the support polygon, left the COM at the polygon's edge, from where
no ZMP can bring it back, and the CMU clips fell within 2 s.

So the target is the human's weight distribution carried over to the robot's soles: the point of the
segment between the two soles' centres nearest to the reference COM (λ ∈ [0, 1] along it: the share of
the weight on the second sole), moved across the segment as the reference COM is, by ACROSS_LIMIT at
most. Before a sole lifts, the target moves onto the stance sole, to the nearest point `margin` inside
it (`_weight_shift`), and the hull of the soles in contact keeps it there while the other is off. Over
the reference's start blend the x-y target goes from the start's COM to this point; it is always kept
`margin` inside the hull of the soles in contact. Where the soles in contact change, or a weight shift is
called off (the stack kept down a sole whose lift-off it postponed), the target joins the rule's point
over SWITCH_BLEND s. The task has the x-y rows only: the height is a level of its own
below it (`height_target`), so that a height out of reach does not spoil the balance.
"""

from __future__ import annotations

import math
from operator import sub

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from ..hqp import Level, solve
from ..robot.model import RobotModel
from .reference import ReferenceTrajectory
from .stack import ContactSchedule
from .tasks import ComTask, State, min_jerk


BALANCE_MARGIN = 0.04  # m: how far inside the soles' hull the COM target is kept
# m: how far the target may lie off the segment between the soles' centres, as the reference COM does
# (the demo dance leans 2-5.5 cm forward, as Talos stands; the 20 cm forward lean of CMU subject 5
# over human feet is not the robot's to copy)
ACROSS_LIMIT = 0.05
SHIFT_PREVIEW = 0.6    # s: the weight moves onto the stance sole over this time before the other lifts
SHIFT_LEAD = 0.1       # s: ... and is there this long before lift-off (the lifting sole's load ramp)
SWITCH_BLEND = 0.3     # s: after the soles in contact or the stance change, the target joins the rule's over this time
MAX_STEP = 0.01        # s: calls of the target this close are consecutive steps of one run
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class BalanceTask(ComTask):
    """The balance target (the module's doc) in Python floats: it runs at every control step on 2-vectors,
    where a numpy operation costs a microsecond or more (several, in the loop, where the solver's work
    has evicted numpy's code from the caches) and a float operation a few tens of nanoseconds."""

    def __init__(self, name: str, robot: RobotModel, reference: ReferenceTrajectory,
                 schedules: list[ContactSchedule], kp: float, margin: float = BALANCE_MARGIN):
        super().__init__(name, [1, 1, 0], self._target, kp)
        self.robot, self.reference, self.schedules = robot, reference, schedules
        self.surfaces = {c.frame: c for c in robot.contacts}   # in the robot's order
        # the soles' centroids in their frames: R c + p gives one in the world (_centre)
        self._centroids = {c.frame: c.vertices.mean(axis=0).tolist() for c in robot.contacts}
        self.margin = margin
        self._state: State | None = None
        self._hulls: dict[tuple, tuple] = {}   # soles -> (placements, edges, centre) of their hull: they barely move in contact
        self._start: list[float] | None = None   # the COM's x-y at the first step
        self._last: tuple | None = None        # ((soles in contact, stance), t, x-y target, its rate) at the previous call
        self._switches: list[tuple[float, list[float]]] = []   # (t, offset) of the changes of that support being blended

    def rows(self, t: float, state: State):
        self._state = state
        if self.target != self._target:   # a target given in its place: the ComTask's way
            return super().rows(t, state)
        return self._com_rows(state, [x[:2] for x in self._reference_com(t)])

    def _target(self, t: float):
        return tuple(np.array(x) for x in self._reference_com(t))

    def _reference_com(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """The target (c*, ċ*, c̈*), 3 floats each: the x-y of the rule, the reference's height."""
        c, cd, cdd = (x.tolist() for x in self.reference.com_state(t))
        windows = [(s.frame, s.window_at(t)) for s in self.schedules]   # the contact window at t, or None
        frames = tuple(f for f, window in windows if window is not None)
        if not frames or self._state is None:
            return c, cd, cdd
        if self._start is None:
            self._start = self._state.com()[0][:2]
        shift = self._weight_shift(t, windows, frames)
        point = self._support_point(shift, (c, cd, cdd))
        if t < self.reference.start_blend:
            point = self._start_blend(t, point)
        point = self._from_switch(t, (frames, shift[1]), point)
        inside = self._inside(point[0], frames)
        if inside is not None:   # held where the support allows, at rest
            point = (inside, [0.0, 0.0], [0.0, 0.0])
        self._last = ((frames, shift[1]), t, point[0], point[1])
        (px, py), (vx, vy), (ax, ay) = point
        return [px, py, c[2]], [vx, vy, cd[2]], [ax, ay, cdd[2]]

    def _start_blend(self, t: float, point):
        """The reference's start blend (ReferenceTrajectory.blend) of the x-y point from the start's COM,
        for t within it."""
        duration = self.reference.start_blend
        s, ds, dds = min_jerk(t / duration, duration)
        (x, y), (vx, vy), (ax, ay) = point
        x0, y0 = self._start
        dx, dy = x - x0, y - y0
        return ([x0 + s * dx, y0 + s * dy], [s * vx + ds * dx, s * vy + ds * dy],
                [s * ax + 2 * ds * vx + dds * dx, s * ay + 2 * ds * vy + dds * dy])

    def _from_switch(self, t: float, support: tuple, point):
        """The target made continuous where `support`, the soles in contact and the stance soles of a
        weight shift, changes: at a landing, the rule's point for two soles (between them) can lie 20 cm
        from the stance sole where the target was, and so can it where the stack calls a lift-off off
        after the weight went onto the stance sole (05_12 at 1.61 s: the target jumped 21 cm, the robot
        swung its upper body to its joint limits to follow, and fell 1.8 s later). The gap at each
        change fades out over SWITCH_BLEND s (minimum jerk), on top of those still fading (a weight shift
        that starts soon after a landing leaves the landing's blend as it was); `_reference_com` keeps
        the sum inside the hull of the soles in contact."""
        if self._switches:
            self._switches = [(t0, offset) for t0, offset in self._switches if t - t0 < SWITCH_BLEND]
            point = self._blended(t, point, self._switches)
        if self._last is not None and self._last[0] != support:
            # where the target would be now, had nothing changed (from the last step; after a time with
            # no sole in contact, where the target is not kept, from where it was)
            _, t_last, (px, py), (vx, vy) = self._last
            ahead = t - t_last if t - t_last <= MAX_STEP else 0.0
            (x, y) = point[0]
            self._switches.append((t, [px + vx * ahead - x, py + vy * ahead - y]))
            point = self._blended(t, point, self._switches[-1:])
        return point

    @staticmethod
    def _blended(t: float, point, switches):
        """(p, ṗ, p̈) plus the fading gaps of `switches`."""
        for t0, (ox, oy) in switches:
            s, rate, curve = min_jerk((t - t0) / SWITCH_BLEND, SWITCH_BLEND)
            (x, y), (vx, vy), (ax, ay) = point
            point = ([x + (1.0 - s) * ox, y + (1.0 - s) * oy], [vx - rate * ox, vy - rate * oy],
                     [ax - curve * ox, ay - curve * oy])
        return point

    def _support_point(self, shift: tuple, com: tuple):
        """(p, ṗ, p̈): the target's x-y before the start blend and the hull (see the module's doc), from the
        reference COM's (c, ċ, c̈) `com` and the weight shift `shift` (_weight_shift). The soles stand
        still while in contact, so the point moves only through λ and the weight shift."""
        state = self._state   # (State.placement: each sole's placement read once a step)
        centres = [_centre(state.placement(c.frame_id), self._centroids[f]) for f, c in self.surfaces.items()]
        (cx, cy, _), (vx, vy, _), (wx, wy, _) = com
        if len(centres) == 2:  # the soles' centres, whether in contact or not: no jump at a switch
            (x0, y0), (x1, y1) = centres
            ax, ay = x1 - x0, y1 - y0
            scale = max(ax * ax + ay * ay, 1e-12)
            lam = ((cx - x0) * ax + (cy - y0) * ay) / scale
            rate, curve = ((vx * ax + vy * ay) / scale, (wx * ax + wy * ay) / scale) if 0.0 < lam < 1.0 else (0.0, 0.0)
            along = min(max(lam, 0.0), 1.0)
            p = [x0 + along * ax, y0 + along * ay]
            v, a = [rate * ax, rate * ay], [curve * ax, curve * ay]
            # plus the reference COM's offset across the segment, up to ACROSS_LIMIT
            norm = math.sqrt(scale)
            nx, ny = -ay / norm, ax / norm
            across = (cx - x0) * nx + (cy - y0) * ny
            if abs(across) < ACROSS_LIMIT:
                v_across, a_across = vx * nx + vy * ny, wx * nx + wy * ny
                p = [p[0] + across * nx, p[1] + across * ny]
                v = [v[0] + v_across * nx, v[1] + v_across * ny]
                a = [a[0] + a_across * nx, a[1] + a_across * ny]
            else:
                offset = math.copysign(ACROSS_LIMIT, across)
                p = [p[0] + offset * nx, p[1] + offset * ny]
        else:
            p = [sum(c[0] for c in centres) / len(centres), sum(c[1] for c in centres) / len(centres)]
            v, a = [0.0, 0.0], [0.0, 0.0]
        (share, share_rate, share_curve), stance = shift
        if share > 0.0:  # towards the nearest point `margin` inside the stance soles (taken as still)
            goal = self._inside(p, stance)
            if goal is not None:
                gx, gy = goal[0] - p[0], goal[1] - p[1]
                return ([p[0] + share * gx, p[1] + share * gy],
                        [(1.0 - share) * v[0] + share_rate * gx, (1.0 - share) * v[1] + share_rate * gy],
                        [(1.0 - share) * a[0] - 2.0 * share_rate * v[0] + share_curve * gx,
                         (1.0 - share) * a[1] - 2.0 * share_rate * v[1] + share_curve * gy])
        return p, v, a

    def _weight_shift(self, t: float, windows: list, frames: tuple) -> tuple[tuple, tuple]:
        """Before a sole lifts (the others staying), the share in [0, 1] of the target moved onto the
        stance soles with its two rates, and those soles. The share rises smoothly over SHIFT_PREVIEW s
        and is complete SHIFT_LEAD s before lift-off: a COM still between the feet when one lifts is
        outside the support, and kp·(distance) asks for more than the ZMP can give. (`windows`: per
        sole, its contact window at t or None; `frames`: the soles in contact.)"""
        ends = {f: window.end for f, window in windows if window is not None}
        lifting = [f for f, end in ends.items() if end - t < SHIFT_PREVIEW]
        if len(lifting) != 1 or len(frames) < 2:
            return (0.0, 0.0, 0.0), ()
        span = SHIFT_PREVIEW - SHIFT_LEAD
        u = (t - (ends[lifting[0]] - SHIFT_PREVIEW)) / span
        stance = tuple(f for f in frames if f != lifting[0])
        if u >= 1.0:
            return (1.0, 0.0, 0.0), stance
        u = max(u, 0.0)
        return (u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u) / span, (6.0 - 12.0 * u) / span ** 2), stance

    def _inside(self, p: list[float], frames: tuple) -> list[float] | None:
        """p projected `margin` inside the hull of these soles (None when it already is: the common case)."""
        return _projected(p, *self._support(frames))

    def _support(self, frames: tuple) -> tuple[list[tuple[float, float, float]], tuple[float, float]]:
        """The edges and the centre of the hull of these soles' vertices (_hull_edges), recomputed when a
        sole has moved (an entry of its placement) more than HULL_TOLERANCE from where it was: a
        contact's drift is a fraction of a millimetre."""
        placements = [self._state.placement(self.surfaces[f].frame_id) for f in frames]
        cached = self._hulls.get(frames)
        if cached is None or any(max(map(abs, map(sub, a, b))) > HULL_TOLERANCE for a, b in zip(cached[0], placements)):
            points = np.vstack([self.surfaces[f].vertices @ np.reshape(M[:9], (3, 3)).T + M[9:]
                                for f, M in zip(frames, placements)])
            cached = self._hulls[frames] = (placements, *_hull_edges(ConvexHull(points[:, :2]), self.margin))
        return cached[1:]


HULL_TOLERANCE = 5e-4  # m


def _centre(M: list[float], centroid: list[float]) -> tuple[float, float]:
    """x-y in the world of a sole's centroid (in its frame), M its placement (12 floats: R's rows, p)."""
    cx, cy, cz = centroid
    return M[0] * cx + M[1] * cy + M[2] * cz + M[9], M[3] * cx + M[4] * cy + M[5] * cz + M[10]


def height_target(reference: ReferenceTrajectory, z_shift: float):
    """The COM height of the reference, shifted by the start's floor shift (loop.floor_shift), as lists of
    floats (ComTask.rows then needs no numpy operation: ~1.5 µs each in the loop)."""
    def target(t: float):
        c, cd, cdd = (x.tolist() for x in reference.com_state(t))
        return [0.0, 0.0, c[2] + z_shift], cd, cdd
    return target


def _hull_edges(hull: ConvexHull, margin: float) -> tuple[list[tuple[float, float, float]], tuple[float, float]]:
    """The hull's edges shrunk by `margin`, (n_x, n_y, c + margin) with n·x + c + margin <= 0 inside, and
    the centre of its vertices."""
    centre = hull.points[hull.vertices].mean(axis=0)
    return [(nx, ny, c + margin) for nx, ny, c in hull.equations.tolist()], (float(centre[0]), float(centre[1]))


def _excess(edges, x: float, y: float) -> float:
    """How far (x, y) lies outside the shrunk hull's most violated edge (<= 0 inside)."""
    return max(nx * x + ny * y + c for nx, ny, c in edges)


def _projected(p, edges, centre) -> list[float] | None:
    """None if p lies inside the shrunk hull (_hull_edges), else the nearest point inside it (its centre
    if the margin leaves nothing). In floats: the balance target calls it at every step of a weight shift."""
    x, y = p
    if _excess(edges, x, y) <= 0.0:
        return None
    cx, cy = centre
    if _excess(edges, cx, cy) > 0.0:
        return [cx, cy]
    # the nearest point of the shrunk polygon: project onto the most violated edge until none is
    # (converges in a step or two for the 4-8 edges of the soles' hull); if not, the point of the
    # segment to the centre where it enters the polygon (bisection)
    for _ in range(8):
        excess, nx, ny = max((nx * x + ny * y + c, nx, ny) for nx, ny, c in edges)
        if excess <= 1e-12:
            break
        x, y = x - excess * nx, y - excess * ny
    if _excess(edges, x, y) > 1e-9:
        lo, hi = 0.0, 1.0   # fall back on the segment towards the centre
        dx, dy = p[0] - cx, p[1] - cy
        for _ in range(40):
            mid = (lo + hi) / 2
            if _excess(edges, cx + mid * dx, cy + mid * dy) <= 0.0:
                lo = mid
            else:
                hi = mid
        x, y = cx + lo * dx, cy + lo * dy
    return [x, y]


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
        if _projected(com[:2].tolist(), *_hull_edges(hull, margin)) is None and np.abs(e_soles).max() < 1e-8:
            return q
        # aim a hair deeper inside, and move at most 5 cm a step (the rows are linearised)
        target = _projected(com[:2].tolist(), *_hull_edges(hull, margin + 1e-3))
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
