"""The plan's answer checked independently of Crocoddyl: Pinocchio's dynamics and the cones recomputed.

At each knot k the accelerations a_k that the contact dynamics gave, the torques τ_k and the soles'
wrenches φ_k (sole frame) must satisfy the rigid-body dynamics rnea(q_k, v_k, a_k) = Sᵀτ_k + Σ J_kᵀ φ_k
(Pinocchio's RNEA with the wrenches as external forces), the soles in contact must not accelerate
(J a + J̇ v = −Baumgarte terms, which are small where the soles stay at their footholds), each wrench
must lie in its friction and centre-of-pressure cone, and τ, q, v within the URDF's limits. The
multiple-shooting defect is the gap between knot k + 1 and the integration of knot k.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


class PlanError(RuntimeError):
    """No plan close to the reference exists at `t` (s); the message says why."""

    def __init__(self, t: float, message: str):
        super().__init__(f"at t = {t:.2f} s the plan cannot follow the reference: {message}")
        self.t = t


def violations(robot, plan) -> dict:
    """metrics.json's `plan.violations`: the largest breach of each constraint over the knots, and where."""
    model, data = robot.model, robot.model.createData()
    dt = plan.contacts.dt
    table = plan.contacts.contact_table()
    mu = robot.friction
    limits = model.effortLimit[6:]
    worst = {"dynamics_residual_nm": (0.0, 0.0), "shooting_defect": (0.0, 0.0), "friction_n": (0.0, 0.0),
             "centre_of_pressure_nm": (0.0, 0.0), "torque_over_limit_nm": (0.0, 0.0),
             "joint_limit_rad": (0.0, 0.0), "velocity_limit_rads": (0.0, 0.0), "sole_drift_m": (0.0, 0.0)}

    def record(key, value, k):
        if value > worst[key][0]:
            worst[key] = (float(value), round(k * dt, 3))

    for k in range(len(plan.tau)):
        q, v, a = plan.q[k], plan.v[k], plan.a[k]
        fext = pin.StdVec_Force()
        for _ in range(model.njoints):
            fext.append(pin.Force.Zero())
        pin.framesForwardKinematics(model, data, q)
        for j, contact in enumerate(robot.contacts):
            if not table[k, j]:
                continue
            frame = model.frames[contact.frame_id]
            wrench = pin.Force(plan.wrenches[k, j])
            fext[frame.parentJoint] += frame.placement.act(wrench)
            f = plan.wrenches[k, j]
            record("friction_n", np.hypot(f[0], f[1]) - mu * f[2], k)   # the cone itself, μ of the YAML
            half = np.abs(contact.vertices[:, :2]).max(axis=0)
            # the moments beyond what the sole's rectangle can carry at this normal force: the centre of
            # pressure outside the sole (N·m: well defined where the normal force vanishes)
            record("centre_of_pressure_nm", max(abs(f[4]) - f[2] * half[0], abs(f[3]) - f[2] * half[1]), k)
            stance = next(s for s in plan.contacts.in_contact(k) if s.sole == j)
            record("sole_drift_m", np.linalg.norm(data.oMf[contact.frame_id].translation - stance.foothold.translation), k)
        tau = pin.rnea(model, data, q, v, a, fext)
        residual = np.r_[tau[:6], tau[6:] - plan.tau[k]]
        record("dynamics_residual_nm", np.abs(residual).max(), k)
        record("torque_over_limit_nm", (np.abs(plan.tau[k]) - limits).max(), k)
        nxt = pin.integrate(model, q, (v + a * dt) * dt)
        gap = np.r_[pin.difference(model, nxt, plan.q[k + 1]), plan.v[k + 1] - (v + a * dt)]
        record("shooting_defect", np.abs(gap).max(), k)
    for k, (q, v) in enumerate(zip(plan.q, plan.v)):
        record("joint_limit_rad", max((model.lowerPositionLimit[7:] - q[7:]).max(),
                                      (q[7:] - model.upperPositionLimit[7:]).max()), k)
        record("velocity_limit_rads", (np.abs(v[6:]) - model.velocityLimit[6:]).max(), k)
    return {key: {"max": round(value, 9), "at_s": at} for key, (value, at) in worst.items()}
