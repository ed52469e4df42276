"""Kinematic retargeting (paper §V): calibration (eq. 29), then per-frame optimisation (eq. 20-28)."""

from .calibration import Calibration, calibrate
from .contacts import detect_contacts
from .solver import ReferenceMotion, retarget

__all__ = ["Calibration", "calibrate", "detect_contacts", "ReferenceMotion", "retarget"]
