"""What the edits changed, measured on the results, and where the PD filtered the reference (§VI).

Every figure compares two real runs of the inverse dynamics: the posture-only motion ("baseline")
and the edited one, and for the filtering, the baseline against the reference q*.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.signal import find_peaks

from ..control.edits import AXES
from .wavelet import Oscillation, fit_amplitude, oscillation_windows
from .zmp import foot_margins

PD_FILTER_RATIO = 0.8   # a joint keeping less than 80 % of its oscillation amplitude was filtered


def frame_series(robot, q: np.ndarray, frame_id: int, stride: int = 1) -> np.ndarray:
    """(T, 6) position and roll-pitch-yaw of a frame along a configuration series."""
    data = robot.model.createData()
    out = np.empty((len(q[::stride]), 6))
    for k, qk in enumerate(q[::stride]):
        pin.framesForwardKinematics(robot.model, data, qk)
        M = data.oMf[frame_id]
        out[k, :3], out[k, 3:] = M.translation, pin.rpy.matrixToRpy(M.rotation)
    return out


def _plateau(t: np.ndarray, window, ramp: float) -> np.ndarray:
    start, end = window
    return (t >= start + ramp) & (t <= end - ramp)


def _peak_mean(x: np.ndarray, prominence: float) -> float:
    peaks, _ = find_peaks(x, prominence=prominence)
    return float(x[peaks].mean()) if peaks.size else float(x.max())


def operational_effect(robot, reference, baseline, motion, edit: dict) -> list[dict]:
    """Per window and axis: mean, mean of the peaks and (for a sinusoid) the amplitude at the edit's
    frequency, in x_o (the reference), the baseline and the edited motion, over the window without its
    ramps."""
    fid = robot.frame_id(edit["frame"])
    base, new = frame_series(robot, baseline.q, fid), frame_series(robot, motion.q, fid)
    # x_o on the robot's floor: the reference's frames moved as the start moved the reference (z)
    lift = motion.q[0, 2] - reference.configuration(0.0)[2]
    x_o = np.array([reference.frame_state(fid, float(t))[0] for t in motion.t]) + [0, 0, lift, 0, 0, 0]
    out = []
    for w, window in enumerate(edit["windows"]):
        cols = _plateau(motion.t, window, edit["ramp"])
        if cols.sum() < 10:
            continue
        t = motion.t[cols]
        for a, axis in enumerate(edit["axes"]):
            i = AXES.index(axis)
            b, e, r = base[cols, i], new[cols, i], x_o[cols, i]
            entry = {"window": window, "axis": axis, "requested": edit["offset"][w][a],
                     "reference_mean": float(r.mean()), "baseline_mean": float(b.mean()), "edited_mean": float(e.mean()),
                     "reference_peak_mean": _peak_mean(r, 0.005), "baseline_peak_mean": _peak_mean(b, 0.005),
                     "edited_peak_mean": _peak_mean(e, 0.005)}
            if edit.get("frequency_hz"):
                f = edit["frequency_hz"][w]
                entry["frequency_hz"] = f
                entry["reference_amplitude"] = fit_amplitude(t, r, f)[0]
                entry["baseline_amplitude"] = fit_amplitude(t, b, f)[0]
                entry["edited_amplitude"] = fit_amplitude(t, e, f)[0]
                if edit.get("oscillation_of"):
                    j = robot.joint_q_index(edit["oscillation_of"])
                    entry["joint"] = edit["oscillation_of"]
                    entry["baseline_joint_amplitude_rad"] = fit_amplitude(t, baseline.q[cols, j], f)[0]
                    entry["edited_joint_amplitude_rad"] = fit_amplitude(t, motion.q[cols, j], f)[0]
            out.append(entry)
    return out


def slide_effect(robot, motion, edit: dict) -> dict:
    """How the sliding foot moved in the window, and where the ZMP was meanwhile."""
    start, end = edit["windows"][0]
    cols = (motion.t >= start) & (motion.t <= end)
    series = frame_series(robot, motion.q[cols], robot.frame_id(edit["foot"]))
    others = [j for j, f in enumerate(motion.contact_frames) if f != edit["foot"]]
    margins = foot_margins(motion.rows(cols), robot)[:, others].max(axis=1)
    return {"displacement_m": (series[-1, :3] - series[0, :3]).tolist(),
            "requested_xy_m": list(edit["displacement"]),
            "max_height_change_m": float(np.abs(series[:, 2] - series[0, 2]).max()),
            "max_tilt_rad": float(np.abs(series[:, 3:5]).max()),
            "min_zmp_margin_in_support_foot_m": float(margins.min())}


def reference_oscillations(robot, ref) -> dict[str, list[Oscillation]]:
    """Every actuated joint's oscillation windows in q* (wavelet.oscillation_windows; empty lists kept),
    found once for a run's figures: its metrics' analysis and pd_filtering both read them."""
    return {name: oscillation_windows(ref.q[:, robot.joint_q_index(name)], ref.fs) for name in robot.actuated_joint_names}


def pd_filtering(robot, reference, baseline, oscillations: dict[str, list[Oscillation]]) -> list[dict]:
    """Joints whose oscillations (in q*: reference_oscillations) the posture-only motion kept less than
    PD_FILTER_RATIO of, each with the edit that restores it: an operational task on the joint's child
    link, a sinusoid on its most oscillating axis with the amplitude that was lost."""
    ref = reference.reference
    rows = []
    t_ref = ref.t
    for name, found in oscillations.items():
        qi = robot.joint_q_index(name)
        for osc in found:
            cols = (baseline.t >= osc.start) & (baseline.t <= osc.end)
            if cols.sum() < 10:
                continue
            kept, _ = fit_amplitude(baseline.t[cols], baseline.q[cols, qi], osc.frequency)
            ratio = kept / osc.amplitude
            if ratio >= PD_FILTER_RATIO:
                continue
            rows.append({"joint": name, "window": [osc.start, osc.end], "frequency_hz": osc.frequency,
                         "reference_amplitude_rad": osc.amplitude, "result_amplitude_rad": kept, "ratio": ratio,
                         "suggestion": _suggest(robot, ref, baseline, name, osc, t_ref)})
    return sorted(rows, key=lambda r: r["ratio"])


def _suggest(robot, ref, baseline, joint: str, osc, t_ref) -> dict:
    """The edit that gives back what the PD took: among the mapped frames that the joint moves (not a
    sole, which is in contact), the one and the axis whose oscillation at the joint's frequency lost
    the most in the baseline; a sinusoid of that lost amplitude, in phase with x_o."""
    in_ref = (t_ref >= osc.start) & (t_ref <= osc.end)
    in_res = (baseline.t >= osc.start) & (baseline.t <= osc.end)
    soles = {c.frame for c in robot.contacts}
    best = (0.0, robot.model.frames[_child_frame(robot, joint)].name, 0)
    for frame in _moved_frames(robot, joint) - soles:
        fid = robot.frame_id(frame)
        x_ref = frame_series(robot, ref.q[in_ref], fid)[:, :3]
        x_res = frame_series(robot, baseline.q[in_res], fid)[:, :3]
        for i in range(3):
            lost = (fit_amplitude(t_ref[in_ref], x_ref[:, i], osc.frequency)[0]
                    - fit_amplitude(baseline.t[in_res], x_res[:, i], osc.frequency)[0])
            if lost > best[0]:
                best = (lost, frame, i)
    lost, frame, axis = best
    if lost < 1e-3:   # no mapped frame lost a millimetre: the joint alone was filtered
        return {"dynamics": {"feedforward": True}, "why": f"no frame moved by {joint} lost 1 mm of its oscillation; "
                "adding q̈* to the posture PD restores the joint's own amplitude"}
    return {"task": "operational", "frame": frame, "axes": [AXES[axis]],
            "window": [round(osc.start, 2), round(osc.end, 2)],
            "offset": {"kind": "sinusoid", "amplitude": [round(lost, 4)], "frequency": round(osc.frequency, 2),
                       "phase": "auto"},
            "oscillation_of": joint}


def _moved_frames(robot, joint: str) -> set[str]:
    """The robot YAML's mapped frames whose chain from the root passes through `joint`."""
    model = robot.model
    jid = model.getJointId(joint)
    return {link.frame for link in robot.mocap_map if jid in model.supports[model.frames[link.frame_id].parentJoint]}


def _child_frame(robot, joint: str) -> int:
    """The body frame that the joint moves (the link right after it)."""
    model = robot.model
    jid = model.getJointId(joint)
    for i, frame in enumerate(model.frames):
        if frame.parentJoint == jid and frame.type == pin.FrameType.BODY:
            return i
    raise KeyError(f"no body frame after joint {joint}")
