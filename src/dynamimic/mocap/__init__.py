"""Mocap readers. Each yields `BodyTrajectories`; nothing here knows about robots."""

from .bodies import BodyTrajectories
from .bvh import read_bvh
from .csv6d import read_csv6d, write_csv6d
from .loader import load_mocap

__all__ = ["BodyTrajectories", "read_bvh", "read_csv6d", "write_csv6d", "load_mocap"]
