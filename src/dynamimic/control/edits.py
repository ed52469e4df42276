"""Motion edits (paper §IV-B, §IV-C, §VI): tasks added to a stack for a time window.

* an operational edit: the frame follows x_n(t) = x_o(t) + x_m(t) on the selected axes, x_o from the
  reference's forward kinematics (raised by the start's floor shift, as the balance target) and x_m
  faded in and out over `ramp` seconds at the window's ends
  (a minimum-jerk envelope, so switching the edit on never makes the target's acceleration jump);
* a foot slide: the foot's contact is removed in the window, a task holds its height at the floor and
  its roll and pitch at zero (Sx = diag(0, 0, 1, 1, 1, 0)); one level below, a second task moves it by a
  displacement in x-y from where it was when the slide began (minimum jerk, at rest at both ends),
  keeping its yaw.

An edit must be ranked above the posture task of the joints it moves, or the posture would win.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..robot.model import RobotModel
from .reference import ReferenceTrajectory
from .stack import Stack, Window
from .loop import floor_shift
from .tasks import OperationalTask, Trajectory, instants, keyframes

AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def axes_mask(axes: Sequence[str]) -> np.ndarray:
    return np.array([1.0 if a in axes else 0.0 for a in AXES])


def envelope(window: Window, ramp: float) -> Trajectory:
    """0 outside the window, 1 inside, minimum-jerk ramps of `ramp` s at both ends (scalar); a window
    of at most two ramps rises to 1 at its middle and falls again."""
    middle = (window.start + window.end) / 2
    if min(ramp, middle - window.start) <= 0:
        def step(t):
            t = instants(t)
            inside = np.where((window.start <= t) & (t <= window.end), 1.0, 0.0)
            return inside, 0.0 * inside, 0.0 * inside
        return step
    if window.start + ramp >= middle - 1e-9:   # no plateau: up to 1 at the middle and down again
        return keyframes([window.start, middle, window.end], [[0.0], [1.0], [0.0]])
    return keyframes([window.start, window.start + ramp, window.end - ramp, window.end], [[0.0], [1.0], [1.0], [0.0]])


def faded(offset: Trajectory, window: Window, ramp: float) -> Trajectory:
    """offset(t) · envelope(t), with the product rule for the derivatives."""
    env = envelope(window, ramp)

    def trajectory(t):
        (x, xd, xdd), (e, ed, edd) = offset(t), env(t)
        return x * e, xd * e + x * ed, xdd * e + 2 * xd * ed + x * edd

    return trajectory


def add_operational_edit(stack: Stack, robot: RobotModel, reference: ReferenceTrajectory, name: str, frame: str,
                         axes: Sequence[str], offsets: Sequence[tuple[Window, Trajectory]], priority: float,
                         kp: float = 100.0, ramp: float = 0.3) -> None:
    """x_n = x_o + Σ faded offsets, tracked on `axes` of `frame` during the windows of `offsets`."""
    frame_id = robot.frame_id(frame)
    rows = [AXES.index(a) for a in axes]
    x_m = [(window, faded(offset, window, ramp)) for window, offset in offsets]
    lift = floor_shift(robot, reference, stack)

    def target(t):
        # (x_o, ẋ_o, ẍ_o) in one array (3 × instants × 6), raised by the floor shift, plus the offsets at
        # the instants their window holds: outside it an offset is faded to zero. Evaluated for many
        # instants at once (reference.tabulated), a single instant being a one-instant array.
        at = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.array(reference.frame_states(frame_id, at))
        out[0, :, 2] += lift
        for window, offset in x_m:
            inside = np.flatnonzero((window.start <= at) & (at <= window.end))
            if inside.size:
                for part, value in zip(out, offset(at[inside])):
                    part[np.ix_(inside, rows)] += value
        return tuple(out) if np.ndim(t) else tuple(out[:, 0])

    stack.add(OperationalTask(name, frame_id, axes_mask(axes), reference.tabulated(target), kp),
              priority, [w for w, _ in offsets])


def add_slide(stack: Stack, robot: RobotModel, name: str, foot: str, window: Window,
              displacement_xy: Sequence[float], priority: float, kp: float = 400.0, hold: float = 0.2) -> None:
    """§IV-C: the contact of `foot` is removed in `window`; `priority` holds z = 0, roll = pitch = 0,
    `priority + 1` moves x-y by `displacement_xy` between `hold` s after the start and before the end."""
    frame_id = robot.frame_id(foot)
    stack.replace_schedule(stack.schedule(foot).without(window))
    flat = OperationalTask(f"{name}:flat", frame_id, axes_mask(("z", "roll", "pitch")),
                           lambda t: (np.zeros(6), np.zeros(6), np.zeros(6)), kp)
    stack.add(flat, priority, [window])
    hold = min(hold, (window.end - window.start) / 3)
    d = np.r_[displacement_xy, 0.0, 0.0, 0.0, 0.0]
    move = keyframes([window.start + hold, window.end - hold], [np.zeros(6), d])
    stack.add(MoveFromStart(f"{name}:move", frame_id, axes_mask(("x", "y", "yaw")), move, kp / 4), priority + 1,
              [window])


class MoveFromStart(OperationalTask):
    """The frame moves by `displacement(t)` from the pose it had at the task's first step (a slide
    moves the foot from where it is, not from where the reference's foot was)."""

    def __init__(self, name: str, frame_id: int, mask, displacement: Trajectory, kp: float):
        super().__init__(name, frame_id, mask, self._from_start, kp)
        self.displacement = displacement
        self._start: np.ndarray | None = None

    def rows(self, t: float, state):
        if self._start is None:
            M = state.data.oMf[self.frame_id]
            self._start = np.r_[M.translation, pin.rpy.matrixToRpy(M.rotation)]
        return super().rows(t, state)

    def _from_start(self, t: float):
        d, d_rate, d_curve = self.displacement(t)
        return self._start + d, d_rate, d_curve
