"""Time of one inverse-dynamics control step (dynamics terms + HQP), beside TSID, in one run.

1. standing: Talos in half_sitting, both soles in contact, dynamimic's default stack (dynamics ≺
   contacts ≺ contact forces ≺ limits ≺ balance ≺ posture ≺ rest, strict) against TSID 1.7.1 on the same
   robot, contacts (same vertices, μ) and tasks (COM + posture, weighted), both integrated 2 s at 1 kHz,
   alternated 3 times (each side's fastest round is kept: see standing_side_by_side);
2. the demo dance and a shared CMU clip (cmu_05_02_dance), the first seconds of each: median / p95 step
   time and the real-time factor of the whole loop (or where the motion diverged);
3. for each of our runs, the median time of the step's parts: Pinocchio's terms, building the levels,
   the HQP; and the HQP's mean time per step split into daqp, the factorisations, the rest of the
   compiled cascade, and the Python around it, then by level (by name; the levels solved jointly with
   the dynamics count as it) and its least-norm step. The parts come from a second run of the same motion,
   timed by wrappers (StepParts), which cost the step ~20 µs: the step times and real-time factors
   above are from runs without them.

TSID runs in its own environment (.venv-tsid, made by bench/setup_tsid.sh); without it the TSID
column says so. Run: .venv/bin/python bench/step.py. Writes bench/results/step.json.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from dynamimic.control import ReferenceTrajectory, default_stack, run_inverse_dynamics  # noqa: E402
from dynamimic.control.inverse_dynamics import InverseDynamics  # noqa: E402
from dynamimic.control.loop import DivergenceError  # noqa: E402
from dynamimic.hqp import WorkingSetSolver, cascade  # noqa: E402
from dynamimic.control.reference import standing_reference  # noqa: E402
from dynamimic.mocap import load_mocap  # noqa: E402
from dynamimic.mocap.demo import write_demo_dance  # noqa: E402
from dynamimic.retarget import retarget  # noqa: E402
from dynamimic.retarget.solver import ReferenceMotion  # noqa: E402
from dynamimic.robot import load_robot  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TSID_PYTHON = REPO / ".venv-tsid" / "bin" / "python"
CLIP = REPO.parent / "shared" / "data" / "mocap" / "cmu_05_02_dance.bvh"
CLIP_SECONDS = 4.0
STANDING_SECONDS = 2.0
STANDING_ROUNDS = 3
POSTURE_KP = 100.0


def machine() -> dict:
    """The CPU the figures were measured on (they differ by a third between the machines this project has
    run on: the standing step took 348 us on one, 181 us on an AMD EPYC of 2 cores)."""
    out = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count()}
    try:
        out["cpu"] = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                          if line.startswith("model name"))
        out["l2_cache"] = Path("/sys/devices/system/cpu/cpu0/cache/index2/size").read_text().strip()
    except (OSError, StopIteration):
        pass
    return out


def stats(times_s) -> dict:
    us = np.asarray(times_s) * 1e6
    return {"median_us": float(np.median(us)), "p95_us": float(np.percentile(us, 95)), "steps": int(us.size)}


class StepParts:
    """Times of the parts of every control step, by wrapping their methods for one run: Pinocchio's terms
    (InverseDynamics.update), building the levels (.levels), the HQP (WorkingSetSolver.solve); and inside
    the HQP, the compiled cascade's time (hqp._cascade's solve and screened_solve) split into daqp, the factorisations (QR,
    Cholesky, reflectors: the cascade's own timers) and the rest of it, the remainder being Python
    (screening, level checks)."""

    PARTS = {"pinocchio": (InverseDynamics, "update"), "levels": (InverseDynamics, "levels"),
             "hqp": (WorkingSetSolver, "solve")}
    COMPILED = ("solve", "screened_solve")

    def __enter__(self) -> "StepParts":
        self.times = {name: [] for name in self.PARTS}
        self.compiled = 0.0   # seconds in the compiled cascade, summed over the control steps' HQP solves
        self.native = {"daqp": 0.0, "factorisations": 0.0}
        self.by_level: dict[str, float] = {}   # seconds per level name, summed over the steps' HQP solves
        self._in_hqp = False
        self._real = {(cls, attr): getattr(cls, attr) for cls, attr in self.PARTS.values()}
        for name, (cls, attr) in self.PARTS.items():
            setattr(cls, attr, self._timed(self._real[cls, attr], self.times[name].append, name == "hqp"))
        for attr in self.COMPILED:
            self._real[cascade._cascade, attr] = getattr(cascade._cascade, attr)
            setattr(cascade._cascade, attr, self._timed(self._real[cascade._cascade, attr], self._add_compiled))
        return self

    def _add_compiled(self, seconds: float) -> None:
        if self._in_hqp:   # only the solves of the control steps (not the start's balancing)
            self.compiled += seconds

    def _timed(self, real, record, marks_hqp: bool = False):
        def timed(*args, **kwargs):
            if marks_hqp:
                self._in_hqp = True
                before = cascade._cascade.timing()
            start = time.perf_counter()
            try:
                return real(*args, **kwargs)
            finally:
                record(time.perf_counter() - start)
                if marks_hqp:
                    self._in_hqp = False
                    for name, seconds in cascade._cascade.timing().items():
                        self.native[name] += seconds - before[name]
                    self._add_levels(args[1])
        return timed

    def _add_levels(self, levels) -> None:
        """The last solve's time per level (WorkingSetSolver.solve(self, levels, n)) added by name."""
        per_level, least_norm = cascade._cascade.last_level_times()
        for level, seconds in zip(levels, per_level):
            self.by_level[level.name] = self.by_level.get(level.name, 0.0) + seconds
        self.by_level["(least norm)"] = self.by_level.get("(least norm)", 0.0) + least_norm

    def __exit__(self, *exc) -> None:
        for (owner, attr), real in self._real.items():
            setattr(owner, attr, real)

    def medians_us(self) -> dict:
        return {name: float(np.median(t) * 1e6) for name, t in self.times.items()}

    def hqp_split_mean_us(self) -> dict:
        """Per step, on average: daqp, the factorisations, the rest of the compiled cascade, and Python."""
        steps = len(self.times["hqp"])
        split = {name: seconds / steps * 1e6 for name, seconds in self.native.items()}
        split["compiled_other"] = self.compiled / steps * 1e6 - sum(split.values())
        split["python"] = float(np.sum(self.times["hqp"]) - self.compiled) / steps * 1e6
        return split

    def hqp_levels_mean_us(self) -> dict:
        """Per step, on average, the compiled cascade's time in each level (by name), most first."""
        steps = len(self.times["hqp"])
        return {name: seconds / steps * 1e6 for name, seconds in sorted(self.by_level.items(), key=lambda e: -e[1])}


def ours(robot, reference: ReferenceMotion, seconds: float) -> tuple[dict, float]:
    """Our run's step times and real-time factor, then the same run again for its parts (StepParts)."""
    motion, wall = _run(robot, reference, seconds)
    out = stats(motion.step_times)
    out["realtime_factor"] = float(motion.t[-1] / wall)
    out["hqp_failures"] = int(motion.hqp_failures)
    with StepParts() as parts:
        _run(robot, reference, seconds)
    out["parts_median_us"] = parts.medians_us()
    out["hqp_split_mean_us"] = parts.hqp_split_mean_us()
    out["hqp_levels_mean_us"] = parts.hqp_levels_mean_us()
    return out, float(np.abs(motion.q[-1, 2] - motion.q[0, 2]))


def _run(robot, reference: ReferenceMotion, seconds: float):
    traj = ReferenceTrajectory(reference, robot)
    start = time.perf_counter()
    motion = run_inverse_dynamics(robot, traj, default_stack(robot, traj, posture_kp=POSTURE_KP),
                                  duration=seconds, progress=False)
    return motion, time.perf_counter() - start


def parts_line(result: dict) -> str:
    split = ", ".join(f"{k} {v:.0f}" for k, v in result["hqp_split_mean_us"].items())
    levels = ", ".join(f"{k} {v:.0f}" for k, v in result["hqp_levels_mean_us"].items() if v >= 0.5)
    return ("  parts (median us): " + ", ".join(f"{k} {v:.0f}" for k, v in result["parts_median_us"].items())
            + f"\n  HQP per step (mean us): {split}\n  HQP by level (mean us): {levels}")


def tsid_standing(robot, steps: int) -> dict:
    if not TSID_PYTHON.exists():
        return {"available": False, "why": "no .venv-tsid: run bench/setup_tsid.sh"}
    args = {"steps": steps, "mu": robot.friction, "vertices": robot.contacts[0].vertices.tolist(), "kp": POSTURE_KP}
    proc = subprocess.run([str(TSID_PYTHON), str(REPO / "bench" / "tsid_step.py"), json.dumps(args)],
                          capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
    if proc.returncode != 0:
        return {"available": False, "why": f"tsid_step.py exit {proc.returncode}: {proc.stderr[-300:]}"}
    result = json.loads(proc.stdout)
    out = stats(np.array(result["step_us"]) * 1e-6)
    out.update(available=True, qp_status=result["status"], variables=result["n_var"],
               base_drift_m=result["base_drift_m"])
    return out


def standing_side_by_side(robot) -> tuple[dict, dict]:
    """Ours and TSID's standing runs, alternated STANDING_ROUNDS times: this machine's speed drifts by
    tens of percent within minutes (TSID's median went 381-743 µs in one session), so each side keeps
    its fastest round, and the ratio compares runs made minutes apart at most."""
    rounds = []
    for _ in range(STANDING_ROUNDS):
        standing, sag = ours(robot, standing_reference(robot, STANDING_SECONDS), STANDING_SECONDS)
        standing["base_drift_m"] = sag
        rounds.append((standing, tsid_standing(robot, int(STANDING_SECONDS * 1000) + 1)))
    standing = min((r[0] for r in rounds), key=lambda r: r["median_us"])
    standing["round_medians_us"] = [r[0]["median_us"] for r in rounds]
    available = [r[1] for r in rounds if r[1].get("available")]
    if not available:
        return standing, rounds[0][1]
    tsid = min(available, key=lambda r: r["median_us"])
    tsid["round_medians_us"] = [r["median_us"] for r in available]
    return standing, tsid


def main() -> None:
    robot = load_robot("talos")
    standing, tsid = standing_side_by_side(robot)
    results = {"robot": "talos", "machine": machine(), "standing_dynamimic": standing, "standing_tsid": tsid,
               "clips": {}}
    print(f"machine: {results['machine']}")
    if tsid.get("available"):
        results["ratio_dynamimic_over_tsid_median"] = standing["median_us"] / tsid["median_us"]
    print(f"standing, dynamimic strict stack: median {standing['median_us']:.0f} us, p95 {standing['p95_us']:.0f} us")
    print(parts_line(standing))
    if tsid.get("available"):
        print(f"standing, TSID weighted QP:       median {tsid['median_us']:.0f} us, p95 {tsid['p95_us']:.0f} us")
        print(f"ratio dynamimic / TSID (median): {results['ratio_dynamimic_over_tsid_median']:.2f}")
    else:
        print(f"TSID: {tsid['why']}")
    clips = [write_demo_dance(REPO / "bench" / "results" / "demo_dance.bvh")] + ([CLIP] if CLIP.is_file() else [])
    for clip in clips:
        reference, _ = retarget(load_mocap(clip), robot, progress=False)
        try:
            on_clip, _ = ours(robot, reference, CLIP_SECONDS)
        except DivergenceError as e:
            on_clip = {"diverged": str(e)}
            print(f"{clip.name}: {e}")
        else:
            print(f"{clip.name}, first {CLIP_SECONDS:g} s: median {on_clip['median_us']:.0f} us, p95 "
                  f"{on_clip['p95_us']:.0f} us, real-time factor {on_clip['realtime_factor']:.2f}, "
                  f"HQP failures {on_clip['hqp_failures']}")
            print(parts_line(on_clip))
        results["clips"][clip.name] = {"seconds": CLIP_SECONDS, **on_clip}
    out = REPO / "bench" / "results" / "step.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    sys.exit(main())
