"""Retargeting speed: frames solved per second of wall time, per shared CMU clip and the demo dance.

Run: .venv/bin/python bench/retarget.py   (writes bench/results/retarget.json)
One process, one core (the solver is single-threaded; BLAS threads are pinned to 1 below).
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from dynamimic.mocap import load_mocap  # noqa: E402
from dynamimic.mocap.demo import write_demo_dance  # noqa: E402
from dynamimic.retarget import retarget  # noqa: E402
from dynamimic.robot import load_robot  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
GMR_FPS = (35, 70)  # what GMR reports (its paper), for scale only: not measured here


def main() -> int:
    robot = load_robot(sys.argv[1] if len(sys.argv) > 1 else "talos")
    clips = sorted((REPO.parent / "shared" / "data" / "mocap").glob("*.bvh"))
    with tempfile.TemporaryDirectory() as tmp:
        clips.append(write_demo_dance(Path(tmp) / "demo_dance.bvh"))
        results = {}
        for clip in clips:
            ref, report = retarget(load_mocap(clip), robot, progress=False)
            results[clip.name] = {k: report[k] for k in ("frames", "compute_fps", "mean_iterations",
                                                          "position_error_m", "rotation_error_deg",
                                                          "max_joint_step_rad")}
            print(f"{clip.name:32s} {report['frames']:5d} frames  {report['compute_fps']:7.0f} frames/s  "
                  f"{report['mean_iterations']:.2f} GN iterations/frame  "
                  f"pos p95 {report['position_error_m']['p95'] * 100:.1f} cm")
    total_frames = sum(r["frames"] for r in results.values())
    total_time = sum(r["frames"] / r["compute_fps"] for r in results.values())
    overall = total_frames / total_time
    print(f"overall {overall:.0f} frames/s on one core for {robot.name} (aim: 1000; GMR reports {GMR_FPS[0]}-{GMR_FPS[1]})")
    out = REPO / "bench" / "results" / "retarget.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"robot": robot.name, "overall_fps": overall, "clips": results}, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
