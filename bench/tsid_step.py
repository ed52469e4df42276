"""TSID's step on Talos standing in half_sitting, for bench/step.py. Runs in the TSID environment.

Same problem as dynamimic's standing benchmark: two 6D sole contacts with the same four vertices and
friction μ, a centre-of-mass task and a posture task on all actuated joints. TSID's 2-level
formulation: dynamics and contacts as constraints, the tasks as one weighted cost (COM 1, posture 1e-3,
force regularisation 1e-5). Prints one JSON line with the per-step times (µs).
Set up its environment once with bench/setup_tsid.sh.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import tsid.tsid_pywrap as tsid


def robots_dir() -> Path:
    for entry in map(Path, sys.path):
        candidate = entry / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if candidate.is_dir():
            return candidate
    raise SystemExit("example-robot-data not found in the TSID environment")


def main(steps: int, mu: float, vertices: list, kp: float) -> None:
    robots = robots_dir()
    urdf = str(robots / "talos_data" / "robots" / "talos_reduced.urdf")
    robot = tsid.RobotWrapper(urdf, [str(robots.parent)], pin.JointModelFreeFlyer(), False)
    model = robot.model()
    pin.loadReferenceConfigurations(model, str(robots / "talos_data" / "srdf" / "talos.srdf"), False)
    q = np.array(model.referenceConfigurations["half_sitting"])
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    q[2] -= data.oMf[model.getFrameId("left_sole_link")].translation[2]
    v = np.zeros(model.nv)
    form = tsid.InverseDynamicsFormulationAccForce("tsid", robot, False)
    form.computeProblemData(0.0, q, v)
    P = np.array(vertices).T  # 3 × 4
    keep_alive = []  # TSID keeps references to its tasks and contacts: Python must not free them
    for frame in ("left_sole_link", "right_sole_link"):
        contact = tsid.Contact6d("contact_" + frame, robot, frame, P, np.array([0.0, 0.0, 1.0]), mu, 1.0, 1e4)
        contact.setKp(10.0 * np.ones(6))
        contact.setKd(2.0 * np.sqrt(10.0) * np.ones(6))
        contact.setReference(robot.framePosition(form.data(), model.getFrameId(frame)))
        form.addRigidContact(contact, 1e-5)
        keep_alive.append(contact)
    com = tsid.TaskComEquality("com", robot)
    com.setKp(kp * np.ones(3))
    com.setKd(2.0 * np.sqrt(kp) * np.ones(3))
    form.addMotionTask(com, 1.0, 1, 0.0)
    com_ref = tsid.TrajectorySample(3)
    com_ref.value(robot.com(form.data()))
    com_ref.derivative(np.zeros(3))
    com_ref.second_derivative(np.zeros(3))
    com.setReference(com_ref)
    keep_alive += [com, com_ref]
    posture = tsid.TaskJointPosture("posture", robot)
    posture.setKp(kp * np.ones(model.nv - 6))
    posture.setKd(2.0 * np.sqrt(kp) * np.ones(model.nv - 6))
    form.addMotionTask(posture, 1e-3, 1, 0.0)
    sample = tsid.TrajectorySample(model.nv - 6)
    sample.value(q[7:])
    sample.derivative(np.zeros(model.nv - 6))
    sample.second_derivative(np.zeros(model.nv - 6))
    posture.setReference(sample)
    solver = tsid.SolverHQuadProgFast("qp")
    solver.resize(form.nVar, form.nEq, form.nIn)
    dt = 1e-3
    times = []
    for k in range(steps):
        start = time.perf_counter()
        hqp = form.computeProblemData(k * dt, q, v)
        sol = solver.solve(hqp)
        a = form.getAccelerations(sol)
        times.append(time.perf_counter() - start)
        v = v + a * dt
        q = pin.integrate(model, q, v * dt)
    print(json.dumps({"step_us": [t * 1e6 for t in times], "status": int(sol.status), "n_var": form.nVar,
                      "base_drift_m": float(abs(q[2] - np.array(model.referenceConfigurations["half_sitting"])[2]))}))


if __name__ == "__main__":
    args = json.loads(sys.argv[1])
    main(args["steps"], args["mu"], args["vertices"], args["kp"])
