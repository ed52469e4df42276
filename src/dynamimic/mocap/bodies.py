"""`BodyTrajectories`: the world pose of every captured body at every frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


# What a capture file may hold, within physical sense (its readers refuse the rest with the line)
MAX_FRAMES = 10**6          # 2.3 h at 120 Hz
MIN_FRAME_TIME = 1e-4       # s: 10 kHz
MAX_FRAME_TIME = 1.0        # s: 1 Hz
MAX_VALUE = 1e6             # any number of the file (cm: 10 km; degrees: 2800 turns)


@dataclass
class BodyTrajectories:
    """6D poses of human bodies over time.

    Attributes:
        names: body names (e.g. "Hips", "LeftFoot", ...).
        poses: (T, B, 4, 4) homogeneous world poses in metres, Z up.
        fs: sampling rate in Hz.
        source: file it was read from (for error messages and caching).
        calibration_frame: index of the frame that shows the shared calibration posture
            (a T-pose), or None if the file has none; it is kept out of `poses`.
        calibration_poses: (B, 4, 4) poses at the calibration frame, or None.
        parents: index of each body's parent in the captured skeleton (-1 for a root), or None when
            the capture gives free rigid bodies (6D CSV).
    """

    names: list[str]
    poses: np.ndarray
    fs: float
    source: str = ""
    calibration_poses: np.ndarray | None = None
    parents: list[int] | None = None
    _index: dict[str, int] = field(init=False, repr=False)

    def __post_init__(self):
        self.poses = np.asarray(self.poses, dtype=float)
        if self.poses.ndim != 4 or self.poses.shape[1:] != (len(self.names), 4, 4):
            raise ValueError(f"poses must be (T, {len(self.names)}, 4, 4), got {self.poses.shape}")
        if not np.all(np.isfinite(self.poses)):
            raise ValueError(f"{self.source}: body poses contain NaN or inf")
        self._index = {n: i for i, n in enumerate(self.names)}

    @property
    def frames(self) -> int:
        return self.poses.shape[0]

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.frames) / self.fs

    def has(self, name: str) -> bool:
        return name in self._index

    def index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"{self.source}: no body named {name!r} (bodies: {', '.join(self.names)})") from None

    def position(self, name: str) -> np.ndarray:
        """(T, 3) world position of body `name`."""
        return self.poses[:, self.index(name), :3, 3]

    def rotation(self, name: str) -> np.ndarray:
        """(T, 3, 3) world rotation of body `name`."""
        return self.poses[:, self.index(name), :3, :3]

    def transformed(self, T_world: np.ndarray) -> "BodyTrajectories":
        """The same motion seen from another world frame: every pose is left-multiplied by T_world."""
        poses = np.einsum("ij,tbjk->tbik", T_world, self.poses)
        calib = None if self.calibration_poses is None else np.einsum("ij,bjk->bik", T_world, self.calibration_poses)
        return BodyTrajectories(list(self.names), poses, self.fs, self.source, calib, self.parents)
