"""The look-ahead (dynamimic.plan) on every shared CMU clip and the demo dance, against the reactive path.

Per clip, in a process of its own (so that its peak memory is its own): the plan of the whole clip
(wall time, peak resident memory, BoxFDDP iterations, µs per knot per iteration, the answer's
violations), the 1 kHz stack tracking it (holds, HQP failures, τ against the URDF limits), the MuJoCo
check, and the fidelity (the mapped bodies against the kinematic reference, world and root-relative);
then the same clip on the reactive path (no plan: the stack follows the retargeting, held back where
it falls), whose fidelity and holds are the peer's figures. Plan and reactive alternate clip by clip.
Run: .venv/bin/python bench/plan.py [clip names]. Writes bench/results/plan.json (the clips given,
merged into what is there).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from step import machine  # noqa: E402  (bench/ is the script's folder, on sys.path)

REPO = Path(__file__).resolve().parents[1]
MOCAP = REPO.parent / "shared" / "data" / "mocap"
RESULTS = REPO / "bench" / "results" / "plan.json"


def one(clip: str, planned: bool) -> dict:
    import resource

    from dynamimic.analysis import dynamics_metrics
    from dynamimic.analysis.fidelity import fidelity
    from dynamimic.control import DynamicsOptions, ReferenceTrajectory, default_stack
    from dynamimic.control.loop import DivergenceError
    from dynamimic.control.reshape import run_reshaped
    from dynamimic.mocap import load_mocap
    from dynamimic.mocap.demo import write_demo_dance
    from dynamimic.physics.validate import validate
    from dynamimic.plan import TRACKED, PlanError, plan_motion
    from dynamimic.retarget import retarget
    from dynamimic.robot import load_robot

    robot = load_robot("talos")
    path = write_demo_dance(Path("/tmp") / "bench_demo_dance.bvh") if clip == "demo" else MOCAP / clip
    retargeted, _ = retarget(load_mocap(path), robot)
    kinematic = ReferenceTrajectory(retargeted, robot)
    out: dict = {"seconds": round(float(kinematic.duration), 3)}
    start = time.perf_counter()
    followed, shaping = retargeted, {}
    if planned:
        try:
            plan = plan_motion(robot, kinematic.reference)
        except PlanError as e:
            return {**out, "completed": False, "stage": "plan", "error": str(e),
                    "wall_s": round(time.perf_counter() - start, 2),
                    "peak_memory_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}
        out["plan"] = {k: plan.info[k] for k in ("wall_s", "peak_memory_mb", "iterations", "converged",
                                                  "us_per_knot_iteration", "violations")}
        out["plan"]["contact_changes"] = len(plan.info["contact_changes"])
        followed, shaping = plan.as_reference(robot), TRACKED
    try:
        run = run_reshaped(robot, followed, lambda tr: default_stack(robot, tr, planned=planned),
                           DynamicsOptions(gate_lift_offs=not planned), progress=False, **shaping)
    except DivergenceError as e:
        return {**out, "completed": False, "stage": "stack", "error": str(e),
                "wall_s": round(time.perf_counter() - start, 2)}
    motion = run.motion
    metrics = dynamics_metrics(motion, robot, kinematic, motion.step_times, 1e-3)
    validation, _ = validate(robot, motion, kinematic)
    held = run.summary()["held_s"]
    return {**out, "completed": True, "wall_s": round(time.perf_counter() - start, 2), "held_s": held,
            "runs": len(run.stops) + 1, "hqp_failures": motion.hqp_failures,
            "max_torque_ratio": metrics["max_torque_ratio"], "max_dynamics_residual": metrics["max_dynamics_residual"],
            "mujoco": {k: validation["reshaped"][k] for k in ("fell", "fall_time_s", "fall_reason", "max_foot_slip_m",
                                                              "max_torque_ratio")},
            "fidelity": fidelity(robot, motion, kinematic.reference, held)}


def main(names: list[str]) -> None:
    clips = names or ["demo", *sorted(p.name for p in MOCAP.glob("*.bvh"))]
    results = json.loads(RESULTS.read_text()) if RESULTS.is_file() else {"clips": {}}
    results["machine"] = machine()
    for i, clip in enumerate(clips):
        figures = {}
        for planned in ([True, False] if i % 2 == 0 else [False, True]):   # alternated sides
            side = "plan" if planned else "reactive"
            done = subprocess.run([sys.executable, __file__, "--one", clip, side], capture_output=True, text=True)
            if done.returncode != 0:
                figures[side] = {"completed": False, "stage": "crashed", "error": done.stderr[-2000:]}
            else:
                figures[side] = json.loads(done.stdout.strip().splitlines()[-1])
            f = figures[side]
            line = (f"held {f['held_s']:.2f} s, fidelity world mean {f['fidelity']['world']['mean_m'] * 100:.1f} cm "
                    f"p95 {f['fidelity']['world']['p95_m'] * 100:.1f}, root-relative mean "
                    f"{f['fidelity']['root_relative']['mean_m'] * 100:.1f} cm; MuJoCo "
                    f"{'fell' if f['mujoco']['fell'] else 'up'}, slip {f['mujoco']['max_foot_slip_m'] * 1e3:.1f} mm"
                    if f.get("completed") else f"stopped ({f.get('stage')}): {f.get('error', '')[:300]}")
            plan = f.get("plan")
            if plan:
                line += (f"; plan {plan['wall_s']:.0f} s, {plan['peak_memory_mb']:.0f} MB, {plan['iterations']} "
                         f"iterations, {plan['us_per_knot_iteration']:.0f} us/knot/iteration")
            print(f"{clip} [{side}]: {line}", flush=True)
        results["clips"][clip] = figures
        RESULTS.parent.mkdir(exist_ok=True)
        RESULTS.write_text(json.dumps(results, indent=2))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--one":
        print(json.dumps(one(sys.argv[2], sys.argv[3] == "plan")))
    else:
        main(sys.argv[1:])
