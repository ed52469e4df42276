"""One run of a scenario: validate, retarget (cached), inverse dynamics, edits, MuJoCo check, report.

With edits, the stack is run twice: first posture-only (the "baseline", which the paper analyses to
place its edits, and the "without" of every with/without figure), then with the edits, whose `auto`
windows, frequencies and phases are resolved on the reference and the baseline in between. A run
that falls (or stops being performable) is run again with the reference held back there
(control/reshape.py).
Nothing is written to the output folder before everything has been computed.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis import dynamics_metrics
from ..analysis.effects import frame_series, operational_effect, pd_filtering, reference_oscillations, slide_effect
from ..analysis.fidelity import fidelity
from ..analysis.wavelet import fit_amplitude, oscillation_windows, salient_scale, scalogram
from ..analysis.zmp import single_foot_intervals
from ..control import DynamicsOptions, ReferenceTrajectory
from ..control.edits import AXES, add_operational_edit, add_slide
from ..control.loop import Motion, default_stack
from ..control.reshape import ReshapedRun, run_reshaped
from ..control.stack import Stack, Window
from ..control.tasks import constant, keyframes, sinusoid
from ..errors import InputError
from ..io import write_json
from ..mocap import load_mocap
from ..physics.validate import validate
from ..plan import TRACKED, Plan, plan_motion
from ..retarget.cache import cached_retarget
from ..robot import load_robot
from .schema import KeyframesOffset, LoadedScenario, OperationalEdit, SinusoidOffset, check_scenario


@dataclass
class ScenarioRun:
    loaded: LoadedScenario
    robot: object
    reference: ReferenceTrajectory
    retarget_report: dict
    motion: Motion
    baseline: Motion | None
    edits: list[dict]
    reshaped: ReshapedRun                     # how the motion's run was held back (control/reshape.py)
    reshaped_baseline: ReshapedRun | None = None
    metrics: dict = field(default_factory=dict)
    replays: dict = field(default_factory=dict)   # the MuJoCo replays, by name (for the report)
    plan: Plan | None = None                      # the look-ahead the stack followed (None: the retargeting)


def _options(spec) -> DynamicsOptions:
    d = spec.dynamics
    return DynamicsOptions(dt=d.dt, friction=d.friction, torque_limits=d.torque_limits, joint_limits=d.joint_limits,
                           gate_lift_offs=not d.plan)


def base_stack(spec, robot, reference: ReferenceTrajectory) -> Stack:
    """The scenario's stack over `reference`: the plan where the scenario plans (dynamics.plan)."""
    s = spec.stack
    groups = {g: (o.priority, o.kp) for g, o in s.posture.groups.items()}
    return default_stack(robot, reference, posture_kp=s.posture.kp, swing_kp=s.swing_feet.kp,
                         balance_kp=s.balance.kp if s.balance else 0.0, feedforward=spec.dynamics.feedforward,
                         posture_priority=s.posture.priority,
                         balance_priority=s.balance.priority if s.balance else 0.0,
                         height_priority=s.balance.height_priority if s.balance else 0.0,
                         swing_priority=s.swing_feet.priority,
                         swing_orientation_priority=s.swing_feet.orientation_priority, groups=groups,
                         planned=spec.dynamics.plan)


def prepare(loaded: LoadedScenario):
    """Pass 2 of the validation: the robot, the clip, and every name and window against them."""
    spec = loaded.spec
    try:
        robot = load_robot(spec.robot)
    except InputError as e:
        if e.where != "--robot":   # (inside the robot's own file: its file and line say where)
            raise
        raise loaded.error(("robot",), e.problem) from None
    if not loaded.mocap_path.is_file():
        raise loaded.error(("mocap",), f"no such mocap file: {loaded.mocap_path}")
    bodies = load_mocap(loaded.mocap_path, bvh_scale=spec.retarget.bvh_scale)
    check_scenario(loaded, robot, (bodies.frames - 1) / bodies.fs)
    return robot, bodies


def execute(loaded: LoadedScenario, duration: float | None = None, progress: bool | None = True) -> ScenarioRun:
    spec = loaded.spec
    robot, bodies = prepare(loaded)
    clip = (bodies.frames - 1) / bodies.fs
    if duration is not None and duration > clip + 1e-9:
        raise InputError("--duration", f"{duration:g} s is longer than the clip ({clip:.2f} s)")
    reference_motion, report, hit = cached_retarget(bodies, robot, loaded.mocap_path, spec.retarget.bvh_scale)
    report = {**report, "mocap": str(loaded.mocap_path), "cached": hit}
    reference = ReferenceTrajectory(reference_motion, robot)   # the demonstration: what the metrics compare to
    options = _options(spec)
    duration = duration if duration is not None else spec.dynamics.duration
    notify = (lambda message: print(message, file=sys.stderr, flush=True)) if progress else None
    planned = None
    if spec.dynamics.plan:
        if notify:
            notify("planning the whole motion ahead (Crocoddyl)...")
        planned = plan_motion(robot, reference.reference, duration)
    followed = planned.as_reference(robot) if planned else reference_motion
    shaping = TRACKED if planned else {}
    baseline = run_reshaped(robot, followed, lambda trajectory: base_stack(spec, robot, trajectory),
                            options, duration, progress, max_runs=spec.dynamics.max_runs, notify=notify, **shaping)
    if not spec.edits:
        return ScenarioRun(loaded, robot, reference, report, baseline.motion, None, [], baseline, plan=planned)
    edits = [_resolve(loaded, i, edit, robot, reference, baseline.motion, options) for i, edit in enumerate(spec.edits)]
    # An edit entirely after the simulated span (a shortened run) is left out.
    edits = [e for e in edits if e is not None and min(w[0] for w in e["windows"]) < baseline.motion.t[-1]]

    def edited_stack(trajectory: ReferenceTrajectory) -> Stack:
        stack = base_stack(spec, robot, trajectory)
        for edit in edits:   # x_o from the trajectory followed: an edit offsets a held pose where it is held
            _apply(edit, stack, robot, trajectory)
        return stack

    # The edited run starts from the baseline's holds (and may add its own).
    edited = run_reshaped(robot, followed, edited_stack, options, duration, progress, baseline.holds,
                          max_runs=spec.dynamics.max_runs, notify=notify, **shaping)
    return ScenarioRun(loaded, robot, reference, report, edited.motion, baseline.motion, edits, edited, baseline,
                       plan=planned)


# ----- edits: resolve `auto`, then add them to the stack -----

def _resolve(loaded, i, edit, robot, reference, baseline, options) -> dict:
    at = ("edits", i)
    if isinstance(edit, OperationalEdit):
        return _resolve_operational(loaded, at, edit, robot, reference)
    if edit.window == "auto":
        window = _slide_window(loaded, at, edit, robot, baseline, options, reference.duration)
        if window is None:
            return None
    else:
        window = list(edit.window)
    return {"task": "slide", "name": edit.name, "foot": edit.foot, "windows": [window],
            "displacement": list(edit.displacement), "priority": edit.priority, "kp": edit.kp}


def _resolve_operational(loaded, at, edit: OperationalEdit, robot, reference) -> dict:
    ref = reference.reference
    joint_signal = ref.q[:, robot.joint_q_index(edit.oscillation_of)] if edit.oscillation_of else None
    if edit.window == "auto":
        found = oscillation_windows(joint_signal, ref.fs)
        if not found:
            raise loaded.error(at + ("window",), f"{edit.oscillation_of} does not oscillate anywhere in the "
                               "reference (no window found): give the window")
        windows = [[o.start, o.end] for o in found]
    else:
        windows = [list(edit.window)]
    offset = edit.offset
    resolved = {"task": "operational", "name": edit.name, "frame": edit.frame, "axes": list(edit.axes),
                "windows": windows, "priority": edit.priority, "kp": edit.kp, "ramp": edit.ramp,
                "kind": offset.kind, "oscillation_of": edit.oscillation_of}
    if isinstance(offset, SinusoidOffset):
        freqs, phases = [], []
        fid = robot.frame_id(edit.frame)
        for start, end in windows:
            f = offset.frequency
            if f == "auto":
                f = salient_scale(scalogram(joint_signal, ref.fs), start, end)[1]
            cols = (ref.t >= start) & (ref.t <= end)
            if offset.phase == "auto":  # in phase with the frame's own oscillation in x_o: it enhances it
                x_o = frame_series(robot, ref.q[cols], fid)
                phase = [fit_amplitude(ref.t[cols], x_o[:, AXES.index(a)], f)[1] for a in edit.axes]
            else:
                phase = [offset.phase] * len(edit.axes)
            freqs.append(float(f))
            phases.append([float(p) for p in phase])
        resolved.update(frequency_hz=freqs, phase_rad=phases, offset=[list(offset.amplitude)] * len(windows))
    elif isinstance(offset, KeyframesOffset):
        resolved.update(times=list(offset.times), values=[list(v) for v in offset.values],
                        offset=[[max(abs(x) for x in col) for col in zip(*offset.values)]] * len(windows))
    else:
        resolved.update(offset=[list(offset.value)] * len(windows))
    return resolved


def _slide_window(loaded, at, edit, robot, baseline, options, clip_end: float) -> list[float] | None:
    """The longest interval of the baseline where the ZMP lies in the other foot alone, less the load
    ramp at both ends (the sliding foot's load must be gone before its contact is)."""
    others = [i for i in single_foot_intervals(baseline, robot) if i.foot != edit.foot]
    if not others and baseline.t[-1] < clip_end - 0.01:
        return None   # not found in a shortened run: the edit is left out
    if not others:
        raise loaded.error(at + ("window",), f"the ZMP of the posture-only motion never lies in the other foot "
                           f"alone, so {edit.foot} cannot slide without moving it: give the window")
    best = max(others, key=lambda i: i.end - i.start)
    return [best.start + options.transition, best.end - options.transition]


def _apply(edit: dict, stack: Stack, robot, reference) -> None:
    if edit["task"] == "slide":
        start, end = edit["windows"][0]
        add_slide(stack, robot, edit["name"], edit["foot"], Window(start, end), edit["displacement"],
                  edit["priority"], edit["kp"])
        return
    offsets = []
    for w, (start, end) in enumerate(edit["windows"]):
        if edit["kind"] == "sinusoid":
            trajectory = sinusoid(edit["offset"][w], edit["frequency_hz"][w], np.array(edit["phase_rad"][w]))
        elif edit["kind"] == "keyframes":
            trajectory = keyframes(edit["times"], edit["values"])
        else:
            trajectory = constant(edit["offset"][w])
        offsets.append((Window(start, end), trajectory))
    add_operational_edit(stack, robot, reference, edit["name"], edit["frame"], edit["axes"], offsets,
                         edit["priority"], edit["kp"], edit["ramp"])


# ----- figures and files -----

def measure(run: ScenarioRun, dt: float) -> dict:
    """metrics.json: retarget, dynamics (and dynamics_baseline), validation, edits, analysis."""
    robot, motion = run.robot, run.motion
    metrics = {"retarget": run.retarget_report,
               "dynamics": dynamics_metrics(motion, robot, run.reference, motion.step_times, dt)}
    metrics["dynamics"]["reshaped"] = run.reshaped.summary()
    if run.plan is not None:
        metrics["plan"] = run.plan.info
    metrics["fidelity"] = fidelity(robot, motion, run.reference.reference, run.reshaped.summary()["held_s"])
    if run.baseline is not None:
        metrics["dynamics_baseline"] = dynamics_metrics(run.baseline, robot, run.reference,
                                                        run.baseline.step_times, dt)
        metrics["dynamics_baseline"]["reshaped"] = run.reshaped_baseline.summary()
    metrics["validation"], run.replays = validate(robot, motion, run.reference)
    baseline = run.baseline if run.baseline is not None else motion
    effects = []
    for edit in run.edits:
        effect = (slide_effect(robot, motion, edit) if edit["task"] == "slide"
                  else operational_effect(robot, run.reference, baseline, motion, edit))
        effects.append({**edit, "effect": effect})
    metrics["edits"] = effects
    oscillations = reference_oscillations(robot, run.reference.reference)
    metrics["analysis"] = {
        "oscillations": {name: [o.__dict__ for o in found] for name, found in oscillations.items() if found},
        "pd_filtering": pd_filtering(robot, run.reference, baseline, oscillations),
        "single_foot_zmp": [i.__dict__ for i in single_foot_intervals(baseline, robot)],
    }
    run.metrics = metrics
    return metrics


def write_outputs(run: ScenarioRun, out: Path) -> list[Path]:
    from ..report.html import write_report

    out.mkdir(parents=True, exist_ok=True)
    run.reference.reference.save(out / "reference.npz")
    write_json(out / "retarget.json", run.retarget_report)
    run.motion.save(out / "motion.npz")
    written = [out / "reference.npz", out / "retarget.json", out / "motion.npz"]
    if run.baseline is not None:
        (out / "baseline").mkdir(exist_ok=True)
        run.baseline.save(out / "baseline" / "motion.npz")
        written.append(out / "baseline" / "motion.npz")
    written += write_report(run, out)
    write_json(out / "metrics.json", run.metrics)
    return written + [out / "metrics.json"]
