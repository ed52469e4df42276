"""Replay a motion in MuJoCo at its own dt: feed-forward torques plus joint servos, and measure it.

The servos stand for the robot's joint controllers and absorb what the two simulators disagree on
(integration scheme, soft contacts): each joint gets a PD around the motion's (q, q̇) that reaches the
joint's torque limit at an error of `saturation_rad` (kp = τ_max / saturation_rad) with kd = kp ·
`damping_s`. Gains scaled on the torque limit rather than on the joint's inertia, because in stance an
ankle carries the whole body although the tree puts only a foot below it. The sum of feed-forward and
servo is clipped at the URDF limit, as a motor would.

A fall is the base dropping below FALL_HEIGHT_RATIO of its starting height, or a robot geom other than the
sole boxes touching the floor; the replay stops there.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..analysis.metrics import phase_drift
from .mujoco_model import SimulatedRobot


@dataclass(frozen=True)
class ServoGains:
    saturation_rad: float = 0.1
    damping_s: float = 0.02

    def apply(self, sim: SimulatedRobot) -> tuple[np.ndarray, np.ndarray]:
        """Write kp, kd into the servo actuators; returns them (per joint of v[6:])."""
        kp = sim.torque_limit / self.saturation_rad
        kd = kp * self.damping_s
        servos = slice(len(kp), 2 * len(kp))
        sim.model.actuator_gainprm[servos, 0] = kp
        sim.model.actuator_biasprm[servos, :3] = np.column_stack([np.zeros_like(kp), -kp, -kd])
        return kp, kd


FALL_HEIGHT_RATIO = 0.6   # the base below 60 % of its starting height is a fall (Talos: about 0.6 m)


@dataclass
class Replay:
    """What the simulated robot did (measured by `replay_metrics`)."""

    t: np.ndarray                 # the simulated instants (stops at a fall)
    q: np.ndarray                 # (T, nq) Pinocchio order
    tau: np.ndarray               # (T, nv - 6) the applied (clipped) torques
    tau_feedforward: np.ndarray
    tau_demand: np.ndarray        # feed-forward + servo before clipping
    sole_xy: np.ndarray           # (T, C, 2)
    fall_time: float | None
    fall_reason: str | None
    gains: ServoGains


def replay(sim: SimulatedRobot, t: np.ndarray, q_target: np.ndarray, v_target: np.ndarray,
           tau_feedforward: np.ndarray | None, gains: ServoGains = ServoGains(),
           q_start: np.ndarray | None = None, v_start: np.ndarray | None = None) -> Replay:
    """Simulate from (q_start, v_start) (default: the first target) with τ = τ_ff + PD(target)."""
    model = sim.model
    dt = float(t[1] - t[0])
    model.opt.timestep = dt
    data = mujoco.MjData(model)
    q0 = q_target[0] if q_start is None else q_start
    v0 = v_target[0] if v_start is None else v_start
    data.qpos[:], data.qvel[:] = sim.to_mujoco(q0, v0)
    mujoco.mj_forward(model, data)
    kp, kd = gains.apply(sim)
    base_z0 = data.xpos[sim.base_body][2]
    steps = len(t)
    n_act = len(sim.dof_address)
    ff = np.zeros((steps, n_act)) if tau_feedforward is None else tau_feedforward
    out_q = np.empty((steps, sim.robot.nq))
    out_tau, out_demand = np.empty((steps, n_act)), np.empty((steps, n_act))
    sole_xy = np.empty((steps, len(sim.sole_bodies), 2))
    allowed = set(sim.sole_geoms)
    fall_time = fall_reason = None
    k = 0
    for k in range(steps):
        q, v = sim.from_mujoco(data.qpos, data.qvel)
        out_q[k] = q
        sole_xy[k] = data.xpos[sim.sole_bodies, :2]
        reason = _fall(sim, data, base_z0, allowed)
        if reason is not None:
            fall_time, fall_reason = float(t[k]), reason
            break
        # The servo's kd·q̇* goes through the motor so that the servo's own term -kd·q̇ stays implicit.
        data.ctrl[:n_act] = ff[k] + kd * v_target[k, 6:]
        data.ctrl[n_act:] = q_target[k, 7:]
        mujoco.mj_step(model, data)
        demand = data.actuator_force[:n_act] + data.actuator_force[n_act:]
        out_demand[k] = demand
        out_tau[k] = np.clip(demand, -sim.torque_limit, sim.torque_limit)
    n = k + 1 if fall_time is None else k
    return Replay(t[:n], out_q[:n], out_tau[:n], ff[:n], out_demand[:n], sole_xy[:n], fall_time, fall_reason, gains)


def _fall(sim: SimulatedRobot, data: mujoco.MjData, base_z0: float, allowed: set[int]) -> str | None:
    if data.xpos[sim.base_body][2] < FALL_HEIGHT_RATIO * base_z0:
        return f"base below {FALL_HEIGHT_RATIO:.0%} of its starting height"
    if data.ncon == 0:
        return None
    # (every contact's geom pair in one array: read a contact at a time, the 8 contacts of a double support
    # cost 74 µs a simulated step, against 4.7 µs so and mj_step's 145 µs)
    for a, b in data.contact.geom.tolist():
        if sim.floor_geom in (a, b):
            other = b if a == sim.floor_geom else a
            if other not in allowed:
                return f"{sim.model.body(sim.model.geom_bodyid[other]).name} touched the floor"
    return None


def replay_metrics(result: Replay, q_target: np.ndarray, contact_active: np.ndarray,
                   torque_limit: np.ndarray) -> dict:
    """The figures of the validation: fall, foot slip while a contact is active, tracking, torques."""
    n = len(result.t)
    slip = phase_drift(result.sole_xy, contact_active[:n])
    err = result.q[:, 7:] - q_target[:n, 7:]
    ff = np.abs(result.tau_feedforward).sum()
    total = ff + np.abs(result.tau_demand - result.tau_feedforward).sum()
    return {
        "fell": result.fall_time is not None,
        "fall_time_s": result.fall_time,
        "fall_reason": result.fall_reason,
        "simulated_s": float(result.t[-1] - result.t[0]) if n else 0.0,
        "max_foot_slip_m": slip,
        "tracking_rms_rad": float(np.sqrt(np.mean(err**2))) if n else 0.0,
        "max_torque_ratio": float(np.max(np.abs(result.tau_demand) / torque_limit)) if n else 0.0,
        "torque_saturated_fraction": float(np.mean(np.any(np.abs(result.tau_demand) > torque_limit, axis=1))),
        "feedforward_share": float(ff / total) if total > 0 else 0.0,
        "servo_saturation_rad": result.gains.saturation_rad,
        "servo_damping_s": result.gains.damping_s,
        "fall_height_ratio": FALL_HEIGHT_RATIO,
    }
