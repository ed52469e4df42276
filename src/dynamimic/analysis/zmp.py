"""ZMP analysis (paper §VI-C, Fig. 8): where the ZMP lies entirely in one foot's area.

There the other foot carries nothing the balance needs, so it can slide (or lift) without moving the
ZMP out of the support polygon: the paper inserts its foot slide in such an interval.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .metrics import support_margins, vertex_positions


@dataclass(frozen=True)
class SingleFootInterval:
    foot: str          # the sole whose area holds the ZMP
    start: float
    end: float
    min_margin_m: float   # smallest distance of the ZMP to that sole's edge over the interval


def foot_margins(motion, robot) -> np.ndarray:
    """(T, C): distance of the ZMP to each sole's polygon edge (positive inside; -inf while off)."""
    points = vertex_positions(motion, robot)
    out = np.full(motion.contact_active.shape, -np.inf)
    for j in range(len(motion.contact_frames)):
        on = motion.contact_active[:, j]
        sole = points[on, j, :, :2]
        out[on, j] = support_margins(motion.zmp[on, :2], sole, np.ones(sole.shape[:2], dtype=bool))
    return out


def single_foot_intervals(motion, robot, min_duration: float = 0.3, stride: int = 5) -> list[SingleFootInterval]:
    """The intervals of at least `min_duration` where the ZMP is inside one sole's polygon and outside
    the other's (checked every `stride` steps)."""
    sub = motion.rows(slice(None, None, stride))
    margins = foot_margins(sub, robot)
    intervals = []
    for j, foot in enumerate(motion.contact_frames):
        others = np.delete(margins, j, axis=1)
        alone = (margins[:, j] >= 0) & np.all(others < 0, axis=1)
        edges = np.diff(np.r_[0, alone.astype(int), 0])
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            if sub.t[b - 1] - sub.t[a] >= min_duration:
                intervals.append(SingleFootInterval(foot, float(sub.t[a]), float(sub.t[b - 1]),
                                                    float(margins[a:b, j].min())))
    return sorted(intervals, key=lambda i: i.start)
