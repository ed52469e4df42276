"""Inverse dynamics with contacts and a stack of tasks (paper §II-IV): tasks -> levels -> q̈, τ, forces."""

from .inverse_dynamics import DynamicsOptions, InverseDynamics
from .loop import Motion, default_stack, run_inverse_dynamics
from .reference import ReferenceTrajectory
from .stack import ContactSchedule, Stack, Window
from .tasks import ComTask, OperationalTask, PostureTask

__all__ = ["DynamicsOptions", "InverseDynamics", "Motion", "default_stack", "run_inverse_dynamics",
           "ReferenceTrajectory", "ContactSchedule", "Stack", "Window", "ComTask", "OperationalTask", "PostureTask"]
