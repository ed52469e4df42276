"""`dynamimic analyze`: the paper's analysis (§VI) of a run folder, without running anything again."""

from __future__ import annotations

from pathlib import Path

from ..analysis.effects import pd_filtering, reference_oscillations
from ..analysis.zmp import single_foot_intervals
from ..control import ReferenceTrajectory
from ..control.loop import Motion
from ..errors import InputError
from ..retarget.solver import ReferenceMotion
from ..robot import load_robot
from .plots import scalogram_figure


def analyze_folder(folder: Path, joints: list[str] | None, robot_name: str | None) -> tuple[dict, list[Path]]:
    """Oscillations of q* (every joint), PD filtering and ZMP intervals of the posture-only motion
    (baseline/motion.npz when the run had edits, else motion.npz), and one scalogram per joint."""
    motion_path = folder / "baseline" / "motion.npz"
    if not motion_path.is_file():
        motion_path = folder / "motion.npz"
    motion = Motion.load(motion_path)
    robot = load_robot(robot_name or motion.robot or "talos")
    reference = ReferenceTrajectory(ReferenceMotion.load(folder / "reference.npz"), robot)
    ref = reference.reference
    for joint in joints or []:
        if joint not in robot.actuated_joint_names:
            raise InputError(f"--joint {joint}", f"not a joint of {robot.name}")
    found = reference_oscillations(robot, ref)
    oscillations = {name: [o.__dict__ for o in windows] for name, windows in found.items() if windows}
    result = {"motion": str(motion_path), "oscillations": oscillations,
              "pd_filtering": pd_filtering(robot, reference, motion, found),
              "single_foot_zmp": [i.__dict__ for i in single_foot_intervals(motion, robot)]}
    plots = folder / "plots"
    plots.mkdir(exist_ok=True)
    written = []
    for joint in joints or list(oscillations):
        path = plots / f"scalogram_{joint}.png"
        scalogram_figure(ref, robot, joint, oscillations.get(joint, []), path)
        written.append(path)
    return result, written
