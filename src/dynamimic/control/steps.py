"""Which of the human's steps the robot can take, and when: the contact schedule made feasible for a
balance that moves the weight onto the stance sole before each lift-off.

A dancer shifts weight dynamically and steps again 0.1-0.3 s after landing (05_02's pirouette, 05_09's
glissades; a walk's double supports last 70 ms). The balance task moves the COM onto the stance sole
over SHIFT_PREVIEW s before a sole lifts: a COM still between the feet at lift-off is outside the
support, and the balance target jumped by up to 28 cm there, which the ZMP could not follow. So:

* a sole lifts only once another sole has been down SHIFT_PREVIEW s (its lift-off is delayed);
* a swing shorter than MIN_SWING s, as the human's or once delayed, is dropped: the sole stays down (a
  foot cannot be lifted, carried and landed in less without accelerations beyond the legs' torques).

Landings are never moved, so the steps that remain land when and where the human's did. Delaying a
lift-off or keeping a sole down only lengthens contact windows, so processing the swings in order
of lift-off never breaks a rule for a swing already processed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .balance import SHIFT_PREVIEW
from .stack import ContactSchedule, Window

MIN_SWING = 0.25  # s


@dataclass(frozen=True)
class ScheduleChange:
    """One swing that the robot takes later than the human (delayed) or not at all (dropped)."""

    frame: str
    lift_off: float   # the reference's
    landing: float
    new_lift_off: float | None   # None: dropped


def feasible_schedules(schedules: list[ContactSchedule], shift: float = SHIFT_PREVIEW,
                       min_swing: float = MIN_SWING) -> tuple[list[ContactSchedule], list[ScheduleChange]]:
    """The schedules with every swing (the gap between two windows of a sole) delayed or dropped as the
    module's doc says, and the list of what changed. A sole's last lift-off (it never lands again) is
    delayed like the others and never dropped; a clip's first contact windows start at −inf."""
    windows = {s.frame: list(s.windows) for s in schedules}
    changes = []
    for frame, k in _swings_by_lift_off(windows):
        own = windows[frame]
        lift, landing = own[k].end, own[k + 1].start if k + 1 < len(own) else np.inf
        ready = _support_ready(windows, frame, lift, shift)
        if ready <= lift and landing - lift >= min_swing:
            continue
        if landing - ready < min_swing or not np.isfinite(ready):
            own[k:k + 2] = [Window(own[k].start, own[k + 1].end)] if k + 1 < len(own) else [Window(own[k].start, np.inf)]
            changes.append(ScheduleChange(frame, float(lift), float(landing), None))
        else:
            own[k] = Window(own[k].start, ready)
            changes.append(ScheduleChange(frame, float(lift), float(landing), float(ready)))
    return [ContactSchedule(s.frame, windows[s.frame]) for s in schedules], changes


def _swings_by_lift_off(windows: dict[str, list[Window]]):
    """(frame, k) of each swing, the lift-off at the end of window k, in order of lift-off time. The list
    is built before any change: a dropped swing merges two windows, which shifts the later indices of
    that sole, so the index is recounted from the lift-off time when the swing comes up."""
    lifts = sorted((w.end, frame) for frame, ws in windows.items() for w in ws if np.isfinite(w.end))
    for end, frame in lifts:
        ws = windows[frame]
        k = next((i for i, w in enumerate(ws) if w.start <= end <= w.end), None)
        if k is not None and np.isfinite(ws[k].end):
            yield frame, k


def _support_ready(windows: dict[str, list[Window]], frame: str, t: float, shift: float) -> float:
    """The earliest time ≥ t at which another sole has been down `shift` s and is still down (inf where
    no other sole comes down again). The loop starts at rest at t = 0: a window from −inf counts from 0."""
    best = np.inf
    for other, ws in windows.items():
        if other == frame:
            continue
        for w in ws:
            if w.end >= t:   # the window the other sole is in at t, or its next one
                best = min(best, max(t, max(w.start, 0.0) + shift))
                break
    return best
