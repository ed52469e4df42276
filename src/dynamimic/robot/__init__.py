"""Robot description: one YAML file per robot over a Pinocchio model."""

from .model import ContactSurface, MocapLink, RobotModel, available_robots, load_robot

__all__ = ["RobotModel", "ContactSurface", "MocapLink", "load_robot", "available_robots"]
