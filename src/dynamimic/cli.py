"""The `dynamimic` command."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import InputError


def _retarget(clip: Path, robot_name: str, out: Path, bvh_scale: float | None) -> dict:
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
    return report


def _summary(report: dict) -> str:
    pe, re_ = report["position_error_m"], report["rotation_error_deg"]
    return (f"{report['frames']} frames at {report['fs']:.0f} Hz, {report['compute_fps']:.0f} frames/s; "
            f"position error mean {pe['mean'] * 100:.1f} cm (p95 {pe['p95'] * 100:.1f}), rotation error mean "
            f"{re_['mean']:.1f} deg (p95 {re_['p95']:.1f}); joint limit violations {report['joint_limit_violations']}")


def cmd_retarget(args) -> None:
    report = _retarget(Path(args.clip), args.robot, Path(args.output), args.bvh_scale)
    print(_summary(report))
    print(f"wrote {Path(args.output) / 'reference.npz'} and {Path(args.output) / 'retarget.json'}")


def cmd_demo(args) -> None:
    from .mocap.demo import write_demo_dance

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    clip = write_demo_dance(out / "demo_dance.bvh")
    print(f"wrote the demo dance {clip}")
    report = _retarget(clip, args.robot, out, None)
    print(_summary(report))
    print(f"wrote {out / 'reference.npz'} and {out / 'retarget.json'}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dynamimic", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("retarget", help="mocap clip -> robot reference trajectory q*(t) (paper §V)")
    p.add_argument("clip", help="a .bvh file or a 6D-body .csv file")
    p.add_argument("--robot", default="talos")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.add_argument("--bvh-scale", type=float, default=None,
                   help="metres per BVH unit (default: guessed; CMU units for cgspeed skeletons)")
    p.set_defaults(func=cmd_retarget)
    p = sub.add_parser("demo", help="generate the embedded demo dance and run the pipeline on it")
    p.add_argument("--robot", default="talos")
    p.add_argument("-o", "--output", default="out/demo", help="output folder (default out/demo)")
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except InputError as e:
        print(f"dynamimic: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
