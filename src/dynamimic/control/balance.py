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
    def __init__(self, name: str, robot: RobotModel, reference: ReferenceTrajectory,
                 schedules: list[ContactSchedule], kp: float, margin: float = BALANCE_MARGIN):
        super().__init__(name, [1, 1, 0], self._target, kp)
        self.robot, self.reference, self.schedules = robot, reference, schedules
        self.surfaces = {c.frame: c for c in robot.contacts}   # in the robot's order
        # the soles' centroids in their frames, homogeneous: [R | p] @ c gives one in the world
        self._centroids = {c.frame: np.r_[c.vertices.mean(axis=0), 1.0] for c in robot.contacts}
        self._placed: tuple[State | None, dict] = (None, {})   # (state, the soles' [R | p] at it): see _placements
        self.margin = margin
        self._state: State | None = None
        self._hulls: dict[tuple, tuple] = {}   # soles -> (placements, hull, its edges): they barely move in contact
        self._start: np.ndarray | None = None  # the COM's x-y at the first step
        self._last: tuple | None = None        # ((soles in contact, stance), t, x-y target, its rate) at the previous call
        self._switches: list[tuple[float, np.ndarray]] = []   # (t, offset) of the changes of that support being blended

    def rows(self, t: float, state: State):
        self._state = state
        return super().rows(t, state)

    def _target(self, t: float):
        c, cd, cdd = (np.array(x, dtype=float) for x in self.reference.com_state(t))
        frames = tuple(s.frame for s in self.schedules if s.active(t))
        if not frames or self._state is None:
            return c, cd, cdd
        if self._start is None:
            self._start = self._state.data.com[0][:2].copy()
        shift = self._weight_shift(t, frames)
        point = self.reference.blend(t, self._start, self._support_point(shift, (c, cd, cdd)))
        point = self._from_switch(t, (frames, shift[1]), point)
        inside = self._inside(point[0], frames)
        if inside is None:
            c[:2], cd[:2], cdd[:2] = point
        else:  # held where the support allows, at rest
            c[:2], cd[:2], cdd[:2] = inside, 0.0, 0.0
        self._last = ((frames, shift[1]), t, c[:2].copy(), cd[:2].copy())
        return c, cd, cdd

    def _from_switch(self, t: float, support: tuple, point):
        """The target made continuous where `support`, the soles in contact and the stance soles of a
        weight shift, changes: at a landing, the rule's point for two soles (between them) can lie 20 cm
        from the stance sole where the target was, and so can it where the stack calls a lift-off off
        after the weight went onto the stance sole (05_12 at 1.61 s: the target jumped 21 cm, the robot
        swung its upper body to its joint limits to follow, and fell 1.8 s later). The gap at each
        change fades out over SWITCH_BLEND s (minimum jerk), on top of those still fading (a weight shift
        that starts soon after a landing leaves the landing's blend as it was); `_target` keeps the sum
        inside the hull of the soles in contact."""
        self._switches = [(t0, offset) for t0, offset in self._switches if t - t0 < SWITCH_BLEND]
        point = self._blended(t, point)
        if self._last is not None and self._last[0] != support:
            # where the target would be now, had nothing changed (from the last step; after a time with
            # no sole in contact, where the target is not kept, from where it was)
            _, t_last, p_last, rate_last = self._last
            ahead = t - t_last if t - t_last <= MAX_STEP else 0.0
            self._switches.append((t, p_last + rate_last * ahead - point[0]))
            point = self._blended(t, point, self._switches[-1:])
        return point

    def _blended(self, t: float, point, switches=None):
        """(p, ṗ, p̈) plus the fading gaps of `switches` (default: all)."""
        for t0, offset in self._switches if switches is None else switches:
            s, rate, curve = min_jerk((t - t0) / SWITCH_BLEND, SWITCH_BLEND)
            point = (point[0] + (1.0 - s) * offset, point[1] - rate * offset, point[2] - curve * offset)
        return point

    def _support_point(self, shift: tuple, com: tuple):
        """(p, ṗ, p̈): the target's x-y before the start blend and the hull (see the module's doc), from the
        reference COM's (c, ċ, c̈) `com` and the weight shift `shift` (_weight_shift). The soles stand
        still while in contact, so the point moves only through λ and the weight shift. In scalars: numpy
        costs a microsecond an operation on these 2-vectors, and this runs at every step."""
        placements = self._placements()
        # (ndarray.dot: on these small arrays, @ costs 1-2 µs more a product)
        centres = [placements[f].dot(self._centroids[f])[:2].tolist() for f in self.surfaces]
        if len(centres) == 2:  # the soles' centres, whether in contact or not: no jump at a switch
            (x0, y0), (x1, y1) = centres
            ax, ay = x1 - x0, y1 - y0
            scale = max(ax * ax + ay * ay, 1e-12)
            (cx, cy), (vx, vy), (wx, wy) = (x[:2].tolist() for x in com)
            lam = ((cx - x0) * ax + (cy - y0) * ay) / scale
            rate, curve = ((vx * ax + vy * ay) / scale, (wx * ax + wy * ay) / scale) if 0.0 < lam < 1.0 else (0.0, 0.0)
            along = min(max(lam, 0.0), 1.0)
            p = [x0 + along * ax, y0 + along * ay]
            v, a = [rate * ax, rate * ay], [curve * ax, curve * ay]
            # plus the reference COM's offset across the segment, up to ACROSS_LIMIT
            norm = np.sqrt(scale)
            nx, ny = -ay / norm, ax / norm
            across = (cx - x0) * nx + (cy - y0) * ny
            if abs(across) < ACROSS_LIMIT:
                v_across, a_across = vx * nx + vy * ny, wx * nx + wy * ny
                p = [p[0] + across * nx, p[1] + across * ny]
                v = [v[0] + v_across * nx, v[1] + v_across * ny]
                a = [a[0] + a_across * nx, a[1] + a_across * ny]
            else:
                offset = np.copysign(ACROSS_LIMIT, across)
                p = [p[0] + offset * nx, p[1] + offset * ny]
            point = (np.array(p), np.array(v), np.array(a))
        else:
            point = (np.mean(centres, axis=0), np.zeros(2), np.zeros(2))
        (share, share_rate, share_curve), stance = shift
        if share > 0.0:  # towards the nearest point `margin` inside the stance soles (taken as still)
            goal = self._inside(point[0], stance)
            if goal is not None:
                p, v, a = point
                gap = goal - p
                point = (p + share * gap, (1.0 - share) * v + share_rate * gap,
                         (1.0 - share) * a - 2.0 * share_rate * v + share_curve * gap)
        return point

    def _weight_shift(self, t: float, frames: tuple) -> tuple[tuple, tuple]:
        """Before a sole lifts (the others staying), the share in [0, 1] of the target moved onto the
        stance soles with its two rates, and those soles. The share rises smoothly over SHIFT_PREVIEW s
        and is complete SHIFT_LEAD s before lift-off: a COM still between the feet when one lifts is
        outside the support, and kp·(distance) asks for more than the ZMP can give."""
        ends = {s.frame: s.window_at(t).end for s in self.schedules if s.frame in frames}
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

    def _inside(self, p: np.ndarray, frames: tuple) -> np.ndarray | None:
        """p projected `margin` inside the hull of these soles (None when it already is: the common case,
        tested on the hull's edges kept with it)."""
        hull, normals, offsets = self._support(frames)
        if (normals.dot(p) + offsets).max() <= 0.0:
            return None
        return _project_inside(p, hull, self.margin)

    def _support(self, frames: tuple) -> tuple[ConvexHull, np.ndarray, np.ndarray]:
        """The hull of the soles' vertices with its edges n·x + c + margin <= 0 (inside), recomputed when a
        sole has moved (its placement's entries) more than HULL_TOLERANCE from where it was: a contact's
        drift is a fraction of a millimetre."""
        placed = self._placements()
        placements = np.array([placed[f] for f in frames])
        cached = self._hulls.get(frames)
        if cached is None or np.abs(cached[0] - placements).max() > HULL_TOLERANCE:
            points = np.vstack([self.surfaces[f].vertices @ M[:, :3].T + M[:, 3] for f, M in zip(frames, placements)])
            hull = ConvexHull(points[:, :2])
            cached = self._hulls[frames] = (placements, hull, hull.equations[:, :2].copy(), hull.equations[:, 2] + self.margin)
        return cached[1:]

    def _placements(self) -> dict[str, np.ndarray]:
        """Every sole's placement [R | p] (3 × 4, world) at this step, read from Pinocchio once: the
        support point and the hull both need them."""
        state, placements = self._placed
        if state is not self._state:
            data = self._state.data
            placements = {f: data.oMf[c.frame_id].homogeneous[:3] for f, c in self.surfaces.items()}
            self._placed = (self._state, placements)
        return placements


HULL_TOLERANCE = 5e-4  # m


def height_target(reference: ReferenceTrajectory, z_shift: float):
    """The COM height of the reference, shifted by the start's floor shift (loop.floor_shift)."""
    def target(t: float):
        c, cd, cdd = reference.com_state(t)
        return np.array([0.0, 0.0, c[2] + z_shift]), cd, cdd
    return target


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
        target = _project_inside(com[:2], hull, margin)
        if target is None and np.abs(e_soles).max() < 1e-8:
            return q
        # aim a hair deeper inside, and move at most 5 cm a step (the rows are linearised)
        target = _project_inside(com[:2], hull, margin + 1e-3)
        step = np.zeros(2) if target is None else target - com[:2]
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
