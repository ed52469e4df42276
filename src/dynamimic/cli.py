"""The `dynamimic` command."""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import traceback
from importlib.metadata import version
from pathlib import Path

from .errors import InputError
from .io import check_output_folder, run_folder


def _retarget(clip: Path, robot_name: str, out: Path, bvh_scale: float | None):
    """Retarget and write DIR/reference.npz and DIR/retarget.json; returns (reference, report)."""
    from .io import write_json
    from .mocap import load_mocap
    from .retarget import retarget
    from .robot import load_robot

    robot = load_robot(robot_name)
    bodies = load_mocap(clip, bvh_scale=bvh_scale)
    reference, report = retarget(bodies, robot)
    out.mkdir(parents=True, exist_ok=True)
    report["mocap"] = str(clip)
    reference.save(out / "reference.npz")
    write_json(out / "retarget.json", report)
    return reference, report


def _summary(report: dict) -> str:
    pe, re_ = report["position_error_m"], report["rotation_error_deg"]
    return (f"{report['frames']} frames at {report['fs']:.0f} Hz, {report['compute_fps']:.0f} frames/s; "
            f"position error mean {pe['mean'] * 100:.1f} cm (p95 {pe['p95'] * 100:.1f}), rotation error mean "
            f"{re_['mean']:.1f} deg (p95 {re_['p95']:.1f}); joint limit violations {report['joint_limit_violations']}")


def cmd_retarget(args) -> None:
    out = check_output_folder(Path(args.output))
    with run_folder(out) as staging:
        _, report = _retarget(Path(args.clip), args.robot, staging, args.bvh_scale)
    print(_summary(report))
    print(f"wrote {Path(args.output) / 'reference.npz'} and {Path(args.output) / 'retarget.json'}")


def _dynamics_summary(m: dict) -> str:
    return (f"{m['steps']} steps of {m['dt'] * 1e3:g} ms, {m['step_time_us_median']:.0f} us/step (real-time x"
            f"{m['realtime_factor']:.2f}); dynamics residual {m['max_dynamics_residual']:.1e} N.m, min normal force "
            f"{m['min_normal_force']:.1e} N, contact drift {m['max_contact_drift_m'] * 1e3:.2f} mm, ZMP margin "
            f"{m['min_zmp_margin_m'] * 1e3:.1f} mm, posture rms {m['posture_rms_rad']:.3f} rad, "
            f"HQP failures {m['hqp_failures']}" + _holds_summary(m.get("reshaped", {}).get("holds", [])))


def _holds_summary(holds: list[dict]) -> str:
    if not holds:
        return ""
    spans = ", ".join(f"[{h['start_s']:.2f}, {h['end_s']:.2f}] s ({h['share']:.0%})" for h in holds)
    return f"\nthe robot could not follow the reference everywhere: held back over {spans}"


def _validation_summary(validation: dict) -> str:
    lines = []
    for name, m in validation.items():
        state = f"fell at {m['fall_time_s']:.2f} s ({m['fall_reason']})" if m["fell"] else "stayed up"
        lines.append(f"MuJoCo, {name}: {state}; foot slip {m['max_foot_slip_m'] * 1e3:.1f} mm, tracking rms "
                     f"{m['tracking_rms_rad']:.4f} rad, torque/limit {m['max_torque_ratio']:.2f}, "
                     f"feed-forward share {m['feedforward_share']:.0%}")
    return "\n".join(lines)


def _scenario_from_options(args):
    """`run --mocap CLIP` with options: a scenario without edits, built in memory."""
    from .scenario.schema import DynamicsSpec, LoadedScenario, PostureSpec, RetargetSpec, Scenario, StackSpec

    clip = Path(args.mocap).resolve()
    spec = Scenario(mocap=str(clip), robot=args.robot,
                    retarget=RetargetSpec(bvh_scale=args.bvh_scale),
                    dynamics=DynamicsSpec(dt=args.dt, friction=not args.no_friction,
                                          torque_limits=not args.no_torque_limits,
                                          joint_limits=not args.no_joint_limits, feedforward=args.feedforward,
                                          plan=args.plan,
                                          **({} if args.max_runs is None else {"max_runs": args.max_runs})),
                    stack=StackSpec(posture=PostureSpec(kp=args.posture_kp)))
    return LoadedScenario(spec, Path(f"--mocap {clip.name}"), {})


def _run_scenario(loaded, out: Path, duration: float | None) -> None:
    from .scenario.run import execute, measure, write_outputs

    with run_folder(out) as staging:   # (locked, staged: `out` changes only once everything is written)
        run = execute(loaded, duration, progress=True)   # validates every input before computing
        cached = " (retargeting from the cache)" if run.retarget_report.get("cached") else ""
        print(_summary(run.retarget_report) + cached)
        metrics = measure(run, loaded.spec.dynamics.dt)
        print(_dynamics_summary(metrics["dynamics"]))
        for edit in run.edits:
            windows = ", ".join(f"[{a:.2f}, {b:.2f}]" for a, b in edit["windows"])
            freq = f" at {', '.join(f'{f:.2f}' for f in edit['frequency_hz'])} Hz" if edit.get("frequency_hz") else ""
            print(f"edit {edit['name']!r}: {windows} s{freq}")
        print(_validation_summary(metrics["validation"]))
        written = write_outputs(run, staging)
    print(f"wrote {', '.join(p.name for p in written if p.parent == staging)} and plots/ in {out}")


def cmd_run(args) -> None:
    from .scenario import read_scenario

    if (args.scenario is None) == (args.mocap is None):
        raise InputError("run", "give a scenario file (dynamimic run SCENARIO.yaml) or --mocap CLIP, not both")
    if args.scenario is not None:
        loaded = read_scenario(Path(args.scenario))
    else:
        if not Path(args.mocap).is_file():
            raise InputError(str(args.mocap), "mocap file not found")
        loaded = _scenario_from_options(args)
    _run_scenario(loaded, check_output_folder(Path(args.output)), args.duration)


def cmd_demo(args) -> None:
    from importlib.resources import files

    from .mocap.demo import write_demo_dance
    from .scenario import read_scenario

    out = check_output_folder(Path(args.output))
    out.mkdir(parents=True, exist_ok=True)
    clip = write_demo_dance(out / "demo_dance.bvh")
    scenario = out / "scenario.yaml"
    scenario.write_text(files("dynamimic.scenario").joinpath("demo.yaml").read_text())
    print(f"wrote the demo dance {clip} and its scenario {scenario} (edit it and `dynamimic run` it)")
    _run_scenario(read_scenario(scenario), out, args.duration)


def _saved_motion(motion_path: str, robot_name: str | None):
    """(robot, motion, reference trajectory or None) from DIR/motion.npz and DIR/reference.npz."""
    from .control import ReferenceTrajectory
    from .control.loop import Motion
    from .retarget.solver import ReferenceMotion
    from .robot import load_robot

    path = Path(motion_path)
    motion = Motion.load(path)
    robot = load_robot(robot_name or motion.robot or "talos")
    if motion.joint_names != robot.actuated_joint_names:
        raise InputError(f"{path}: joint_names", f"the joints of robot {robot.name!r} were expected (pass --robot)")
    reference_path = path.parent / "reference.npz"
    reference = ReferenceTrajectory(ReferenceMotion.load(reference_path), robot) if reference_path.is_file() else None
    return robot, motion, reference


def cmd_validate(args) -> None:
    from .io import write_json
    from .physics.validate import validate

    path = Path(args.motion)
    robot, motion, reference = _saved_motion(args.motion, args.robot)
    validation, _ = validate(robot, motion, reference)
    print(_validation_summary(validation))
    if reference is None:
        print(f"(no {path.parent / 'reference.npz'}: the kinematic replay is left out)")
    write_json(path.parent / "validation.json", validation)
    print(f"wrote {path.parent / 'validation.json'}")


def cmd_video(args) -> None:
    from .physics.video import check_output, render_video

    robot, motion, reference = _saved_motion(args.motion, args.robot)
    out = check_output(Path(args.output) if args.output else Path(args.motion).with_suffix(".mp4"))
    render_video(robot, motion, out, reference, fps=args.fps)
    print(f"wrote {out}")


def cmd_analyze(args) -> None:
    """The paper's analysis on a run folder: oscillation windows and salient frequencies of q*, where
    the PD filtered them, the single-foot ZMP intervals; analysis.json and a scalogram per joint."""
    from .io import write_json
    from .report.analysis import analyze_folder

    folder = Path(args.folder)
    result, written = analyze_folder(folder, args.joint, args.robot)
    for joint, windows in result["oscillations"].items():
        for o in windows:
            print(f"{joint}: oscillates in [{o['start']:.2f}, {o['end']:.2f}] s, salient scale a = {o['scale']:.1f}, "
                  f"f = {o['frequency']:.2f} Hz, amplitude {o['amplitude']:.3f} rad")
    for r in result["pd_filtering"]:
        print(f"filtered by the PD: {r['joint']} keeps {r['ratio']:.0%} of its {r['frequency_hz']:.2f} Hz oscillation "
              f"in [{r['window'][0]:.2f}, {r['window'][1]:.2f}] s; suggested edit: {r['suggestion']}")
    for i in result["single_foot_zmp"]:
        print(f"ZMP in {i['foot']} alone: [{i['start']:.2f}, {i['end']:.2f}] s")
    write_json(folder / "analysis.json", result)
    print(f"wrote {folder / 'analysis.json'} and {', '.join(str(p) for p in written)}")


def _number(low: float, high: float, unit: str = ""):
    """An argparse type: a finite number in (low, high]."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not low < value <= high:   # (False for NaN)
            raise argparse.ArgumentTypeError(f"expected a number in ({low:g}, {high:g}]{' ' + unit if unit else ''}, "
                                             f"got {text!r}")
        return value
    return parse


POSITIVE = _number(0.0, 1e9)   # (finite: 1e9 bounds gains, scales and durations far beyond any use)


def _positive_int(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {text!r}")
    return int(text)


def _bounded_int(low: int, high: int):
    def parse(text: str) -> int:
        if not text.isdigit() or not low <= int(text) <= high:
            raise argparse.ArgumentTypeError(f"expected a whole number from {low} to {high}, got {text!r}")
        return int(text)
    return parse


def _dynamics_arguments(p) -> None:
    p.add_argument("--robot", default="talos", help=_robot_help())
    p.add_argument("--dt", type=_number(0.0, 0.01, "s"), default=1e-3, help="control period, s (default 0.001)")
    p.add_argument("--duration", type=POSITIVE, default=None,
                   help="simulate only the first seconds (also with a scenario file)")
    p.add_argument("--posture-kp", type=POSITIVE, default=100.0, help="posture gain λp, 1/s² (λv = 2√λp)")
    p.add_argument("--feedforward", action="store_true", help="add q̈* to the posture PD (eq. 17 has none)")
    p.add_argument("--no-friction", action="store_true", help="leave tangential forces free, as the paper")
    p.add_argument("--no-torque-limits", action="store_true", help="no bound on the joint torques")
    p.add_argument("--no-joint-limits", action="store_true", help="no position/velocity limits on q̈")
    p.add_argument("--plan", action="store_true",
                   help="with --mocap: plan the whole motion ahead (Crocoddyl) and have the 1 kHz stack track the plan "
                        "(a scenario's dynamics.plan)")
    p.add_argument("--max-runs", type=_positive_int, default=None,
                   help="with --mocap: the reshaping's runs at most, each from t = 0, before a fall is the answer "
                        "(a scenario file's dynamics.max_runs, whose default it keeps)")


def _robot_help() -> str:
    from .robot.model import available_robots

    return f"a robot of the package ({', '.join(available_robots())}) or a robot YAML file (default talos)"


EXIT_STATUSES = ("exit status: 0 done; 2 bad input (one line names the file, line or field); 3 no motion the "
                 "robot can perform; 4 no OpenGL context for a video; 130 interrupted; 1 a bug (the line names "
                 "the log file with its traceback)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dynamimic", description=__doc__, epilog=EXIT_STATUSES)
    parser.add_argument("--version", action="version", version=f"dynamimic {version('dynamimic')}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("retarget", help="mocap clip -> robot reference trajectory q*(t) (paper §V)")
    p.add_argument("clip", help="a .bvh file or a 6D-body .csv file")
    p.add_argument("--robot", default="talos", help=_robot_help())
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--bvh-scale", type=POSITIVE, default=None,
                   help="metres per BVH unit (default: guessed; CMU units for cgspeed skeletons)")
    p.set_defaults(func=cmd_retarget)
    p = sub.add_parser("run", help="a scenario file, or a mocap clip with the default stack: retargeting, "
                                   "inverse dynamics at 1 kHz, MuJoCo check, report (paper §II-VI)")
    p.add_argument("scenario", nargs="?", default=None, help="a scenario YAML file (see docs/reference.md)")
    p.add_argument("--mocap", default=None, help="a .bvh or 6D-body .csv clip, run with the default stack")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--bvh-scale", type=POSITIVE, default=None, help="metres per BVH unit (default: guessed)")
    _dynamics_arguments(p)
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("demo", help="the embedded demo dance with the paper's three edits")
    p.add_argument("-o", "--output", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--duration", type=POSITIVE, default=None, help="simulate only the first seconds")
    p.set_defaults(func=cmd_demo)
    p = sub.add_parser("analyze", help="frequency, PD-filtering and ZMP analysis of a run folder (paper §VI)")
    p.add_argument("folder", help="a folder written by run or demo (reference.npz, motion.npz)")
    p.add_argument("--joint", action="append", default=None,
                   help="joint(s) to draw a scalogram of (default: those that oscillate)")
    p.add_argument("--robot", default=None, help="default: the robot named in motion.npz")
    p.set_defaults(func=cmd_analyze)
    p = sub.add_parser("validate", help="replay DIR/motion.npz in MuJoCo; writes DIR/validation.json")
    p.add_argument("motion", help="a motion.npz written by run or demo")
    p.add_argument("--robot", default=None, help="default: the robot named in motion.npz")
    p.set_defaults(func=cmd_validate)
    p = sub.add_parser("video", help="render DIR/motion.npz to an MP4 with MuJoCo (MUJOCO_GL=egl off-screen)")
    p.add_argument("motion", help="a motion.npz written by run or demo")
    p.add_argument("-o", "--output", default=None, help="the .mp4 to write (default: beside motion.npz)")
    p.add_argument("--robot", default=None, help="default: the robot named in motion.npz")
    p.add_argument("--fps", type=_bounded_int(1, 240), default=30, help="frames per second of the video (1-240)")
    p.set_defaults(func=cmd_video)
    return parser


def main(argv: list[str] | None = None) -> int:
    """The command's exit status: 0 done, 2 bad input, 3 no motion the robot can perform, 4 no OpenGL
    for a video, 130 interrupted, 1 a bug (its traceback in a log file)."""
    args = build_parser().parse_args(argv)
    try:
        return _dispatch(args)
    except KeyboardInterrupt:
        print("dynamimic: interrupted; the output folder is left as it was", file=sys.stderr)
        return 130
    except Exception as e:   # (a bug: one line here, the traceback in a file)
        log = Path(tempfile.gettempdir()) / f"dynamimic-error-{os.getpid()}.log"
        log.write_text(traceback.format_exc())
        print(f"dynamimic: internal error ({type(e).__name__}: {e}); this is a bug: please report it with "
              f"{log}, which holds the traceback", file=sys.stderr)
        return 1


def _dispatch(args) -> int:
    from .control.loop import DivergenceError
    from .physics.video import RenderingUnavailable
    from .plan import PlanError

    try:
        args.func(args)
    except InputError as e:
        print(f"dynamimic: error: {e}", file=sys.stderr)
        return 2
    except (DivergenceError, PlanError) as e:
        print(f"dynamimic: error: {e}; no motion.npz written", file=sys.stderr)
        return 3
    except RenderingUnavailable as e:
        print(f"dynamimic: error: {e}", file=sys.stderr)
        return 4
    return 0


if __name__ == "__main__":
    sys.exit(main())
