"""The stack of tasks and its timeline: which tasks and contacts are active when, at which priority.

Priorities are numbers, lower first; tasks with equal priority share one level. The fixed levels above
every task are, in order: dynamics (1) ≺ contacts (2) ≺ contact forces (4, friction) ≺ joint limits
(position and velocity) ≺ torque limits ≺ weight transfer (the ramp of a contact that is made or broken).
Below every task, a last level asks q̈ = 0 for what the tasks leave free.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Window:
    start: float
    end: float

    def contains(self, t: float) -> bool:
        return self.start <= t <= self.end


ALWAYS = (Window(-np.inf, np.inf),)


@dataclass(frozen=True)
class WhileSwinging:
    """A task window that is open while a sole swings, as the stack's schedule says at each instant
    (the inverse dynamics can delay a lift-off or a touch-down, or keep a sole down during the run)."""

    stack: "Stack"
    frame: str

    def contains(self, t: float) -> bool:
        return self.stack.schedule(self.frame).swinging(t)


@dataclass(frozen=True, eq=False)
class TaskEntry:
    """A task, its priority and the time windows where it is in the stack (fixed: Stack.task_levels
    keeps its grouping of the active entries)."""

    task: object
    priority: float
    windows: tuple[Window, ...] = ALWAYS

    def active(self, t: float) -> bool:
        for w in self.windows:   # (loops, not any(generator): several calls per task and control step)
            if w.contains(t):
                return True
        return False


@dataclass
class ContactSchedule:
    """When one sole is on the floor: disjoint windows, sorted. A gap between windows is a swing (the
    sole lifts, is carried and lands), except the `cuts`: contact removed for a foot slide (§IV-C)."""

    frame: str
    windows: list[Window]
    cuts: list[Window] = field(default_factory=list)

    def active(self, t: float) -> bool:
        return self.window_at(t) is not None

    def swinging(self, t: float) -> bool:
        """Off the floor for a swing at t (neither in contact nor in a slide)."""
        return not self.active(t) and not any(c.contains(t) for c in self.cuts)

    def postpone_lift_off(self, window: Window, end: float, min_swing: float) -> None:
        """Move the end of `window` (a lift-off) to `end`; where the swing left before the next landing
        would be shorter than `min_swing`, the sole stays down through it (the windows merge)."""
        k = self.windows.index(window)
        following = self.windows[k + 1] if k + 1 < len(self.windows) else None
        if following is not None and following.start - end < min_swing:
            self.windows[k:k + 2] = [Window(window.start, following.end)]
        else:
            self.windows[k] = Window(window.start, end)

    def next_landing(self, t: float) -> float:
        """When the sole next lands after t (inf if never)."""
        return next((w.start for w in self.windows if w.start > t), np.inf)

    def postpone_landing(self, window: Window, start: float) -> None:
        """Move the start of `window` (a touch-down) to `start`, before its end."""
        self.windows[self.windows.index(window)] = Window(start, window.end)

    def window_at(self, t: float) -> Window | None:
        """The contact window that contains t, if any."""
        for w in self.windows:
            if w.start <= t <= w.end:
                return w
        return None

    def load_share(self, t: float, transition: float, t_end: float) -> float:
        """Share in [0, 1] of the full load the sole may carry at t: 0 → 1 over `transition` after
        landing and 1 → 0 before lifting (smoothstep), so that a switch moves the weight, not a jump
        in the torques. A window that starts at 0 or ends with the clip has no ramp on that side."""
        for w in self.windows:
            if w.start <= t <= w.end:
                span = min(transition, 0.5 * (w.end - w.start))
                if span <= 0.0:
                    return 1.0
                after = np.inf if w.start <= 0.0 else (t - w.start) / span
                before = np.inf if w.end >= t_end else (w.end - t) / span
                s = min(max(min(after, before), 0.0), 1.0)
                return s * s * (3.0 - 2.0 * s)
        return 0.0

    def without(self, cut: Window) -> "ContactSchedule":
        """The schedule with the contact removed during `cut` (e.g. a foot slide, §IV-C)."""
        out = []
        for w in self.windows:
            if w.end < cut.start or w.start > cut.end:
                out.append(w)
                continue
            if w.start < cut.start:
                out.append(Window(w.start, cut.start))
            if w.end > cut.end:
                out.append(Window(cut.end, w.end))
        return ContactSchedule(self.frame, out, self.cuts + [cut])

    @classmethod
    def from_phases(cls, frame: str, t: np.ndarray, flags: np.ndarray) -> "ContactSchedule":
        """Windows from per-sample contact flags (the retargeting's phases)."""
        windows, start = [], None
        for k, on in enumerate(flags):
            if on and start is None:
                start = t[k] if k > 0 else -np.inf  # in contact from the start: and before it
            if not on and start is not None:
                windows.append(Window(start, t[k - 1]))
                start = None
        if start is not None:
            windows.append(Window(start, np.inf))  # in contact at the end: and after it
        return cls(frame, windows)


@dataclass
class Stack:
    contacts: list[ContactSchedule]
    tasks: list[TaskEntry] = field(default_factory=list)
    _grouped: dict = field(default_factory=dict, repr=False)   # active entries -> task_levels' answer

    def add(self, task, priority: float, windows=ALWAYS) -> None:
        self.tasks.append(TaskEntry(task, priority, tuple(windows)))

    def task_levels(self, t: float) -> list[tuple[float, list]]:
        """The active tasks grouped into levels by priority, highest priority first (read-only: the same
        lists while the same entries are active, the control loop asks at every step)."""
        active = tuple([e for e in self.tasks if e.active(t)])   # (a list made first: no generator to resume)
        levels = self._grouped.get(active)
        if levels is None:
            levels = []
            for e in sorted(active, key=lambda e: e.priority):
                if levels and levels[-1][0] == e.priority:
                    levels[-1][1].append(e.task)
                else:
                    levels.append((e.priority, [e.task]))
            if len(self._grouped) >= 64:
                self._grouped.clear()
            self._grouped[active] = levels
        return levels

    def schedule(self, frame: str) -> ContactSchedule:
        for c in self.contacts:
            if c.frame == frame:
                return c
        raise KeyError(f"no contact schedule for {frame!r}")

    def replace_schedule(self, schedule: ContactSchedule) -> None:
        self.contacts = [schedule if c.frame == schedule.frame else c for c in self.contacts]
