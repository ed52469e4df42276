"""The contact plan: the human's footsteps and their timing, made ones the robot can take.

From the retargeted contact phases (one schedule per sole, as the 1 kHz stack reads them), on the plan's
knots (every `dt` s):

* grounding: a sole is down only where the reference's sole is also within LIFTED of the floor (the
  retargeting calls a foot down near its lowest height of the surrounding 2 s: 05_02 holds its left
  foot 12 cm up and behind for 3 s, "in contact"; grounded_schedules);
* the start: a sole whose first landing falls within the start blend is down from the start
  (down_from_the_start);
* timing: a sole lifts only once another has been down MIN_DOUBLE_SUPPORT s, and a swing shorter than
  MIN_SWING s is dropped (control.steps.feasible_schedules, with the planner's shorter weight shift: the
  optimisation moves the weight itself, where the reactive balance needs 0.6 s); a swing that would
  leave no sole on the floor is dropped too (Talos cannot fly: the jump keeps a foot down);
* footholds: each contact window stands where the reference's sole is at its middle, put flat on the
  floor (z = 0, roll = pitch = 0, the reference's yaw); the first windows where the start configuration
  puts the soles;
* reach: a foothold lies within MAX_STEP of the other sole's foothold in x-y, its yaw within MAX_YAW
  of it, and on its own side of it by MIN_WIDTH at least (no crossed feet); one that is not is moved
  to the nearest place that is.

Every change to the human's steps is listed (`changes`), as metrics.json's `plan.contact_changes`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.signal import butter, filtfilt

from ..control.stack import ContactSchedule, Window
from ..control.steps import MIN_SWING, feasible_schedules
from ..retarget.solver import ReferenceMotion
from ..robot.model import RobotModel

LIFTED = 0.08               # m: a reference sole this high is off the floor
MIN_DOUBLE_SUPPORT = 0.15   # s: another sole down this long before one lifts
MAX_STEP = 0.40             # m: the largest distance between the two footholds (Talos' legs: ~0.9 m)
MIN_WIDTH = 0.16            # m: a foothold at least this far on its own side of the other, sole axes
MAX_YAW = 0.6               # rad: between the two footholds
ANCHOR_HZ = 1.0             # the low-pass of the re-anchoring (ContactPlan.anchors)
SLIDE_NOTED = 0.2           # m: a reference sole travelling this far in one planned stance is a step not taken
MAX_SLIDE = 1.0             # m: and this far, a plan that cannot follow the human (a PlanError)


@dataclass(frozen=True)
class Stance:
    """One contact window of one sole, on the knots [first, last], and where the sole stands."""

    sole: int          # index in robot.contacts
    first: int         # knot of the landing (or 0)
    last: int          # knot of the lift-off (or the last knot)
    foothold: pin.SE3  # flat on z = 0


@dataclass
class ContactPlan:
    dt: float
    knots: int                                  # knots 0..knots-1
    stances: list[list[Stance]]                 # per sole, in time order
    human_soles: list[list[pin.SE3]]            # per knot, per sole: the reference's, flat
    human_down: np.ndarray                      # (knots, soles): where the reference's phases have it down
    changes: list[dict] = field(default_factory=list)

    def in_contact(self, k: int) -> list[Stance]:
        """The stances of the soles on the floor at knot k."""
        return [s for per_sole in self.stances for s in per_sole if s.first <= k <= s.last]

    def swing(self, sole: int, k: int) -> tuple[Stance, Stance | None] | None:
        """(the stance it lifted from, the one it lands in or None) for a sole off the floor at knot k."""
        stances = self.stances[sole]
        for i, s in enumerate(stances):
            if s.first <= k <= s.last:
                return None
            if s.first > k:
                return (stances[i - 1], s) if i else None
        return (stances[-1], None) if stances and stances[-1].last < k else None   # (None: up from the start)

    def next_stance(self, sole: int, k: int) -> Stance | None:
        """The sole's first stance after knot k, if any."""
        return next((s for s in self.stances[sole] if s.first > k), None)

    def anchors(self) -> np.ndarray:
        """(knots, 3): per knot the planar transform (x, y, yaw) that carries the human's world onto the
        robot's: the one that takes the reference's sole (flat) onto its foothold, for the stance on the
        floor; over a double support it goes linearly (yaw unwrapped) from the earlier stance's to the
        later one's; then low-passed at ANCHOR_HZ. The reference re-anchored so stands on the robot's
        footholds: a step that the robot takes shorter, or turned less, moves the body with it, and where
        the robot keeps a sole down that the human moves (a swing dropped, the jump's flight) the body
        moves with the human's foot, not away from the robot's."""
        out = np.zeros((self.knots, 3))
        for k in range(self.knots):
            down = sorted(self.in_contact(k), key=lambda s: s.first)
            if not down:
                out[k] = out[k - 1] if k else 0.0
                continue
            older, newer = (_planar(s.foothold * self.human_soles[k][s.sole].inverse()) for s in (down[0], down[-1]))
            span = min(s.last for s in down[:-1]) - down[-1].first if len(down) > 1 else 0
            share = (k - down[-1].first) / span if span > 0 else 1.0
            newer[2] = older[2] + (newer[2] - older[2] + np.pi) % (2 * np.pi) - np.pi
            out[k] = np.array(older) + share * (np.array(newer) - np.array(older))
        out[:, 2] = np.unwrap(out[:, 2])
        if self.knots > 12:   # a step moved by the plan moves the body over ~0.5 s, not in a double support
            b, a = butter(2, ANCHOR_HZ * 2.0 * self.dt)
            out = filtfilt(b, a, out, axis=0)
        return out

    def human_slides(self) -> list[tuple[float, int, int]]:
        """Per stance of the plan where it is over SLIDE_NOTED: (how far, from which knot, sole) the
        reference's sole, down in the reference's phases, stands at most (x-y) from where it first stood
        down in that stance, the knot the first beyond SLIDE_NOTED: a step the robot does not take (a swing too short, a hop, a flight), which
        carries the human where the robot's feet do not go (the re-anchoring keeps the body on the robot's
        feet there)."""
        slides = []
        for per_sole in self.stances:
            for s in per_sole:
                down = [k for k in range(s.first, s.last + 1) if self.human_down[k, s.sole]]
                if down:
                    start = self.human_soles[down[0]][s.sole].translation[:2]
                    d = [float(np.linalg.norm(self.human_soles[k][s.sole].translation[:2] - start)) for k in down]
                    if max(d) > SLIDE_NOTED:
                        slides.append((max(d), down[int(np.argmax(np.array(d) > SLIDE_NOTED))], s.sole))
        return slides

    def contact_table(self) -> np.ndarray:
        """(knots, soles) bool: which soles are down at each knot."""
        table = np.zeros((self.knots, len(self.stances)), dtype=bool)
        for per_sole in self.stances:
            for s in per_sole:
                table[s.first:s.last + 1, s.sole] = True
        return table


def grounded_schedules(robot: RobotModel, reference: ReferenceMotion) -> tuple[list[ContactSchedule], list[dict]]:
    """One schedule per sole (robot.contacts' order): the reference's contact phases where its sole is
    within LIFTED of the floor, and the spans that this removed."""
    model, data = robot.model, robot.model.createData()
    t = reference.t - reference.t[0]
    heights = np.empty((len(t), len(robot.contacts)))
    for k, q in enumerate(reference.q):
        pin.framesForwardKinematics(model, data, q)
        heights[k] = [data.oMf[c.frame_id].translation[2] for c in robot.contacts]
    schedules, changes = [], []
    for j, c in enumerate(robot.contacts):
        phases = reference.contact[:, reference.contact_frames.index(c.frame)]
        grounded = phases & (heights[:, j] < LIFTED)
        for w in ContactSchedule.from_phases(c.frame, t, phases & ~grounded).windows:
            span = (t >= w.start) & (t <= w.end)
            changes.append({"sole": c.frame, "start_s": round(float(t[span][0]), 4), "end_s": round(float(t[span][-1]), 4),
                            "change": f"not in contact: the reference's sole is {heights[span, j].min() * 100:.0f}-"
                                      f"{heights[span, j].max() * 100:.0f} cm above the floor"})
        schedules.append(ContactSchedule.from_phases(c.frame, t, grounded))
    return schedules, changes


def down_from_the_start(schedules: list[ContactSchedule], start_blend: float) -> list[dict]:
    """A sole whose first landing comes within the start blend is down from the start (in place): the
    plan starts at rest where the robot stands, and a foot in the air there has no time to be carried to
    a landing (07_06 starts mid-stride, its left sole due at 0.28 s 0.9 m ahead). The changes made."""
    changes = []
    for schedule in schedules:
        ws = schedule.windows
        if ws and 0.0 < ws[0].start <= start_blend:
            changes.append({"sole": schedule.frame, "landing_s": round(float(ws[0].start), 4),
                            "change": "down from the start (its first landing falls within the start blend)"})
            ws[0] = Window(-np.inf, ws[0].end)
    return changes


def make_contact_plan(robot: RobotModel, schedules: list[ContactSchedule], reference_q, dt: float, knots: int,
                      start_q: np.ndarray, human: list[ContactSchedule] | None = None) -> ContactPlan:
    """The plan from the reference's schedules (one per sole, robot.contacts' order), `reference_q(t)`
    giving the reference configuration, and the start configuration (the soles down at t = 0 stand
    where it puts them). `human`: the reference's own phases (default: `schedules`), where its soles are
    judged to stand (ContactPlan.human_slide)."""
    times = np.arange(knots) * dt
    human_down = np.array([[s.active(t) for s in (human or schedules)] for t in times]).reshape(knots, len(schedules))
    feasible, delayed = feasible_schedules(schedules, MIN_DOUBLE_SUPPORT, MIN_SWING)
    changes = [{"sole": c.frame, "lift_off_s": c.lift_off, "landing_s": c.landing,
                "change": "dropped (too short)" if c.new_lift_off is None else "lift-off delayed",
                "new_lift_off_s": c.new_lift_off} for c in delayed]
    windows = _no_flight([list(s.windows) for s in feasible], [s.frame for s in feasible], changes)
    end = (knots - 1) * dt
    stances = []
    for sole, ws in enumerate(windows):
        per_sole = []
        for w in ws:
            first = int(np.ceil(max(w.start, 0.0) / dt - 1e-9))
            last = int(np.floor(min(w.end, end) / dt + 1e-9))
            if last >= first and w.start <= end:
                per_sole.append((first, last))
        stances.append(per_sole)
    placed = _footholds(robot, stances, reference_q, dt, start_q, changes)
    return ContactPlan(dt, knots, placed, _human_soles(robot, reference_q, dt, knots), human_down, changes)


def _human_soles(robot: RobotModel, reference_q, dt: float, knots: int) -> list[list[pin.SE3]]:
    model, data = robot.model, robot.model.createData()
    out = []
    for k in range(knots):
        pin.framesForwardKinematics(model, data, reference_q(k * dt))
        out.append([_flat(data.oMf[c.frame_id]) for c in robot.contacts])
    return out


def _no_flight(windows: list[list[Window]], frames: list[str], changes: list[dict]) -> list[list[Window]]:
    """Where no sole would be down, the sole that lifted last stays down until its next landing."""
    def down(t):
        return [any(w.start <= t <= w.end for w in ws) for ws in windows]

    lifts = sorted((w.end, s) for s, ws in enumerate(windows) for w in ws if np.isfinite(w.end))
    for t, sole in lifts:
        after = t + 1e-6
        if any(down(after)):
            continue
        ws = windows[sole]
        k = next(i for i, w in enumerate(ws) if w.end == t)
        landing = ws[k + 1].start if k + 1 < len(ws) else np.inf
        ws[k:k + 2] = [Window(ws[k].start, ws[k + 1].end if k + 1 < len(ws) else np.inf)]
        changes.append({"sole": frames[sole], "lift_off_s": float(t), "landing_s": float(landing),
                        "change": "kept down (no sole would be on the floor: the robot does not fly)",
                        "new_lift_off_s": None})
    return windows


def _footholds(robot: RobotModel, stances: list[list[tuple[int, int]]], reference_q, dt: float,
               start_q: np.ndarray, changes: list[dict]) -> list[list[Stance]]:
    model, data = robot.model, robot.model.createData()
    frame_ids = [c.frame_id for c in robot.contacts]
    pin.framesForwardKinematics(model, data, start_q)
    start = [data.oMf[f].copy() for f in frame_ids]
    placed: list[list[Stance]] = [[] for _ in stances]
    events = sorted((first, sole, last) for sole, per_sole in enumerate(stances) for first, last in per_sole)
    for first, sole, last in events:
        pin.framesForwardKinematics(model, data, reference_q(0.5 * (first + last) * dt))
        foothold = _flat(data.oMf[frame_ids[sole]])
        if first == 0:
            foothold = _flat(start[sole])
        else:
            other = _other_foothold(placed, sole, first)
            if other is not None:
                foothold, why = _within_reach(foothold, other, left=_is_left(robot, sole))
                if why:
                    changes.append({"sole": robot.contacts[sole].frame, "landing_s": round(first * dt, 4),
                                    "change": f"foothold moved: {why}"})
        placed[sole].append(Stance(sole, first, last, foothold))
    return placed


def _planar(M: pin.SE3) -> list[float]:
    """[x, y, yaw] of a transform of the floor plane."""
    return [float(M.translation[0]), float(M.translation[1]), float(pin.rpy.matrixToRpy(M.rotation)[2])]


def _flat(M: pin.SE3) -> pin.SE3:
    yaw = pin.rpy.matrixToRpy(M.rotation)[2]
    return pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, yaw), np.array([M.translation[0], M.translation[1], 0.0]))


def _other_foothold(placed: list[list[Stance]], sole: int, k: int) -> pin.SE3 | None:
    """The latest foothold of another sole placed at or before knot k."""
    best = None
    for other, per_sole in enumerate(placed):
        if other != sole:
            for s in per_sole:
                if s.first <= k and (best is None or s.first > best.first):
                    best = s
    return None if best is None else best.foothold


def _is_left(robot: RobotModel, sole: int) -> bool:
    """Whether a sole is on the robot's left (+y) in its reference posture."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_reference)
    ys = [data.oMf[c.frame_id].translation[1] for c in robot.contacts]
    return ys[sole] >= np.mean(ys)


def _within_reach(foothold: pin.SE3, other: pin.SE3, left: bool) -> tuple[pin.SE3, str]:
    """The foothold moved into reach of `other` (the module's rules) and what was wrong, or '' if nothing."""
    why = []
    yaw, other_yaw = (pin.rpy.matrixToRpy(M.rotation)[2] for M in (foothold, other))
    d_yaw = (yaw - other_yaw + np.pi) % (2 * np.pi) - np.pi
    if abs(d_yaw) > MAX_YAW:
        why.append(f"yaw {np.degrees(d_yaw):.0f} deg from the other sole (at most {np.degrees(MAX_YAW):.0f})")
        yaw = other_yaw + np.clip(d_yaw, -MAX_YAW, MAX_YAW)
    # the position in the other sole's axes
    local = other.rotation.T @ (foothold.translation - other.translation)
    side = 1.0 if left else -1.0
    if side * local[1] < MIN_WIDTH:
        why.append(f"{abs(side * local[1] - MIN_WIDTH) * 100:.0f} cm across the other sole's side line")
        local[1] = side * MIN_WIDTH
    distance = np.hypot(local[0], local[1])
    if distance > MAX_STEP:   # nearer along the sole's x first, then across
        why.append(f"{distance:.2f} m from the other sole (at most {MAX_STEP:.2f})")
        local[1] = np.clip(local[1], -MAX_STEP, MAX_STEP)
        local[0] = np.sign(local[0]) * np.sqrt(MAX_STEP ** 2 - local[1] ** 2)
    if not why:
        return foothold, ""
    position = other.translation + other.rotation @ np.array([local[0], local[1], 0.0])
    return pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, yaw), np.array([position[0], position[1], 0.0])), "; ".join(why)
