"""The figures of the report, after the paper's (Fig. 4-8), each from real runs (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..analysis.effects import frame_series  # noqa: E402
from ..analysis.fidelity import body_errors  # noqa: E402
from ..analysis.metrics import vertex_positions  # noqa: E402
from ..analysis.wavelet import scalogram  # noqa: E402
from ..control.edits import AXES  # noqa: E402

BASELINE, EDITED, REFERENCE = "#c0392b", "#1f5fa8", "#7f8c8d"


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".partial.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


def timeline(run, path: Path) -> Path:
    """Fig. 4: when each contact and task is in the stack."""
    motion = run.motion
    rows = []
    for j, frame in enumerate(motion.contact_frames):
        rows.append((f"contact {frame}", _runs(motion.t, motion.contact_active[:, j]), "#555555"))
    rows.append(("posture (all groups)", [(motion.t[0], motion.t[-1])], "#95a5a6"))
    if run.loaded.spec.stack.balance is not None:
        rows.append(("balance (COM)", [(motion.t[0], motion.t[-1])], "#16a085"))
    for edit in run.edits:
        rows.append((f"{edit['name']} (p {edit['priority']:g})", [tuple(w) for w in edit["windows"]], EDITED))
    fig, ax = plt.subplots(figsize=(9, 0.5 * len(rows) + 1.2))
    for i, (label, spans, color) in enumerate(rows):
        ax.broken_barh([(a, b - a) for a, b in spans], (i - 0.35, 0.7), color=color)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows])
    ax.invert_yaxis()
    ax.set_xlim(motion.t[0], motion.t[-1])
    ax.set_xlabel("time (s)")
    ax.set_title("Task sequence (smaller priority numbers are solved first)")
    return _save(fig, path)


def _runs(t, mask):
    edges = np.diff(np.r_[0, mask.astype(int), 0])
    return [(t[a], t[b - 1]) for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))]


def scalogram_figure(ref, robot, joint: str, oscillations: list[dict], path: Path) -> Path:
    """Fig. 5: the scalogram of a joint of q* (a ReferenceMotion) with the salient scale of each
    oscillation window."""
    signal = ref.q[:, robot.joint_q_index(joint)]
    s = scalogram(signal, ref.fs)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, gridspec_kw={"height_ratios": [1, 2]})
    top.plot(ref.t, signal, color=REFERENCE)
    top.set_ylabel(f"{joint} (rad)")
    bottom.pcolormesh(s.t, s.frequencies, s.power, shading="auto", cmap="viridis")
    bottom.set_yscale("log")
    bottom.set_ylabel("frequency fs·fw/a (Hz)")
    bottom.set_xlabel("time (s)")
    for o in oscillations:
        bottom.plot([o["start"], o["end"]], [o["frequency"]] * 2, color="red", lw=2)
        bottom.text(o["start"], o["frequency"] * 1.08, f"a = {o['scale']:.0f}, f = {o['frequency']:.2f} Hz",
                    color="red", fontsize=9)
    top.set_title(f"Scalogram of {joint} (q*, {ref.fs:.0f} Hz, 'gaus4', |W|·√a)")
    return _save(fig, path)


def operational_figure(run, edit: dict, path: Path) -> Path:
    """Fig. 6/7: the edited frame (and the joint it follows) with and without the edit."""
    robot, motion, baseline = run.robot, run.motion, run.baseline
    fid = robot.frame_id(edit["frame"])
    ref = run.reference.reference
    panels = [(a, AXES.index(a)) for a in edit["axes"]]
    joint = edit.get("oscillation_of")
    fig, axes = plt.subplots(len(panels) + bool(joint), 1, figsize=(9, 3 * (len(panels) + bool(joint))), sharex=True,
                             squeeze=False)
    axes = axes[:, 0]
    x_ref, x_base, x_new = (frame_series(robot, q, fid) for q in (ref.q, baseline.q, motion.q))
    for ax, (name, i) in zip(axes, panels):
        ax.plot(ref.t, x_ref[:, i], ":", color=REFERENCE, label="reference x_o (q*)")
        ax.plot(baseline.t, x_base[:, i], color=BASELINE, label="posture task only")
        ax.plot(motion.t, x_new[:, i], color=EDITED, label="with the edit")
        ax.set_ylabel(f"{edit['frame']} {name}")
    if joint:
        j = robot.joint_q_index(joint)
        ax = axes[-1]
        ax.plot(ref.t, ref.q[:, j], ":", color=REFERENCE, label="q*")
        ax.plot(baseline.t, baseline.q[:, j], color=BASELINE, label="posture task only")
        ax.plot(motion.t, motion.q[:, j], color=EDITED, label="with the edit")
        ax.set_ylabel(f"{joint} (rad)")
    for ax in axes:
        for start, end in edit["windows"]:
            ax.axvspan(start, end, color=EDITED, alpha=0.08)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"Edit “{edit['name']}”")
    axes[-1].set_xlabel("time (s)")
    return _save(fig, path)


def zmp_figure(run, intervals: list[dict], path: Path) -> Path:
    """Fig. 8: the ZMP's y in the posture-only motion, the support polygon's and each foot's bounds."""
    motion = run.baseline if run.baseline is not None else run.motion
    stride = 5
    sub = motion.rows(slice(None, None, stride))
    points = vertex_positions(sub, run.robot)[..., 1]   # (T, C, np) y of the vertices
    active = sub.contact_active[:, :, None]
    lo = np.where(active, points, np.inf).min(axis=(1, 2))
    hi = np.where(active, points, -np.inf).max(axis=(1, 2))
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(sub.t, sub.zmp[:, 1], color=EDITED, label="ZMP y (posture task only)")
    ax.plot(sub.t, lo, color=BASELINE, lw=3, alpha=0.6, label="support polygon")
    ax.plot(sub.t, hi, color=BASELINE, lw=3, alpha=0.6)
    for j, frame in enumerate(motion.contact_frames):
        ax.plot(sub.t, np.where(sub.contact_active[:, j], points[:, j].min(axis=1), np.nan), "--", color=BASELINE, lw=1)
        ax.plot(sub.t, np.where(sub.contact_active[:, j], points[:, j].max(axis=1), np.nan), "--", color=BASELINE,
                lw=1, label="foot bounds" if j == 0 else None)
    for i in intervals:
        ax.axvspan(i["start"], i["end"], color="#f1c40f", alpha=0.25)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("ZMP in y; shaded: the ZMP lies in one foot's area alone")
    return _save(fig, path)


def validation_figure(run, path: Path) -> Path:
    """The MuJoCo check: base height and joint tracking error of each replay against the motion."""
    motion = run.motion
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    top.plot(motion.t, motion.q[:, 2], ":", color=REFERENCE, label="planned (inverse dynamics)")
    colors = {"reshaped": EDITED, "kinematic": BASELINE}
    labels = {"reshaped": "MuJoCo, reshaped motion", "kinematic": "MuJoCo, q* with servos only"}
    for name, replay in run.replays.items():
        color = colors.get(name, "black")
        top.plot(replay.t, replay.q[:, 2], color=color, label=labels.get(name, name))
        target = motion.q[: len(replay.t), 7:] if name == "reshaped" else None
        if target is not None:
            error = np.sqrt(np.mean((replay.q[:, 7:] - target) ** 2, axis=1))
            bottom.plot(replay.t, error, color=color, label=labels.get(name, name))
        if replay.fall_time is not None:
            top.axvline(replay.fall_time, color=color, ls="--", lw=1)
            top.text(replay.fall_time, top.get_ylim()[0], f" fell at {replay.fall_time:.2f} s", color=color, fontsize=8)
    top.set_ylabel("base height (m)")
    top.legend(loc="lower left", fontsize=8)
    top.set_title("MuJoCo check (feed-forward torques + joint servos)")
    bottom.set_ylabel("joint tracking rms (rad)")
    bottom.set_xlabel("time (s)")
    bottom.legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def fidelity_figure(run, path: Path) -> Path:
    """The mapped bodies' distance to the kinematic reference's over time (mean and largest over the
    bodies), in the world frame and relative to the root; the spans the reshaping held back shaded."""
    t, world, relative = body_errors(run.robot, run.motion, run.reference.reference)
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for ax, errors, frame in ((axes[0], world, "world frame"), (axes[1], relative, "relative to the root")):
        ax.plot(t, errors.mean(axis=1) * 100, color=EDITED, label="mean over the mapped bodies")
        ax.plot(t, errors.max(axis=1) * 100, color=EDITED, alpha=0.4, lw=0.8, label="the farthest body")
        for hold in run.reshaped.holds:
            ax.axvspan(hold.start, hold.end, color=BASELINE, alpha=0.12, lw=0)
        ax.set_ylabel(f"cm, {frame}")
        ax.grid(alpha=0.3)
    axes[0].set_title("the motion's bodies against the demonstration's" +
                      (" (shaded: held back)" if run.reshaped.holds else ""))
    axes[0].legend(loc="upper left", fontsize=8)
    axes[1].set_xlabel("t (s)")
    return _save(fig, path)


def footsteps_figure(run, path: Path) -> Path:
    """Top view of a planned run: each stance's foothold as the robot's plan puts it (solid) and where
    the human's foot stood at its middle (dashed), numbered in time order, with the root's path."""
    plan, robot = run.plan, run.robot
    fig, ax = plt.subplots(figsize=(7, 6))
    colours = ("#1f5fa8", "#c0392b", "#16a085", "#8e44ad")
    for j, contact in enumerate(robot.contacts):
        outline = np.vstack([contact.vertices, contact.vertices[:1]])
        for n, stance in enumerate(plan.contacts.stances[j]):
            human = plan.contacts.human_soles[(stance.first + stance.last) // 2][j]
            for placement, style in ((stance.foothold, "-"), (human, "--")):
                xy = (outline @ placement.rotation.T + placement.translation)[:, :2]
                ax.plot(xy[:, 0], xy[:, 1], style, color=colours[j % len(colours)], lw=1.2)
            ax.annotate(str(n + 1), stance.foothold.translation[:2], color=colours[j % len(colours)], fontsize=8)
        ax.plot([], [], "-", color=colours[j % len(colours)], label=f"{contact.frame}: planned")
        ax.plot([], [], "--", color=colours[j % len(colours)], label=f"{contact.frame}: the human's")
    ax.plot(run.motion.q[:, 0], run.motion.q[:, 1], color=REFERENCE, lw=0.8, label="the robot's root")
    ax.plot(run.reference.reference.q[:, 0], run.reference.reference.q[:, 1], ":", color=REFERENCE, lw=0.8,
            label="the reference's root")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return _save(fig, path)
