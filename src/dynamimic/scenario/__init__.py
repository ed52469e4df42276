"""Scenario files: a whole run described once (mocap, robot, options, stack, timeline of edits)."""

from .schema import LoadedScenario, Scenario, read_scenario

__all__ = ["LoadedScenario", "Scenario", "read_scenario"]
