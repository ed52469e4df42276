"""Every shared CMU clip run to its end with the default stack and the reshaping (control/reshape.py).

Per clip: whether the motion completes, the holds (where the reference was held back, and why each
earlier run stopped), the HQP failures counted, the physics recomputed from the motion (dynamics
residual, normal forces, contact drift, ZMP margin), the posture error against the demonstration, and
the wall time of all the runs. Too slow for the test suite (minutes per clip: each run starts again
from t = 0), hence a benchmark. Run: .venv/bin/python bench/clips.py [clip names]. Writes
bench/results/clips.json (the clips given, merged into what is there).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from dynamimic.analysis import dynamics_metrics  # noqa: E402
from dynamimic.control import ReferenceTrajectory, default_stack  # noqa: E402
from dynamimic.control.loop import DivergenceError  # noqa: E402
from dynamimic.control.reshape import run_reshaped  # noqa: E402
from dynamimic.mocap import load_mocap  # noqa: E402
from dynamimic.retarget import retarget  # noqa: E402
from dynamimic.robot import load_robot  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
MOCAP = REPO.parent / "shared" / "data" / "mocap"
RESULTS = REPO / "bench" / "results" / "clips.json"
FIGURES = ("max_dynamics_residual", "min_normal_force", "max_contact_drift_m", "min_zmp_margin_m",
           "posture_rms_rad", "max_torque_ratio", "hqp_failures", "step_time_us_median")


def run_clip(robot, path: Path) -> dict:
    reference, _ = retarget(load_mocap(path), robot)
    start = time.perf_counter()
    try:
        run = run_reshaped(robot, reference, lambda trajectory: default_stack(robot, trajectory),
                           progress=False, notify=lambda message: print(f"  {message}", flush=True))
    except DivergenceError as e:
        return {"completed": False, "seconds": float(reference.t[-1] - reference.t[0]), "stopped_at_s": e.t,
                "error": str(e), "wall_s": time.perf_counter() - start}
    wall = time.perf_counter() - start
    motion = run.motion
    metrics = dynamics_metrics(motion, robot, ReferenceTrajectory(reference, robot), motion.step_times, 1e-3)
    reshaped = run.summary()
    return {"completed": True, "seconds": float(motion.t[-1]), **{k: metrics[k] for k in FIGURES},
            "reshaped": reshaped, "runs": len(reshaped["stopped_runs"]) + 1, "wall_s": wall}


def main(names: list[str]) -> None:
    robot = load_robot("talos")
    clips = names or sorted(p.name for p in MOCAP.glob("*.bvh"))
    for name in clips:
        print(f"{name}:", flush=True)
        figures = run_clip(robot, MOCAP / name)
        # read again before writing: clips may run in parallel processes, each merging its own
        results = json.loads(RESULTS.read_text()) if RESULTS.is_file() else {"robot": "talos", "clips": {}}
        results["clips"][name] = figures
        if figures["completed"]:
            held = figures["reshaped"]["held_s"]
            print(f"  completed {figures['seconds']:.1f} s in {figures['runs']} run(s), {figures['wall_s']:.0f} s wall; "
                  f"held back {held:.2f} s; HQP failures {figures['hqp_failures']}; residual "
                  f"{figures['max_dynamics_residual']:.1e} N.m; ZMP margin {figures['min_zmp_margin_m'] * 1e3:.1f} mm; "
                  f"posture rms {figures['posture_rms_rad']:.3f} rad", flush=True)
        else:
            print(f"  stopped at {figures['stopped_at_s']:.2f} s of {figures['seconds']:.1f} s: {figures['error']}")
        RESULTS.parent.mkdir(exist_ok=True)
        RESULTS.write_text(json.dumps(results, indent=2))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main(sys.argv[1:])
