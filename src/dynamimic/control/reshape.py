"""Reshaping where the stack cannot follow the demonstration: hold the reference back there, run again.

The stack follows q*(t) as far as the robot's dynamics allow at each instant, but nothing in it looks
ahead. A lunge deeper than the knees' torques can hold (CMU 05_09 at 9.3 s), joints swung toward their
limits faster than they can brake (05_12 at 4.4 s), a step whose weight shift comes too late: the robot
falls there, or its motion stops being performable (a DivergenceError of the loop: torques beyond the
motors', a sole sliding; a level whose QP fails is only counted, in Motion.hqp_failures: the levels
below it still solve, and most such steps are isolated). The reshaping makes the span before a fall less
demanding and runs the whole motion again, until it completes:

* a hold is a span [start, end] over which q*(t) is pulled toward the reference's pose at `start` by
  a share (FIRST_SHARE at first, then 1: the pose is held), raised toward the robot's nominal COM
  height as far as the legs reach, blended in and out over RAMP s (minimum jerk), and over which no
  sole lifts off (the swings that start in it are dropped; landings stay);
* `start` is the last instant at least LEAD s before the failure at which every sole is down in the
  reference: the held pose is a double-support one, which the robot went through upright;
* a fall inside a hold, or within RAMP + AFTER after it, strengthens that hold: its share rises to
  1, its end moves to AFTER past the failure, and once the pose is held, its start moves earlier.

Each run starts from rest at t = 0: the reference's smoothing is zero-phase, so a hold also changes q*
slightly before its start, and a run resumed from a saved state would not be the same motion.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
import pinocchio as pin

from ..retarget.solver import ReferenceMotion
from ..robot.model import RobotModel
from .inverse_dynamics import DynamicsOptions
from .loop import DivergenceError, Motion, run_inverse_dynamics
from .reference import SMOOTHING_HZ, START_BLEND, ReferenceTrajectory
from .stack import Stack
from .tasks import min_jerk

RAMP = 0.3          # s: a hold blends in after its start and out after its end
LEAD = 1.0          # s: a hold starts this long before the failure at least (05_12's joints build speed ~0.7 s)
AFTER = 0.5         # s: and ends this long after it
FIRST_SHARE = 0.5   # how far the first hold at a place pulls q* toward its start pose
MAX_RUNS = 8        # runs in all, each from t = 0 (05_12 needs 7)


@dataclass(frozen=True)
class Hold:
    start: float
    end: float
    share: float

    def as_dict(self) -> dict:
        return {"start_s": round(self.start, 4), "end_s": round(self.end, 4), "share": self.share}


@dataclass
class ReshapedRun:
    motion: Motion
    trajectory: ReferenceTrajectory   # what the stack followed: the reference held back over `holds`
    holds: list[Hold]
    stops: list[str] = field(default_factory=list)   # why each earlier run stopped

    def summary(self) -> dict:
        """metrics.json's `reshaped`: the holds, the seconds they cover, the earlier runs' stops."""
        return {"holds": [h.as_dict() for h in self.holds],
                "held_s": round(sum(h.end - h.start for h in self.holds), 4), "stopped_runs": self.stops}


def held_back(reference: ReferenceMotion, holds: list[Hold], robot: RobotModel) -> ReferenceMotion:
    """The reference with q* pulled toward each hold's start pose (on the configuration manifold:
    pinocchio.interpolate) and the lift-offs inside each hold removed. A held pose also rises toward
    the robot's reference posture's COM height above its soles: the base goes up by as much as the
    pose's COM lies below it, by the same share (the bent knees of 05_09's lunges sank at their torque
    limits, held or not), but no further than the legs reach (rise_within_reach): a wide, long or
    crossed stance cannot stand as tall, and a height out of reach straightened a knee onto its limit,
    from where the COM slid out of the support (05_12 at 5.0-5.7 s: the right knee at 0 rad, the left
    hip roll at its limit, the COM 23 cm sideways)."""
    q, contact = reference.q.copy(), reference.contact.copy()
    t = reference.t - reference.t[0]
    nominal = com_above_soles(robot, robot.q_reference)
    for hold in holds:
        anchor = reference.q[min(int(np.searchsorted(t, hold.start)), len(t) - 1)]
        lift = max(0.0, min(nominal - com_above_soles(robot, anchor), rise_within_reach(robot, anchor)))
        weight = hold.share * _rise((t - hold.start) / RAMP) * (1.0 - _rise((t - hold.end) / RAMP))
        for k in np.flatnonzero(weight > 0.0):
            q[k] = pin.interpolate(robot.model, reference.q[k], anchor, weight[k])
            q[k, 2] += weight[k] * lift
        _keep_soles_down(contact, (t >= hold.start) & (t <= hold.end))
    return replace(reference, q=q, contact=contact)


def com_above_soles(robot: RobotModel, q: np.ndarray) -> float:
    """Height of the COM of configuration q above the lowest of the robot's soles (m)."""
    data = robot.model.createData()
    com = pin.centerOfMass(robot.model, data, q)
    pin.updateFramePlacements(robot.model, data)
    return float(com[2] - min(data.oMf[robot.frame_id(c.frame)].translation[2] for c in robot.contacts))


def rise_within_reach(robot: RobotModel, q: np.ndarray) -> float:
    """How far the base of configuration q can rise, the soles staying where they are, before a leg is
    more extended than in the robot's reference posture: each leg's hip (the first joint below the
    base on the way to its sole) within that posture's hip-to-ankle distance of its ankle (the sole's
    joint). Negative where a leg already is more extended."""
    chains = _leg_chains(robot)
    reach = [np.linalg.norm(hip - ankle) for hip, ankle in _joint_positions(robot, robot.q_reference, chains)]
    rise = np.inf
    for length, (hip, ankle) in zip(reach, _joint_positions(robot, q, chains)):
        d = hip - ankle
        rise = min(rise, float(np.sqrt(max(length ** 2 - d[0] ** 2 - d[1] ** 2, 0.0)) - d[2]))
    return rise


def _leg_chains(robot: RobotModel) -> list[tuple[int, int]]:
    """(hip, ankle) joint ids per sole: the first joint below the free flyer, and the sole's own."""
    model = robot.model
    ankles = [model.frames[robot.frame_id(contact.frame)].parentJoint for contact in robot.contacts]
    return [(model.supports[ankle][2], ankle) for ankle in ankles]   # supports: universe, free flyer, ...


def _joint_positions(robot: RobotModel, q: np.ndarray, chains: list[tuple[int, int]]):
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    return [(data.oMi[hip].translation.copy(), data.oMi[ankle].translation.copy()) for hip, ankle in chains]


def _rise(u: np.ndarray) -> np.ndarray:
    """Minimum-jerk rise from 0 (u ≤ 0) to 1 (u ≥ 1)."""
    return min_jerk(np.clip(u, 0.0, 1.0), 1.0)[0]


def _keep_soles_down(contact: np.ndarray, span: np.ndarray) -> None:
    """A sole that would lift off inside `span` stays down until its next landing (in place)."""
    for column in contact.T:
        k = 1
        while k < len(column):
            if span[k] and column[k - 1] and not column[k]:
                rest = column[k:]
                landing = k + int(np.argmax(rest)) if rest.any() else len(column)
                column[k:landing] = True
                k = landing
            k += 1


def hold_start(reference: ReferenceMotion, before: float) -> float:
    """The last instant at or before `before` where every sole is down in the reference (0 if none)."""
    t = reference.t - reference.t[0]
    k = np.flatnonzero(reference.contact.all(axis=1) & (t <= before))
    return float(t[k[-1]]) if k.size else 0.0


def strengthened(holds: list[Hold], t_fail: float, reference: ReferenceMotion) -> list[Hold]:
    """The holds after a fall at t_fail of a run that followed `reference` held back over them."""
    for i, hold in enumerate(holds):
        if hold.start <= t_fail <= hold.end + RAMP + AFTER:
            end = max(hold.end, t_fail + AFTER)
            if hold.share < 1.0:
                new = Hold(hold.start, end, 1.0)
            else:
                new = Hold(hold_start(reference, hold.start - LEAD), end, 1.0)
            return _merged(holds[:i] + [new] + holds[i + 1:])
    return _merged(holds + [Hold(hold_start(reference, t_fail - LEAD), t_fail + AFTER, FIRST_SHARE)])


def _merged(holds: list[Hold]) -> list[Hold]:
    """Holds whose spans (with their ramps out) overlap become one, with the larger share."""
    out: list[Hold] = []
    for hold in sorted(holds, key=lambda h: h.start):
        if out and hold.start <= out[-1].end + RAMP:
            last = out[-1]
            out[-1] = Hold(last.start, max(last.end, hold.end), max(last.share, hold.share))
        else:
            out.append(hold)
    return out


def run_reshaped(robot: RobotModel, reference: ReferenceMotion, build_stack: Callable[[ReferenceTrajectory], Stack],
                 options: DynamicsOptions | None = None, duration: float | None = None,
                 progress: bool | None = None, holds: list[Hold] = (), max_runs: int = MAX_RUNS,
                 notify: Callable[[str], None] | None = None, smoothing_hz: float | None = SMOOTHING_HZ,
                 start_blend: float = START_BLEND) -> ReshapedRun:
    """Run the stack that `build_stack` makes on the reference held back over `holds`; where a run
    falls (DivergenceError), strengthen the holds (strengthened) and run again, `max_runs` runs at most.
    Where the last run falls too, or the holds cannot grow, its DivergenceError says where the motion
    was held back and why the runs stopped. `notify` hears of each new run. `smoothing_hz` and
    `start_blend`: the ReferenceTrajectory's low-pass and blend from the start (a plan is read without
    either: dynamimic.plan.TRACKED)."""
    holds, stops = list(holds), []
    while True:
        trajectory = ReferenceTrajectory(held_back(reference, holds, robot), robot, smoothing_hz, start_blend)
        try:
            motion = run_inverse_dynamics(robot, trajectory, build_stack(trajectory), options, duration, progress)
            return ReshapedRun(motion, trajectory, holds, stops)
        except DivergenceError as e:
            stops.append(str(e))
            grown = strengthened(holds, e.t, trajectory.reference)
            if len(stops) >= max_runs or grown == holds:
                held = f"; the motion was held back over {_spans(holds)}" if holds else ""
                if grown != holds:   # the holds could still grow: say that the run limit ended it
                    held += f"; {max_runs} run(s), the most allowed (max_runs)"
                earlier = f" (the earlier runs: {'; '.join(stops[:-1])})" if len(stops) > 1 else ""
                raise DivergenceError(e.t, f"{e}{held}{earlier}") from None
            holds = grown
            if notify:
                notify(f"reshaping: {e}; running again held back over {_spans(holds)}")


def _spans(holds: list[Hold]) -> str:
    return ", ".join(f"[{h.start:.2f}, {h.end:.2f}] s (share {h.share:g})" for h in holds) or "nothing"
