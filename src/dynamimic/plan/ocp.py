"""The look-ahead's optimal control problem (Crocoddyl), one action model per knot.

A knot's model is the contact forward dynamics of the soles its contact phase puts on the floor
(DifferentialActionModelContactFwdDynamics: rigid 6D sole contacts held at their footholds, with a
Baumgarte term that removes the drift), integrated over the knot's dt (explicit Euler: multiple
shooting, the defects closed by the solver), with the torque bounds of the URDF × the stack's margin as
control bounds (BoxFDDP). Its running cost, against the kinematic reference at that knot:

* the world positions of the mapped bodies (the robot YAML's mocap map, its position weights), the soles
  left out (their contacts hold them, or their swing targets carry them);
* the base's and the torso's orientation;
* the posture toward q*, the velocities toward q̇*, the joint accelerations and the torques (smoothness);
* each sole in contact: its wrench inside the cone of friction (μ × Margins.friction) and of the centre
  of pressure inside the sole (shrunk by Margins.sole), its normal force within
  the load ramp of its landing and lift-off (load_share), a quadratic barrier;
* the joint positions and velocities inside their URDF limits, a quadratic barrier;
* each sole off the floor: its swing target (swing_target), flat and at rest over the last knots
  before it lands.
"""

from __future__ import annotations

from dataclasses import dataclass

import crocoddyl
import numpy as np
import pinocchio as pin

from ..control.inverse_dynamics import DynamicsOptions
from ..control.stack import ContactSchedule, Window
from ..control.tasks import min_jerk
from ..robot.model import RobotModel
from .contacts import ContactPlan, Stance
from .targets import KnotTargets

LOCAL = pin.ReferenceFrame.LOCAL


@dataclass(frozen=True)
class Weights:
    """The cost terms' weights (per knot; Crocoddyl multiplies a running cost by dt)."""

    bodies: float = 100.0         # × the mocap map's position weight, per m²
    orientation: float = 10.0     # base and torso, per rad²
    posture: float = 1.0          # per rad²
    velocity: float = 0.01        # per (rad/s)²
    acceleration: float = 1e-2    # per (rad/s²)²
    torque: float = 1e-4          # per (N·m)²
    cone: float = 10.0            # the wrench cone's barrier, per N²
    limits: float = 1e6           # the joint limits' barrier, per rad² (or (rad/s)²)
    swing: float = 1e4            # a swinging sole's position, per m²
    landing: float = 1e4          # its orientation and velocity before landing
    floor: float = 1e6            # a swinging sole's barrier above the floor, per m²
    terminal: float = 10.0        # the last knot's state terms, × the running ones


@dataclass(frozen=True)
class Margins:
    """The margins of the plan, tighter than those the 1 kHz stack plans with (control.DynamicsOptions).
    Its cone is a barrier, which the answer may graze: a plan whose centre of pressure sits on the
    stack's edge (the human's weight forward: 05_02's first 3 s on the toes) asks the stack for a ZMP it
    cannot give; and one near the sole's edge leaves the ankles of an open-loop replay (the MuJoCo check)
    no authority to hold the robot up. docs/decisions.md gives the measurements."""

    torque: float = 0.8      # × the URDF's effort limits (the stack's 0.9: its headroom to track)
    friction: float = 0.6    # × μ (the stack's 0.7)
    sole: float = 0.05       # m, each side of the sole (the stack's 0.02): the middle half of its length
    limit: float = 0.02      # rad, inside the joint position limits


BAUMGARTE = np.array([50.0, 14.0])   # the contacts' position and velocity gains (1/s², 1/s)
LANDING_KNOTS = 5                     # knots before a landing with the sole flat and at rest
LANDING_GAIN = 100.0                  # and its position weighted this much more (it must meet its foothold)
LANDED_KNOTS = 3                      # knots after a landing whose sole velocity is held at zero
CLEARANCE = 0.03                      # m: the least height of a swing's middle


class KnotModels:
    """Builds each knot's action model (`running(k)`, `terminal(k)`) from the contact plan and the targets."""

    def __init__(self, robot: RobotModel, plan: ContactPlan, targets: KnotTargets, weights: Weights = Weights(),
                 margins: Margins = Margins()):
        self.robot, self.plan, self.targets, self.w, self.margins = robot, plan, targets, weights, margins
        model = robot.model
        self.state = crocoddyl.StateMultibody(model)
        self.actuation = crocoddyl.ActuationModelFloatingBase(self.state)
        self.nu = self.actuation.nu
        effort = model.effortLimit[6:] * margins.torque
        self.u_bounds = (-effort, effort)
        self.bodies = [(link.frame_id, link.w_position) for link in robot.mocap_map if link.w_position > 0]
        self.oriented = [robot.frame_id(name) for name in self._oriented_frames()]
        self._x_neutral = np.concatenate([pin.neutral(model), np.zeros(model.nv)])
        self._limit_bounds = self._state_bounds()
        self.weight = pin.computeTotalMass(model) * np.linalg.norm(model.gravity.linear)

    def _oriented_frames(self) -> list[str]:
        """The base (the free flyer's body) and the torso (the mapped frame of the mocap map's second
        body below the hips, the spine), as the robot YAML names them."""
        root = self.robot.mocap_root
        spine = next((link for link in self.robot.mocap_map if link.parent == root.body and link.contact is None
                      and link.w_orientation > 0), None)
        return [root.frame] + ([spine.frame] if spine else [])

    def _state_bounds(self) -> crocoddyl.ActivationBounds:
        model, m = self.robot.model, self.margins.limit
        big = 1e6
        free = np.full(6, big)   # the free flyer's pose and velocity are not bounded
        lower = np.r_[-free, model.lowerPositionLimit[7:] + m, -free, -model.velocityLimit[6:]]
        upper = np.r_[free, model.upperPositionLimit[7:] - m, free, model.velocityLimit[6:]]
        return crocoddyl.ActivationBounds(lower, upper)

    def _cone(self, contact, share: float) -> crocoddyl.WrenchCone:
        """The sole's wrench cone, its normal force at most `share` of the robot's weight."""
        half = np.abs(contact.vertices[:, :2]).max(axis=0) - self.margins.sole
        cap = share * self.weight if share < 1.0 else np.finfo(float).max
        return crocoddyl.WrenchCone(np.eye(3), self.robot.friction * self.margins.friction, 2.0 * half, 4, True,
                                    0.0, cap)

    def load_share(self, stance: Stance, k: int) -> float:
        """The share of the weight a sole may carry at knot k of its stance: the 1 kHz stack's load ramp
        (ContactSchedule.load_share over DynamicsOptions.transition, no ramp at the clip's ends), so
        that the stack can track the plan's weight transfers."""
        dt = self.plan.dt
        window = Window(stance.first * dt, stance.last * dt)
        return ContactSchedule(self.robot.contacts[stance.sole].frame, [window]).load_share(
            k * dt, DynamicsOptions.transition, (self.plan.knots - 1) * dt)

    # ----- the models -----

    def running(self, k: int) -> crocoddyl.IntegratedActionModelEuler:
        dam = self._differential(k, terminal=False)
        dam.u_lb, dam.u_ub = self.u_bounds
        return crocoddyl.IntegratedActionModelEuler(dam, self.plan.dt)

    def terminal(self, k: int) -> crocoddyl.IntegratedActionModelEuler:
        return crocoddyl.IntegratedActionModelEuler(self._differential(k, terminal=True), 0.0)

    def _differential(self, k: int, terminal: bool):
        stances = self.plan.in_contact(k)
        contacts = crocoddyl.ContactModelMultiple(self.state, self.nu)
        for s in stances:
            frame = self.robot.contacts[s.sole]
            contacts.addContact(frame.frame, crocoddyl.ContactModel6D(self.state, frame.frame_id, s.foothold, LOCAL,
                                                                     self.nu, BAUMGARTE))
        costs = crocoddyl.CostModelSum(self.state, self.nu)
        scale = self.w.terminal if terminal else 1.0
        self._reference_costs(costs, k, scale)
        if not terminal:
            self._effort_costs(costs)
            for s in stances:
                self._cone_cost(costs, s, self.load_share(s, k))
                if 0 < s.first and k - s.first < LANDED_KNOTS:
                    self._landed_costs(costs, s)
            for sole in range(len(self.robot.contacts)):
                if sole not in {s.sole for s in stances}:
                    self._swing_costs(costs, sole, k)
        return crocoddyl.DifferentialActionModelContactFwdDynamics(self.state, self.actuation, contacts, costs, 0.0, True)

    def _reference_costs(self, costs, k: int, scale: float) -> None:
        st, nu, tg = self.state, self.nu, self.targets
        soles = {c.frame_id for c in self.robot.contacts}   # (held by their contacts, or their swing targets)
        for fid, weight in self.bodies:
            if fid not in soles:
                r = crocoddyl.ResidualModelFrameTranslation(st, fid, tg.positions[fid][k], nu)
                costs.addCost(f"body:{self.robot.model.frames[fid].name}", crocoddyl.CostModelResidual(st, r),
                              scale * self.w.bodies * weight)
        for fid in self.oriented:
            r = crocoddyl.ResidualModelFrameRotation(st, fid, tg.rotations[fid][k], nu)
            costs.addCost(f"orientation:{self.robot.model.frames[fid].name}", crocoddyl.CostModelResidual(st, r),
                          scale * self.w.orientation)
        nv = self.robot.nv
        weights = np.r_[np.zeros(6), np.full(nv - 6, self.w.posture), np.zeros(6), np.full(nv - 6, self.w.velocity)]
        x_ref = np.concatenate([tg.q[k], tg.v[k]])
        r = crocoddyl.ResidualModelState(st, x_ref, nu)
        costs.addCost("posture", crocoddyl.CostModelResidual(st, crocoddyl.ActivationModelWeightedQuad(weights), r), scale)
        r = crocoddyl.ResidualModelState(st, self._x_neutral, nu)
        costs.addCost("limits", crocoddyl.CostModelResidual(
            st, crocoddyl.ActivationModelQuadraticBarrier(self._limit_bounds), r), self.w.limits)

    def _effort_costs(self, costs) -> None:
        st, nu = self.state, self.nu
        costs.addCost("torque", crocoddyl.CostModelResidual(st, crocoddyl.ResidualModelControl(st, nu)), self.w.torque)
        weights = np.r_[np.zeros(6), np.ones(self.robot.nv - 6)]
        costs.addCost("acceleration", crocoddyl.CostModelResidual(
            st, crocoddyl.ActivationModelWeightedQuad(weights), crocoddyl.ResidualModelJointAcceleration(st, nu)),
            self.w.acceleration)

    def _cone_cost(self, costs, stance: Stance, share: float) -> None:
        st, contact = self.state, self.robot.contacts[stance.sole]
        cone = self._cone(contact, share)
        r = crocoddyl.ResidualModelContactWrenchCone(st, contact.frame_id, cone, self.nu)
        activation = crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(cone.lb, cone.ub))
        costs.addCost(f"cone:{contact.frame}", crocoddyl.CostModelResidual(st, activation, r), self.w.cone)

    def _landed_costs(self, costs, stance: Stance) -> None:
        st, contact, weight = self.state, self.robot.contacts[stance.sole], self.w.landing * LANDING_GAIN
        r = crocoddyl.ResidualModelFrameVelocity(st, contact.frame_id, pin.Motion.Zero(), LOCAL, self.nu)
        costs.addCost(f"landed:{contact.frame}", crocoddyl.CostModelResidual(st, r), weight)
        r = crocoddyl.ResidualModelFramePlacement(st, contact.frame_id, stance.foothold, self.nu)
        costs.addCost(f"landed-placement:{contact.frame}", crocoddyl.CostModelResidual(st, r), weight * 100)

    def _swing_costs(self, costs, sole: int, k: int) -> None:
        st, nu, contact = self.state, self.nu, self.robot.contacts[sole]
        position, rotation, landing = swing_target(self.plan, self.targets, sole, contact.frame_id, k)
        r = crocoddyl.ResidualModelFrameTranslation(st, contact.frame_id, position, nu)
        costs.addCost(f"swing:{contact.frame}", crocoddyl.CostModelResidual(st, r),
                      self.w.swing * (LANDING_GAIN if landing else 1.0))
        r = crocoddyl.ResidualModelFrameTranslation(st, contact.frame_id, np.zeros(3), nu)
        floor = crocoddyl.ActivationBounds(np.array([-1e6, -1e6, swing_floor(self.plan, sole, k)]), np.full(3, 1e6))
        costs.addCost(f"above-floor:{contact.frame}", crocoddyl.CostModelResidual(
            st, crocoddyl.ActivationModelQuadraticBarrier(floor), r), self.w.floor)
        r = crocoddyl.ResidualModelFrameRotation(st, contact.frame_id, rotation, nu)
        costs.addCost(f"swing-orientation:{contact.frame}", crocoddyl.CostModelResidual(st, r),
                      self.w.landing if landing else self.w.landing * 0.1)
        if landing:
            r = crocoddyl.ResidualModelFrameVelocity(st, contact.frame_id, pin.Motion.Zero(), LOCAL, nu)
            costs.addCost(f"landing:{contact.frame}", crocoddyl.CostModelResidual(st, r), self.w.landing)


def swing_floor(plan: ContactPlan, sole: int, k: int) -> float:
    """The least height of a swinging sole at knot k: half the swing's clearance profile, so that its
    corners clear the floor too (the sole's pitch and roll are costs only)."""
    lifted, lands = plan.swing(sole, k) or (None, plan.next_stance(sole, k))
    if lifted is None or lands is None:
        return 0.0
    return 0.5 * clearance((k - lifted.last) / (lands.first - lifted.last))


def clearance(u: float) -> float:
    """The swing's clearance profile at its phase u in [0, 1]: CLEARANCE at its middle, 0 at its ends."""
    return CLEARANCE * 4.0 * u * (1.0 - u)


def swing_target(plan: ContactPlan, targets: KnotTargets, sole: int, frame_id: int, k: int):
    """(position, rotation, landing) of a sole off the floor at knot k: the reference's sole carried by
    the offset that puts it on the foothold it lifted from, going (minimum jerk s) to the foothold it
    lands in, (1 − s)(x*_k + o) + s x_landing, so that it arrives there at rest whatever the human's foot
    still does (a captured foot lands at 0.5-0.9 m/s); at least CLEARANCE high in its middle; its rotation
    from the one foothold's to the other's; `landing` over the last LANDING_KNOTS knots (flat and at rest
    there)."""
    lifted, lands = plan.swing(sole, k) or (None, plan.next_stance(sole, k))
    reference = targets.positions[frame_id]
    a = lifted.last if lifted else 0   # a sole up from the start follows the reference from there
    start = lifted.foothold.translation - reference[a] if lifted else np.zeros(3)
    here = lifted.foothold.rotation if lifted else targets.rotations[frame_id][k]
    if lands is None:
        return reference[k] + start, here, False
    b = lands.first
    u = (k - a) / (b - a)
    s = float(min_jerk(u, 1.0)[0])
    position = (1.0 - s) * (reference[k] + start) + s * lands.foothold.translation
    position[2] = max(position[2], clearance(u))
    rotation = here @ pin.exp3(s * pin.log3(here.T @ lands.foothold.rotation))
    return position, rotation, b - k <= LANDING_KNOTS
