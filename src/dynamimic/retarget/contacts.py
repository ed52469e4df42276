"""Contact phases from the human feet: a foot is on the floor when it is low and slow."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import minimum_filter1d


def _fill_short_runs(flags: np.ndarray, min_len: int) -> np.ndarray:
    """Flip runs (of either value) shorter than min_len frames, so that phases do not flicker."""
    out = flags.copy()
    for value in (False, True):  # fill short gaps first, then drop short touches
        edges = np.flatnonzero(np.diff(np.r_[-1, out.astype(int), -1]) != 0)
        for start, stop in zip(edges[:-1], edges[1:]):
            if out[start] == value and stop - start < min_len and 0 < start and stop < len(out):
                out[start:stop] = not value
    return out


def detect_contacts(foot_positions: np.ndarray, fs: float, height_margin: float = 0.05,
                    max_speed: float = 0.4, min_phase_s: float = 0.1, window_s: float = 2.0) -> np.ndarray:
    """(T, F) bool: foot f is on the floor at frame t.

    Args:
        foot_positions: (T, F, 3) world positions of the human foot bodies (Z up, metres).
        height_margin: a foot is low when it is within this of its own lowest height in the
            surrounding `window_s` (the ankle sits above the floor by a subject-dependent amount, and
            captured floors are not level: the CMU walk's stance heights drift by 3 cm a step).
        max_speed: and slow when its speed is below this (m/s, central differences).
        min_phase_s: contact or flight phases shorter than this are merged with their neighbours.
    """
    z = foot_positions[..., 2]
    window = max(3, int(round(window_s * fs)) | 1)
    low = z - minimum_filter1d(z, window, axis=0, mode="nearest") < height_margin
    speed = np.linalg.norm(np.gradient(foot_positions, 1.0 / fs, axis=0), axis=-1)
    flags = low & (speed < max_speed)
    min_len = max(1, int(round(min_phase_s * fs)))
    return np.stack([_fill_short_runs(flags[:, f], min_len) for f in range(flags.shape[1])], axis=1)
