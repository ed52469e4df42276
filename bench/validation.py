"""The MuJoCo check on every shared CMU clip: the reshaped motion (where the inverse dynamics gets
through the first seconds) and the kinematic reference alone, side by side.

    .venv/bin/python bench/validation.py [SECONDS]     # default 4 s of each clip

Prints one line per clip and run, writes bench/results/validation.json. The figures are for the notes
(which clips stay up is not a test).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from dynamimic.control import ReferenceTrajectory, default_stack, run_inverse_dynamics  # noqa: E402
from dynamimic.control.loop import DivergenceError  # noqa: E402
from dynamimic.mocap import load_mocap  # noqa: E402
from dynamimic.physics.validate import validate, validate_kinematic  # noqa: E402
from dynamimic.retarget.cache import cached_retarget  # noqa: E402
from dynamimic.robot import load_robot  # noqa: E402

CLIPS = REPO.parent / "shared" / "data" / "mocap"
KEYS = ("fell", "fall_time_s", "max_foot_slip_m", "tracking_rms_rad", "max_torque_ratio", "feedforward_share")


def line(name: str, m: dict) -> str:
    state = f"fell at {m['fall_time_s']:.2f} s" if m["fell"] else "stayed up"
    return (f"  {name:9s} {state:16s} slip {m['max_foot_slip_m'] * 1e3:7.1f} mm  tracking {m['tracking_rms_rad']:.4f} rad"
            f"  torque/limit {m['max_torque_ratio']:5.2f}  feed-forward {m['feedforward_share']:.0%}")


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 4.0
    robot = load_robot("talos")
    results = {"seconds": seconds, "clips": {}}
    for clip in sorted(CLIPS.glob("*.bvh")):
        motion_ref, _, _ = cached_retarget(load_mocap(clip), robot, clip, None)
        reference = ReferenceTrajectory(motion_ref, robot)
        entry = {}
        try:
            motion = run_inverse_dynamics(robot, reference, default_stack(robot, reference), None, seconds, progress=False)
            metrics, _ = validate(robot, motion, reference)
            entry["inverse_dynamics"] = {"completed": True, "hqp_failures": motion.hqp_failures}
        except DivergenceError as e:
            metrics = {"kinematic": validate_kinematic(robot, reference, duration=seconds)}
            entry["inverse_dynamics"] = {"completed": False, "error": str(e)}
        entry.update({name: {k: m[k] for k in KEYS} for name, m in metrics.items()})
        results["clips"][clip.name] = entry
        print(clip.name, "inverse dynamics:", "completed" if entry["inverse_dynamics"]["completed"]
              else entry["inverse_dynamics"]["error"])
        for name, m in metrics.items():
            print(line(name, m))
    out = REPO / "bench" / "results" / "validation.json"
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
