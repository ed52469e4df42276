"""One step of the inverse dynamics (paper §III-C): state -> levels -> (q̈, τ, vertex forces).

The variable is x = (q̈, ρ), ρ the force variables of the active contacts (vertex forces, or their
friction-pyramid coordinates, see contacts.py), in units of one vertex's share of the robot's weight. τ is eliminated: the actuated
rows of eq. (10) give it, τ = M_a q̈ + b_a − (Σ J_cᵀ G_c f)_a, so only the 6 free-flyer rows remain as
the dynamics level. This gives the same motion and forces as x = (q̈, τ, φc, f⊥); where the hierarchy
leaves x free, a last level asks q̈ = 0 and the least-norm tie-break then takes the smallest ‖f‖²
among the forces left free (it spreads the load evenly over the vertices).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from ..hqp import Level, Solution, WorkingSetSolver
from ..robot.model import ContactSurface, RobotModel
from ._rows import JointLimits, PhysicalRows, braking_bound  # noqa: F401 (braking_bound: the bound itself, for tests)
from .contacts import SoleContact
from .steps import MIN_SWING
from .stack import Stack
from .tasks import DataViews, State

GRAVITY = 9.81
_FLOAT64 = np.dtype(np.float64)


@dataclass
class DynamicsOptions:
    """Switches and gains of the inverse dynamics; every constraint beyond the paper can be turned off."""

    dt: float = 1e-3
    friction: bool = True          # linearised friction pyramid at each vertex (μ from the robot YAML)
    torque_limits: bool = True     # |τ| <= torque_margin × the URDF's effort limits
    # The motion plans with this share of each limit: the rest is the joint servos' headroom to correct
    # tracking errors on the robot (a motion planned at 100 % leaves a saturated servo no authority).
    torque_margin: float = 0.9
    # The friction pyramid is planned with this share of μ, for the same reason: the least-norm force
    # distribution gives every vertex the same tangential force whatever its load, which puts a lightly
    # loaded sole at the edge of its cone, where the real floor lets it slip (in MuJoCo: 3 cm on the
    # demo's edits with the full μ, 7-9 mm with 0.75 μ, 4.9 mm with 0.7 μ).
    friction_margin: float = 0.7
    # m: the vertex forces act on the sole rectangle shrunk by this much on each side, so the centre of
    # pressure of each foot stays this far inside the real sole (at the edge, any error tips the foot).
    sole_margin: float = 0.02
    # Damped least squares on the task levels (hqp.Level.damping): an edit whose rows the levels
    # above leave nearly singular (a knee's x under the balance task, reachable only by swinging the
    # light arms to keep the COM) would otherwise ask for hundreds of rad/s². Well-conditioned rows
    # (singular values near 1: postures, hands) change by (λ/σ)² ≈ 0.1 %.
    task_damping: float = 0.03
    joint_limits: bool = True      # position and velocity limits on q̈ (braking_bound)
    # A lift-off waits for the COM and the capture point over the other soles (_gate_lift_off); a plan
    # (dynamimic.plan) has shifted the weight by its lift-offs already, which its wrench cones prove.
    gate_lift_offs: bool = True
    # rad/s²: the deceleration a joint is planned to brake with before its position limit. A joint's
    # speed toward its limit is kept where this deceleration still stops it there (braking_bound).
    limit_deceleration: float = 20.0
    # Contact drift stabilisation, 1/s² (0: the paper's exact eq. 2), the swing task's gain (loop.py): a
    # sole lands converging on the floor at the swing's rate, and a softer one let it overshoot into the
    # floor (100: 05_02's last touch-down sank 0.5 mm below it, 1.9 mm of contact drift).
    contact_kp: float = 400.0
    transition: float = 0.1        # s: a contact's load ramps in after landing and out before lift-off


# The levels that make a step physical, a step's first (StepLevels.physical_levels): the dynamics, and with
# soles in contact their contact rows and force bounds. They are always feasible together (a free fall
# satisfies them), so a violation there means the solver failed, not that the tasks asked too much.
PHYSICAL_TOL = 1e-4   # in the levels' units: N·m, m/s², force units of ~110 N (QP round-off stays below 1e-5)
READY_MARGIN = 0.01  # m, inside the stance soles (already shrunk by sole_margin) for a lift-off
TOUCH_HEIGHT = 0.005  # m: a sole lands (its contact is made) only this close to the floor


@dataclass
class StepResult:
    a: np.ndarray
    tau: np.ndarray
    forces: dict[str, np.ndarray]         # active contact frame -> (np, 3) vertex forces, world
    zmp: np.ndarray | None                # x-y of the vertex forces' ZMP (eq. 11); None where they carry no load
    solution: Solution
    physical_violation: float = 0.0       # the largest violation of a physical level's row (see PHYSICAL_TOL)
    physical_level: str = ""              # and its level


def _on_the_floor(placement: pin.SE3) -> pin.SE3:
    """Where a sole that touches down is held: flat on z = 0 below where it is, yaw kept (a rigid planar
    contact with a flat floor; the contact rows pull a sole that landed tilted or off the floor there)."""
    yaw = pin.rpy.matrixToRpy(placement.rotation)[2]
    return pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, yaw), np.r_[placement.translation[:2], 0.0])


def shrink_sole(surface: ContactSurface, margin: float) -> ContactSurface:
    """The sole with each vertex moved `margin` toward the centre along the sole's x and y axes
    (exact for the rectangular soles of the robot YAMLs; a vertex never crosses the centre)."""
    v = surface.vertices
    centre = (v.min(axis=0) + v.max(axis=0)) / 2
    offset = v[:, :2] - centre[:2]
    shrunk = v.copy()
    shrunk[:, :2] = centre[:2] + np.sign(offset) * np.maximum(np.abs(offset) - margin, 0.0)
    return dataclasses.replace(surface, vertices=shrunk)


# The joint-limit level (JointLimits, native/rows.cpp). braking_bound(distance, v, a, dt) is the largest
# q̈ that leaves a joint, `distance` from its limit and moving toward it at v, able to stop there braking
# at `deceleration` a. With the loop's step (v₁ = v + q̈ dt, then q₁ = q + v₁ dt), the velocity after the
# step must satisfy v₁ ≤ √(2 a (distance − v₁ dt)): a discrete-time viability bound (Del Prete, "Joint
# position and velocity bounds in discrete-time acceleration/torque control of robot manipulators",
# RA-L 2018), which also keeps q₁ within the limit. Past the limit (distance < 0) v₁ is the same speed
# away from it. Where that would take more than a of braking (the joint is already too fast for a), the
# bound is −a: the joint brakes as planned, and overshoots by what a cannot stop. JointLimits.bounds
# gives per joint one row (two parallel rows would make a degenerate corner for the QP): the velocity
# bound and both sides' braking bounds, the position's winning where they conflict.
#
# The former bound, q + v h + ½ q̈ h² within the limit over h = 50 ms, is a spring-damper at ζ = 0.71
# once active: it overshot the limits (the jump's knee by 22 mrad) and asked for v/h of braking wherever
# v h reached the distance (the jump's hip pitch: 42 rad/s² at 2.7 rad/s, 1.4 times its torque limit).


class StepLevels(NamedTuple):
    """The hierarchy of one step and what the step's answer is read with."""

    levels: list[Level]
    physical_levels: int                      # how many of the first levels make the step physical (PHYSICAL_TOL)
    n: int                                    # variables: q̈, then the active contacts' force variables
    contacts: list[SoleContact]
    physical: PhysicalRows                    # which holds the rows of the dynamics and contacts, and reads the answer back


class PhysicalLevels(NamedTuple):
    """The levels of a set of soles in contact (which of them may carry load, see _force_bounds), made
    once: their arrays are PhysicalRows' and JointLimits', refilled in place at each step."""

    rows: PhysicalRows
    levels: list[Level]          # dynamics, and with soles in contact their contact rows and force bounds
    limits: list[Level]          # the joint limits (where on) and the torque limits (where any joint has one)


class InverseDynamics:
    def __init__(self, robot: RobotModel, stack: Stack, options: DynamicsOptions, t_end: float):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.views = DataViews(self.data)
        self.stack = stack
        self.options = options
        self.t_end = t_end
        self.solver = WorkingSetSolver()
        self.surfaces = {c.frame: shrink_sole(c, options.sole_margin) for c in robot.contacts}
        self.active: dict[str, SoleContact] = {}
        self.weight = pin.computeTotalMass(self.model) * GRAVITY
        # Force variables in units of a vertex's share of the weight (~110 N for Talos): with newtons the
        # nullspace of the dynamics rows mixes 1 rad/s² with ~100 N, and the task rows seen through it
        # shrink to ~1e-2, which made the QPs of the task levels ill-conditioned.
        self.force_unit = self.weight / sum(len(c.vertices) for c in robot.contacts)
        nv = self.model.nv
        # q̈ = 0 and q̈ of the actuated joints: the rows of the rest and joint-limit levels, on q̈ only
        self._rest = Level.equality(np.eye(nv), np.zeros(nv), "rest")
        self._joint_rows = np.eye(nv)[6:]
        self._stacks: dict[tuple, tuple] = {}   # see _stacked
        self._committed: set[tuple[str, float]] = set()   # lift-offs whose load ramp has begun
        self.waiting: dict[str, float] = {}   # soles whose touch-down waits -> when it was due
        self.state: State | None = None       # the last update's
        model = self.model
        self._joint_limits = JointLimits(model.lowerPositionLimit[7:], model.upperPositionLimit[7:],
                                         model.velocityLimit[6:], options.limit_deceleration, options.dt)
        tau_max = model.effortLimit[6:]
        limited = np.flatnonzero(np.isfinite(tau_max) & (tau_max > 0)) if options.torque_limits else np.zeros(0, int)
        # In shares of each limit: where the joint-limit level above leaves the limits no feasible point,
        # the least-squares compromise then spreads the excess in proportion to the limits. In N·m it
        # put it on the weakest joints (05_09 at 5.0 s: a 22 N·m shoulder at 3.7 times its limit,
        # 1.4 times for the worst joint in shares).
        self._torque_rows = (6 + limited).tolist()   # rows of the dynamics
        self._tau_scale = 1.0 / (tau_max[limited] * options.torque_margin)
        self._physical: tuple[tuple, PhysicalLevels] | None = None   # see _physical_levels

    # ----- state -----
    def update(self, t: float, q: np.ndarray, v: np.ndarray) -> State:
        """Fill the Pinocchio data: M (crba), b (nonLinearEffects), Jacobians, placements, drifts."""
        model, data = self.model, self.data
        # (computeAllTerms leaves data.a at the accelerations for q̈ = 0, what forwardKinematics(q, v, 0)
        # gives, to the bit: the classical accelerations of the frames are then the drifts J̇ q̇)
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacements(model, data)
        pin.centerOfMass(model, data, pin.KinematicLevel.ACCELERATION)  # c, ċ, c̈ drift from the kinematics above
        self.state = State(t, q, v, model, data, self.views)
        return self.state

    def _update_contacts(self, t: float) -> None:
        for schedule in self.stack.contacts:
            window = schedule.window_at(t)   # (asked again only where a gate moved the windows)
            if self._gate_lift_off(t, schedule, window):
                window = schedule.window_at(t)
            if self._gate_touch_down(t, schedule, window):
                window = schedule.window_at(t)
            on = window is not None
            if on and schedule.frame not in self.active:
                self.waiting.pop(schedule.frame, None)
                surface = self.surfaces[schedule.frame]
                anchor = _on_the_floor(self.data.oMf[surface.frame_id])
                friction = self.robot.friction * self.options.friction_margin if self.options.friction else None
                self.active[schedule.frame] = SoleContact(surface, anchor, friction, self.options.contact_kp)
            elif not on:
                self.active.pop(schedule.frame, None)

    def _gate_lift_off(self, t: float, schedule, window) -> bool:
        """A sole starts to shed its load (`transition` s before its lift-off) only once the COM and
        the capture point c + ċ/ω lie READY_MARGIN inside the other soles in contact; until then the
        lift-off waits (the balance task holds its target on the stance sole meanwhile), and a swing
        left shorter than MIN_SWING is not taken. A COM still between the feet at lift-off is outside
        the support, from where no ZMP brings it back (05_12 at 1.26 s: 19 cm out, fell at 1.96 s).
        `window`: the schedule's at t; True where the windows were changed."""
        if (not self.options.gate_lift_offs or window is None or not math.isfinite(window.end)
                or window.end - t > self.options.transition
                or (schedule.frame, window.end) in self._committed
                or any(c.start == window.end for c in schedule.cuts)):   # a slide starts: not a swing
            return False
        if self._weight_on_the_others(schedule.frame):
            self._committed.add((schedule.frame, window.end))
            return False
        schedule.postpone_lift_off(window, t + self.options.transition + self.options.dt, MIN_SWING)
        return True

    def _gate_touch_down(self, t: float, schedule, window) -> bool:
        """A sole due to land is given contact only once it is TOUCH_HEIGHT from the floor; until then
        its touch-down waits (the swing target waits at its landing pose) and `waiting` holds when it
        was due. A contact made higher "lands" a sole in the air, and its rows pull it down while the
        floor's forces already carry it. The wait stops `transition` s before the window's end.
        `window`: the schedule's at t; True where the windows were changed."""
        if window is None or schedule.frame in self.active or t + self.options.dt >= window.end - self.options.transition:
            return False
        if self.state.placement(self.surfaces[schedule.frame].frame_id)[11] > TOUCH_HEIGHT:
            self.waiting.setdefault(schedule.frame, window.start)
            schedule.postpone_landing(window, t + self.options.dt)
            return True
        return False

    def _weight_on_the_others(self, frame: str) -> bool:
        others = [f for f in self.active if f != frame]
        if not others:
            return False
        poses = [self.state.pose(self.surfaces[f].frame_id) for f in others]
        points = np.vstack([self.surfaces[f].vertices @ R.T + p for f, (R, p) in zip(others, poses)])[:, :2]
        edges = ConvexHull(points).equations   # n·p + d <= 0 inside
        c, cd = self.views.com, self.views.vcom
        capture = c[:2] + cd[:2] * np.sqrt(max(c[2], 0.1) / GRAVITY)
        depth = -(np.stack([c[:2], capture]) @ edges[:, :2].T + edges[:, 2]).max()
        return depth >= READY_MARGIN

    # ----- levels -----
    def levels(self, state: State) -> StepLevels:
        """The hierarchy of this step (StepLevels; its physical levels' arrays are refilled by the next
        step's: read them before)."""
        contacts = list(self.active.values())
        shares = [self.stack.schedule(c.surface.frame).load_share(state.t, self.options.transition, self.t_end)
                  for c in contacts]
        physical = self._physical_levels(contacts, shares)
        physical.rows.fill(self.views.M, self.views.nle, state.v, [c.frame_terms(state) for c in contacts])
        if self.options.joint_limits:
            self._joint_limits.fill(state.q, state.v)
        levels = physical.levels + physical.limits
        if [share for share in shares if 0.0 < share < 1.0]:
            levels.append(self._weight_transfer(contacts, shares, physical.rows.variables))
        levels += self._task_levels(state)
        return StepLevels(levels, len(physical.levels), physical.rows.variables, contacts, physical.rows)

    def _physical_levels(self, contacts: list[SoleContact], shares: list[float]) -> PhysicalLevels:
        """The levels of the dynamics, the contacts, their force bounds and the limits for these soles in
        contact (the rows compiled: native/rows.cpp), kept while the soles and which of them may carry
        load stay the same."""
        key = (contacts, [share > 0.0 for share in shares])   # (compared, not hashed)
        if self._physical is None or self._physical[0] != key:
            rows = PhysicalRows([c.sole_rows for c in contacts], self.model.nv, self.force_unit, self._torque_rows,
                                self._tau_scale)
            free_flyer = rows.free_flyer_rhs
            levels = [Level.of_arrays(rows.dynamics[:6], free_flyer, free_flyer, "dynamics")]
            if contacts:
                levels += [Level.of_arrays(rows.contacts, rows.contact_rhs, rows.contact_rhs, "contacts"),
                           self._force_bounds(contacts, shares, rows.variables)]
            # q̈ of the actuated joints within JointLimits' bounds; the torque limits a level of their own
            # below: their rows have other units, and a pose whose torques cannot be held must not buy
            # torque with joint speed.
            limits = []
            if self.options.joint_limits:
                limits.append(Level.of_arrays(self._joint_rows, self._joint_limits.lower, self._joint_limits.upper,
                                              "joint limits"))
            if len(self._torque_rows):
                limits.append(Level.of_arrays(rows.torque, rows.torque_lo, rows.torque_hi, "torque limits"))
            self._physical = (key, PhysicalLevels(rows, levels, limits))
        return self._physical[1]

    def _weight_transfer(self, contacts: list[SoleContact], shares: list[float], n: int) -> Level:
        """While a sole's load ramps in or out: per vertex f_z <= share · weight / np."""
        caps, cap_hi = [], []
        col = self.model.nv
        for c, share in zip(contacts, shares):
            if 0.0 < share < 1.0:
                rows = np.zeros((len(c.vertices), n))
                rows[:, col:col + c.n_forces] = c.normal_rows
                caps.append(rows)
                cap_hi.append(np.full(len(c.vertices), share * self.weight / len(c.vertices) / self.force_unit))
            col += c.n_forces
        cap_hi = np.concatenate(cap_hi)
        return Level(np.vstack(caps), np.full(cap_hi.size, -np.inf), cap_hi, "weight transfer")

    def _force_bounds(self, contacts: list[SoleContact], shares: list[float], n: int) -> Level:
        """The bounds of the force variables: ρ ≥ 0 (f_z ≥ 0 without friction) for a contact that may carry
        load, zero for one whose load has not ramped in yet (or has ramped out)."""
        bounded_cols, lo, hi = [], [], []
        col = self.model.nv
        for c, share in zip(contacts, shares):
            cols = np.flatnonzero(np.isfinite(c.lower)) if share > 0.0 else np.arange(c.n_forces)
            lo.append(c.lower[cols] if share > 0.0 else np.zeros(c.n_forces))
            hi.append(np.full(cols.size, np.inf) if share > 0.0 else np.zeros(c.n_forces))
            bounded_cols.append(col + cols)
            col += c.n_forces
        idx = np.concatenate(bounded_cols)
        bounds = np.zeros((idx.size, n))
        bounds[np.arange(idx.size), idx] = 1.0
        return Level(bounds, np.concatenate(lo), np.concatenate(hi), "contact forces", feasible=True)

    def _task_levels(self, state: State) -> list[Level]:
        """The task levels, their rows on q̈ only (the leading variables: hqp.Level), then the rest."""
        levels, t, damping = [], state.t, self.options.task_damping
        for _, tasks in self.stack.task_levels(t):
            if len(tasks) == 1:
                A, rhs = tasks[0].rows(t, state)
                name = tasks[0].name
            else:
                rows = [task.rows(t, state) for task in tasks]
                A, name = self._stacked(tasks, [J for J, _ in rows])
                rhs = np.concatenate([r for _, r in rows])
            # (any task's rows as float64 arrays, our tasks' own as they are; the shapes are the solver's to check)
            if type(A) is not np.ndarray or A.dtype is not _FLOAT64:
                A = np.asarray(A, dtype=float)
            if type(rhs) is not np.ndarray or rhs.dtype is not _FLOAT64:
                rhs = np.asarray(rhs, dtype=float)
            levels.append(Level.of_arrays(A, rhs, rhs, name, damping))
        # Lowest level: where the tasks leave the motion free, the robot does not accelerate. Without it
        # the least-norm tie-break would trade ‖f‖ for ‖q̈‖ and let a task-free robot sag.
        levels.append(self._rest)
        return levels

    def _stacked(self, tasks: list, jacobians: list[np.ndarray]) -> tuple[np.ndarray, str]:
        """The rows of a level of several tasks, and its name. Kept (read-only) while every Jacobian is the
        very array of the last step: the posture tasks' selections are constant."""
        key = tuple(map(id, tasks))
        kept = self._stacks.get(key)
        if kept is not None and all(J is J_kept for J, J_kept in zip(jacobians, kept[0])):
            return kept[1], kept[2]
        A = np.vstack(jacobians)
        A.setflags(write=False)
        self._stacks[key] = (jacobians, A, "+".join(t.name for t in tasks))
        return A, self._stacks[key][2]

    # ----- the step -----
    def step(self, t: float, q: np.ndarray, v: np.ndarray) -> StepResult:
        state = self.update(t, q, v)
        self._update_contacts(t)
        step = self.levels(state)
        sol = self.solver.solve(step.levels, step.n)
        # the physical levels' largest violation (the first such level where none is violated)
        physical = sol.worst[:step.physical_levels]
        violation = max(physical)
        a, tau, forces, zmp = step.physical.outcome(self.views.nle, sol.x)
        return StepResult(a, tau, {c.surface.frame: f for c, f in zip(step.contacts, forces)}, zmp, sol, violation,
                          step.levels[physical.index(violation)].name)
