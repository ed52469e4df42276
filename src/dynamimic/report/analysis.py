"""`dynamimic analyze`: the paper's analysis (§VI) of a run folder, without running anything again."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..analysis.effects import pd_filtering  # noqa: E402
from ..analysis.wavelet import oscillation_windows, scalogram  # noqa: E402
from ..analysis.zmp import single_foot_intervals  # noqa: E402
from ..control import ReferenceTrajectory  # noqa: E402
from ..control.loop import Motion  # noqa: E402
from ..errors import InputError  # noqa: E402
from ..retarget.solver import ReferenceMotion  # noqa: E402
from ..robot import load_robot  # noqa: E402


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
    oscillations = {}
    for name in robot.actuated_joint_names:
        found = oscillation_windows(ref.q[:, robot.joint_q_index(name)], ref.fs)
        if found:
            oscillations[name] = [o.__dict__ for o in found]
    result = {"motion": str(motion_path), "oscillations": oscillations,
              "pd_filtering": pd_filtering(robot, reference, motion, ref.fs),
              "single_foot_zmp": [i.__dict__ for i in single_foot_intervals(motion, robot)]}
    plots = folder / "plots"
    plots.mkdir(exist_ok=True)
    written = []
    for joint in joints or list(oscillations):
        path = plots / f"scalogram_{joint}.png"
        _scalogram_plot(ref, robot.joint_q_index(joint), joint, oscillations.get(joint, []), path)
        written.append(path)
    return result, written


def _scalogram_plot(ref, qi, joint, windows, path: Path) -> None:
    s = scalogram(ref.q[:, qi], ref.fs)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.pcolormesh(s.t, s.frequencies, s.power, shading="auto", cmap="viridis")
    ax.set_yscale("log")
    for o in windows:
        ax.plot([o["start"], o["end"]], [o["frequency"]] * 2, color="red", lw=2)
    ax.set_title(f"{joint}: scalogram ('gaus4', |W|·√a)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("f = fs·fw/a (Hz)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
