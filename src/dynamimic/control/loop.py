"""The 1 kHz loop: default stack from the reference, inverse dynamics step, integration, the Motion."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..io import read_npz, write_npz
from ..progress import progress as progress_over
from ..robot.model import RobotModel
from .balance import BalanceTask, height_target, over_the_soles
from .contacts import flat_on_floor
from ._rows import advance, largest_excess
from .inverse_dynamics import PHYSICAL_TOL, DynamicsOptions, InverseDynamics
from .reference import ReferenceTrajectory
from .stack import ContactSchedule, Stack, WhileSwinging
from .steps import feasible_schedules
from .swing import ORIENTATION, POSITION, SwingTask, SwingTrajectory
from .tasks import ComTask, OperationalTask, PostureTask, contiguous_index

POSTURE_PRIORITY = 100.0
# The COM over the soles first: a swing foot or a COM height out of reach must not drag it off (05_09's
# arabesque reference foot lies 58 cm behind the stance sole, and a swing ranked above the balance pulled
# the base down 34 cm to reach it); then the swing sole's position, then the COM height, which a straight
# leg bounds: a sole carried along the floor by a straight leg must lower the hip to stay down, and
# ranked below the height it rose instead (05_02 at 4.9 s: it touched down 8.5 cm above the floor, at
# 1 m/s). The swing sole's orientation comes below the height (swing.py).
BALANCE_PRIORITY = 60.0
SWING_FOOT_PRIORITY = 61.0
HEIGHT_PRIORITY = 62.0
SWING_ORIENTATION_PRIORITY = 65.0
BASE_ORIENTATION_PRIORITY = 66.0   # where a plan is tracked (add_base_orientation_task)

MAX_SPEED = 50.0        # rad/s or m/s: beyond, the motion has diverged
MIN_BASE_HEIGHT = 0.2   # m
# A motion the robot cannot perform, though the integration goes on: a joint whose torque stays beyond
# its motor's for TORQUE_EXCESS_SPAN (the torque-limit level, at 90 % of them, gives way only where the
# joint-limit level above it forces it; 05_09 "completed" once at 39 times a limit; a few ms over, an
# arm braking before its limit, is what a servo clips), or a sole in contact that slid (05_09: 20 cm).
TORQUE_EXCESS_SPAN = 0.05   # s over the URDF's effort limit (checked where torque limits are on)
MAX_SOLE_SLIP = 0.01        # m, in x-y from where its contact began
MAX_SOLE_LIFT = 0.01        # m: a sole in contact this far above the floor is not on it
MAX_LANDING_DELAY = 0.2     # s: a swing sole that has not reached the floor this long after its landing
# rad: a joint this far beyond its URDF position limit is being forced through its stop (the braking
# bound keeps a joint within them wherever its deceleration can; under the former look-ahead bound the
# jump's and 05_02's knees went 22 mrad past, the walk's ankle 20, 05_09's torso 17, unflagged)
MAX_LIMIT_EXCESS = 0.005


class DivergenceError(RuntimeError):
    """The motion left the physically meaningful range (the stack could not keep the robot balanced);
    `t` is the instant (s)."""

    def __init__(self, t: float, message: str):
        super().__init__(message)
        self.t = t


@dataclass
class Motion:
    """The dynamic result, in the arrays of motion.npz (docs/reference.md)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    contact_frames: list[str]
    contact_vertices: np.ndarray   # (C, np, 3) sole frame
    f_vertices: np.ndarray         # (T, C, np, 3) world, floor on robot
    contact_active: np.ndarray     # (T, C)
    zmp: np.ndarray                # (T, 3); the COM's ground projection where no contact carries load
    com: np.ndarray
    joint_names: list[str]
    hqp_failures: int = 0
    step_times: np.ndarray = field(default_factory=lambda: np.zeros(0))

    robot: str = ""

    _ARRAYS = ("t", "q", "v", "a", "tau", "contact_frames", "contact_vertices", "f_vertices", "contact_active",
               "zmp", "com", "joint_names")

    def save(self, path) -> None:
        write_npz(Path(path), t=self.t, q=self.q, v=self.v, a=self.a, tau=self.tau,
                  contact_frames=np.array(self.contact_frames), contact_vertices=self.contact_vertices,
                  f_vertices=self.f_vertices, contact_active=self.contact_active, zmp=self.zmp, com=self.com,
                  joint_names=np.array(self.joint_names), robot=np.array(self.robot))

    def rows(self, index) -> "Motion":
        """The motion at some instants only (a slice, a stride or a boolean mask over t)."""
        return Motion(self.t[index], self.q[index], self.v[index], self.a[index], self.tau[index],
                      self.contact_frames, self.contact_vertices, self.f_vertices[index],
                      self.contact_active[index], self.zmp[index], self.com[index], self.joint_names,
                      robot=self.robot)

    @classmethod
    def load(cls, path) -> "Motion":
        """Read a motion.npz; a missing file, a missing array or a non-finite value is an InputError."""
        path = Path(path)
        arrays = read_npz(path, "motion.npz", cls._ARRAYS, ("robot",))
        robot = str(arrays.pop("robot", ""))
        for k, a in arrays.items():
            if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                raise InputError(f"{path}: {k}", "contains NaN or infinite values")
        steps = len(arrays["t"])
        for k in ("q", "v", "a", "tau", "f_vertices", "contact_active", "zmp", "com"):
            if len(arrays[k]) != steps:
                raise InputError(f"{path}: {k}", f"expected {steps} rows (one per instant of t), got {len(arrays[k])}")
        if steps < 2:
            raise InputError(f"{path}: t", "expected at least 2 instants")
        return cls(arrays["t"], arrays["q"], arrays["v"], arrays["a"], arrays["tau"],
                   [str(s) for s in arrays["contact_frames"]], arrays["contact_vertices"], arrays["f_vertices"],
                   arrays["contact_active"], arrays["zmp"], arrays["com"], [str(s) for s in arrays["joint_names"]],
                   robot=robot)


def posture_target(reference: ReferenceTrajectory, v_indices: np.ndarray):
    """The reference of the joints with these v indices (ReferenceTrajectory.joints_of)."""
    return reference.joints_of(contiguous_index(np.asarray(v_indices) - 6))


def default_stack(robot: RobotModel, reference: ReferenceTrajectory, posture_kp: float = 100.0,
                  swing_kp: float = 400.0, balance_kp: float = 100.0, feedforward: bool = False,
                  posture_priority: float = POSTURE_PRIORITY, balance_priority: float = BALANCE_PRIORITY,
                  swing_priority: float = SWING_FOOT_PRIORITY, height_priority: float = HEIGHT_PRIORITY,
                  swing_orientation_priority: float = SWING_ORIENTATION_PRIORITY,
                  groups: dict[str, tuple[float | None, float | None]] | None = None, planned: bool = False) -> Stack:
    """Posture on every joint group (one level), contacts from the retargeting's phases made feasible
    (contact_schedules); above the posture, in this order: the balance task (the COM's x-y goes where
    the human's weight is, over the robot's soles), for each sole while it swings the position of its
    swing trajectory (swing.py), the COM height (the reference's), the swinging soles' orientation.
    `balance_kp = 0` leaves the
    balance and height out (the paper's stack). `groups` overrides (priority, kp) of some groups'
    posture (None: keep). `planned`: the reference is a plan (dynamimic.plan), consistent with the
    dynamics and contacts: its contact phases are kept as they are, the balance follows its COM, the
    swing soles its soles, a task holds the base's orientation on its, and the posture adds its q̈* as a
    feed-forward."""
    schedules = phase_schedules(robot, reference) if planned else contact_schedules(robot, reference)
    feedforward = feedforward or planned
    stack = Stack(schedules)
    # One posture task per (priority, kp) of the groups, over their joints in the groups' order: groups
    # of one priority share a level anyway (the same rows), and one task makes them in one pass, where
    # a task per group cost 40 µs of every control step.
    posture: dict[tuple[float, float], list[str]] = {}
    for group in robot.joint_groups:
        priority, kp = (groups or {}).get(group, (None, None))
        posture.setdefault((posture_priority if priority is None else priority, kp or posture_kp), []).append(group)
    for (priority, kp), names in posture.items():
        idx = np.concatenate([robot.group_v_indices(group) for group in names])
        stack.add(PostureTask("posture:" + "+".join(names), idx, posture_target(reference, idx), kp, feedforward),
                  priority)
    if balance_kp > 0:
        # The COM follows the reference's relative to the feet, inside the support (balance.py); its
        # height shifted by what putting the soles on the floor moved the start (a few cm at most).
        z_shift = floor_shift(robot, reference, stack)
        balance = (ComTask("balance:com", [1, 1, 0], reference.com_state, balance_kp) if planned
                   else BalanceTask("balance:com", robot, reference, schedules, balance_kp))
        stack.add(balance, balance_priority)
        stack.add(ComTask("height:com", [0, 0, 1], height_target(reference, z_shift), balance_kp), height_priority)
    for schedule in schedules:
        add_swing_task(stack, robot, reference, schedule, schedules, swing_kp, swing_priority,
                       swing_orientation_priority, planned)
    if planned:
        add_base_orientation_task(stack, robot, reference, posture_kp)
    return stack


def add_base_orientation_task(stack: Stack, robot: RobotModel, reference: ReferenceTrajectory, kp: float,
                              priority: float = BASE_ORIENTATION_PRIORITY) -> None:
    """The root body's (the mocap map's root frame) roll, pitch and yaw follow the reference's. A plan
    fixes them; the COM and the joints do not: on one sole nothing else holds the base, and tracking a
    plan without it, the base turned 0.5 rad away in 1.7 s (05_02) while the COM stayed on its target."""
    root = robot.mocap_root
    stack.add(OperationalTask(f"orientation:{root.frame}", root.frame_id, ORIENTATION,
                              _frame_target(reference, root.frame_id), kp), priority)


def _frame_target(reference: ReferenceTrajectory, frame_id: int):
    """t -> (x_o, ẋ_o, ẍ_o) of a frame of the reference (its spline made now, before the loop asks)."""
    reference.frame(frame_id)
    return lambda t: reference.frame_state(frame_id, t)


def contact_schedules(robot: RobotModel, reference: ReferenceTrajectory) -> list[ContactSchedule]:
    """One schedule per sole: the retargeting's contact phases, with the swings that the balance cannot
    prepare delayed or dropped (steps.feasible_schedules)."""
    return feasible_schedules(phase_schedules(robot, reference))[0]


def phase_schedules(robot: RobotModel, reference: ReferenceTrajectory) -> list[ContactSchedule]:
    """One schedule per sole, exactly the retargeting's contact phases."""
    ref = reference.reference
    return [ContactSchedule.from_phases(c.frame, reference.t, ref.contact[:, ref.contact_frames.index(c.frame)])
            for c in robot.contacts]


def add_swing_task(stack: Stack, robot: RobotModel, reference: ReferenceTrajectory, schedule: ContactSchedule,
                   schedules: list[ContactSchedule], kp: float = 400.0, priority: float = SWING_FOOT_PRIORITY,
                   orientation_priority: float = SWING_ORIENTATION_PRIORITY, planned: bool = False) -> None:
    """Track the sole's reference trajectory while it swings, stepping relative to the other soles of
    `schedules` and landing at rest (swing.SwingTrajectory; a plan's sole as it is, `planned`): its
    position at `priority`, its orientation at `orientation_priority`. The tasks' window follows the
    stack's schedule during the run (stack.WhileSwinging), since the inverse dynamics may delay a
    lift-off or a touch-down."""
    ws = schedule.windows
    if not ws or len(ws) > 1 or np.isfinite(ws[0].start) or np.isfinite(ws[-1].end):   # it ever swings
        frame_id = robot.frame_id(schedule.frame)
        name, window = f"swing:{schedule.frame}", [WhileSwinging(stack, schedule.frame)]
        stack.tasks = [e for e in stack.tasks if not e.task.name.startswith(name)]
        if planned:   # (a plan's swing steps where the robot's soles are, lands at rest, and moves the COM with it)
            target = _frame_target(reference, frame_id)
            stack.add(OperationalTask(name, frame_id, POSITION, target, kp), priority, window)
            stack.add(OperationalTask(f"{name}:orientation", frame_id, ORIENTATION, target, kp), orientation_priority, window)
            return
        stance = {robot.frame_id(s.frame): s for s in schedules if s.frame != schedule.frame}
        trajectory = SwingTrajectory(frame_id, schedule, reference, stance)
        stack.add(SwingTask(name, trajectory, POSITION, kp), priority, window)
        stack.add(SwingTask(f"{name}:orientation", trajectory, ORIENTATION, kp), orientation_priority, window)


def floor_shift(robot: RobotModel, reference: ReferenceTrajectory, stack: Stack) -> float:
    """How far (z, m) the start moved the reference to put the soles on the floor: world targets taken
    from the reference (COM, x_o of an edit) are shifted by as much."""
    return float(start_configuration(robot, reference, stack)[2] - reference.configuration(0.0)[2])


def start_configuration(robot: RobotModel, reference: ReferenceTrajectory, stack: Stack) -> np.ndarray:
    """The first reference configuration with the soles in contact at the start put flat on z = 0
    (see contacts.flat_on_floor: the first frames of a retargeted capture can hold a foot 60° off flat
    while "in contact", and the retargeting's floor is a median over the stance phases), then with its
    COM moved over them (balance.over_the_soles: the loop starts at rest, and must start balanced)."""
    frames = [robot.frame_id(c.frame) for c in stack.contacts if c.active(0.0)]
    return over_the_soles(robot, flat_on_floor(robot, reference.configuration(0.0), frames), frames)


def run_inverse_dynamics(robot: RobotModel, reference: ReferenceTrajectory, stack: Stack,
                         options: DynamicsOptions | None = None, duration: float | None = None,
                         progress: bool | None = None) -> Motion:
    """Integrate the stack at dt from rest in the reference's first configuration (semi-implicit Euler
    on the manifold: v ← v + q̈ dt, q ← integrate(q, v dt))."""
    options = options or DynamicsOptions()
    duration = reference.duration if duration is None else min(duration, reference.duration)
    steps = int(round(duration / options.dt)) + 1
    model = robot.model
    frames = [c.frame for c in robot.contacts]
    n_vert = {len(c.vertices) for c in robot.contacts}
    if len(n_vert) != 1:
        raise ValueError(f"robot {robot.name}: every sole needs the same number of vertices for motion.npz")
    nvtx = n_vert.pop()
    idyn = InverseDynamics(robot, stack, options, duration)
    performable = Performability(robot, options)
    # Start at rest in the first reference configuration: the retargeted velocity at the first sample
    # is a finite difference of the capture's first frames, not consistent with the soles' contacts.
    q = start_configuration(robot, reference, stack)
    reference.start_from(q)
    reference.on_grid(options.dt)
    v = np.zeros(model.nv)
    Q, V, A, TAU, ZMP, COM = (np.zeros((steps, d)) for d in (model.nq, model.nv, model.nv, model.nv - 6, 3, 3))
    f_vertices = np.zeros((steps, len(frames), nvtx, 3))
    active = np.zeros((steps, len(frames)), dtype=bool)
    times = np.zeros(steps)
    failures = 0
    # (what every iteration reads bound once: the loop's own work is ~10 % of a step)
    column = {frame: j for j, frame in enumerate(frames)}
    dt, clock, com = options.dt, time.perf_counter, idyn.views.com
    bar = progress_over(range(steps), "inverse dynamics", "step", progress)
    for k in bar:
        t = k * dt
        start = clock()
        res = idyn.step(t, q, v)
        times[k] = clock() - start
        if res.physical_violation > PHYSICAL_TOL:
            cause = (f"the HQP failed ({res.solution.message})" if not res.solution.ok else
                     "the HQP's answer (reported optimal)")
            raise DivergenceError(t, f"at t = {t:.3f} s {cause} breaks the dynamics, contact or force rows "
                                  f"(level {res.physical_level!r}) by {res.physical_violation:.2g}, so no "
                                  "physical step exists for the stack here")
        failures += not res.solution.ok
        Q[k], V[k], A[k], TAU[k], COM[k] = q, v, res.a, res.tau, com
        for frame, f in res.forces.items():
            j = column[frame]
            active[k, j] = True
            f_vertices[k, j] = f
        ZMP[k, :2] = res.zmp if res.zmp is not None else com[:2]
        performable.check(t, res, idyn)
        v, step, fastest = advance(v, res.a, dt)   # v + a dt, v dt, max |v|
        q = pin.integrate(model, q, step)
        if not (fastest < MAX_SPEED and q[2] > MIN_BASE_HEIGHT):   # (False for NaN and inf too)
            raise DivergenceError(t, f"the motion diverged at t = {t:.3f} s (base height {q[2]:.2f} m, largest "
                                  f"speed {fastest:.0f}): the stack could not keep the robot balanced")
    return Motion(np.arange(steps) * dt, Q, V, A, TAU, frames,
                  np.array([idyn.surfaces[f].vertices for f in frames]), f_vertices, active, ZMP, COM,
                  robot.actuated_joint_names, failures, times, robot.name)


class Performability:
    """Raises a DivergenceError where a joint's torque has stayed beyond its URDF limit for
    TORQUE_EXCESS_SPAN, a sole in contact has slid MAX_SOLE_SLIP from where its contact began or is
    MAX_SOLE_LIFT above the floor, a swing sole has not reached the floor MAX_LANDING_DELAY after its
    landing, or a joint is MAX_LIMIT_EXCESS beyond its position limit (where joint limits are on)."""

    def __init__(self, robot: RobotModel, options: DynamicsOptions):
        limits = robot.model.effortLimit[6:]
        self.names = robot.actuated_joint_names
        self.limits = np.where(limits > 0, limits, np.inf) if options.torque_limits else np.full(len(limits), np.inf)
        self._lowest = -self.limits
        self.over = np.zeros(len(limits), dtype=int)   # consecutive steps over the limit, per joint
        self.any_over = False
        self.span = max(1, int(round(TORQUE_EXCESS_SPAN / options.dt)))
        model = robot.model
        self.position_limits = (model.lowerPositionLimit[7:], model.upperPositionLimit[7:]) if options.joint_limits else None

    def check(self, t: float, res, idyn: InverseDynamics) -> None:
        # (cheap where nothing is wrong: one compiled pass a check, the joint or sole picked only to say which)
        if largest_excess(res.tau, self._lowest, self.limits)[0] > 0.0 or self.any_over:
            self.over = np.where(np.abs(res.tau) > self.limits, self.over + 1, 0)
            self.any_over = bool(self.over.any())
        if self.any_over and self.over.max() >= self.span:
            j = int(np.argmax(self.over))
            raise DivergenceError(t, f"at t = {t:.3f} s {self.names[j]} has needed more than its torque limit "
                                  f"for {TORQUE_EXCESS_SPAN * 1e3:.0f} ms ({res.tau[j]:.0f} N.m, "
                                  f"{abs(res.tau[j]) / self.limits[j]:.1f} times it): the stack could not keep the "
                                  "motion performable")
        if self.position_limits is not None:
            excess, j = largest_excess(idyn.state.q[7:], *self.position_limits)
            if excess > MAX_LIMIT_EXCESS:
                raise DivergenceError(t, f"at t = {t:.3f} s {self.names[j]} is {excess * 1e3:.0f} mrad beyond its position "
                                      "limit: the stack could not keep the motion performable")
        for frame, contact in idyn.active.items():
            x, y, z = idyn.state.pose(contact.frame_id)[1].tolist()
            x0, y0, z0 = contact.anchor_position
            slip = math.hypot(x - x0, y - y0)
            if slip > MAX_SOLE_SLIP:
                raise DivergenceError(t, f"at t = {t:.3f} s {frame} has slid {slip * 1e3:.0f} mm on the floor while "
                                      "in contact: the stack could not keep the motion performable")
            lift = z - z0
            if lift > MAX_SOLE_LIFT:
                raise DivergenceError(t, f"at t = {t:.3f} s {frame} is in contact {lift * 1e3:.0f} mm above the "
                                      "floor: the stack could not keep the motion performable")
        for frame, due in idyn.waiting.items():
            if t - due > MAX_LANDING_DELAY:
                raise DivergenceError(t, f"at t = {t:.3f} s {frame}, due to land at {due:.3f} s, has not reached the "
                                      "floor: the stack could not keep the motion performable")
