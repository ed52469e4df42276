"""The look-ahead stage: the whole clip planned in receding windows, stitched into one trajectory.

A window of WINDOW s of knots is solved by BoxFDDP from the previous window's answer where they overlap
(its state at the window's first knot is the start: the stitched trajectory is one multiple-shooting
answer, continuous) and a guess beyond (_guess); its first COMMIT s are kept.
Windows bound the memory (Crocoddyl's data is a few MB a knot for Talos) and let the solver see
WINDOW − COMMIT s past what it commits: a weight shift, a landing or a torque peak coming.
"""

from __future__ import annotations

import resource
import time
from dataclasses import dataclass, field

import crocoddyl
import numpy as np
import pinocchio as pin

from ..control.balance import over_the_soles
from ..control.contacts import flat_on_floor
from ..control.stack import ContactSchedule
from ..retarget.solver import ReferenceMotion
from ..robot.model import RobotModel
from .check import PlanError, violations
from .contacts import MAX_SLIDE, ContactPlan, down_from_the_start, grounded_schedules, make_contact_plan
from .ocp import LOCAL, KnotModels, Margins, Weights
from .targets import KnotTargets, knot_targets, manifold_sampler

DT = 0.01          # s between knots
WINDOW = 2.0       # s of knots a window solves
COMMIT = 1.0       # s of them it keeps
MAX_ITER = 40      # BoxFDDP iterations a window
RETRY_ITER = 60    # and more where its answer is no motion yet (_acceptable)
MAX_DEFECT = 1e-6  # the largest gap between shooting knots a window's answer may keep
MAX_BARRIER = 100.0   # a window whose barrier terms cost more (its constraints broken: a fall) is no answer
MAX_ROOT_ERROR = 0.5   # m: a plan whose root body strays this far (x-y) from the reference's follows it no more
GUESS_FADE = 0.2   # s (_guess)
GUESS_CONTACT = 0.1   # s (_guess)
START_BLEND = 0.5  # s: the reference starts at rest where the robot stands (targets.knot_targets)
# How the 1 kHz stack reads a plan (run_reshaped's arguments): as it is, smooth, consistent and starting
# at rest where the robot stands: no low-pass, no blend from the start.
TRACKED = {"smoothing_hz": None, "start_blend": 0.0}


@dataclass
class Plan:
    """The planned motion at the knots: q, v (N), a, τ and the soles' wrenches (N − 1; LOCAL frame)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    wrenches: np.ndarray          # (N − 1, C, 6), zero where a sole is off the floor
    contacts: ContactPlan
    targets: KnotTargets
    info: dict = field(default_factory=dict)   # metrics.json's `plan`

    def as_reference(self, robot: RobotModel) -> ReferenceMotion:
        """The plan as a reference for the 1 kHz stack: its configurations and its contact phases."""
        return ReferenceMotion(self.t.copy(), self.q.copy(), 1.0 / self.contacts.dt, robot.actuated_joint_names,
                               self.contacts.contact_table(), [c.frame for c in robot.contacts])


def plan_motion(robot: RobotModel, reference: ReferenceMotion, duration: float | None = None,
                weights: Weights = Weights(), margins: Margins = Margins(), threads: int = 2) -> Plan:
    """Plan the reference (the retargeting, as the stack reads it: low-passed) over its first `duration`
    s (all by default). Raises PlanError where no plan close to it exists (check.violations)."""
    clock = time.perf_counter()
    t = reference.t - reference.t[0]
    end = float(t[-1]) if duration is None else min(float(duration), float(t[-1]))
    knots = int(round(end / DT)) + 1
    reference_q = manifold_sampler(robot, t, reference.q)
    contacts, start_q = _contact_plan(robot, reference, reference_q, knots)
    frames = sorted({link.frame_id for link in robot.mocap_map} | {c.frame_id for c in robot.contacts})
    targets = knot_targets(robot, reference_q, np.arange(knots) * DT, start_q, START_BLEND, frames, frames,
                           contacts.anchors())
    models = KnotModels(robot, contacts, targets, weights, margins)
    xs, us, a, wrenches, windows = _solve_windows(models, knots, start_q, threads)
    X = np.array(xs)
    plan = Plan(np.arange(knots) * DT, X[:, :robot.nq], X[:, robot.nq:], a, np.array(us), wrenches, contacts, targets)
    _check_root(robot, plan)
    plan.info = _info(windows, knots, contacts, time.perf_counter() - clock)
    plan.info["violations"] = violations(robot, plan)
    return plan


def _contact_plan(robot: RobotModel, reference: ReferenceMotion, reference_q, knots: int):
    """(the contact plan, the start configuration): the soles down at the start put flat on the floor
    and the COM over them; a PlanError where the human travels where the robot's kept soles cannot."""
    schedules, grounding = grounded_schedules(robot, reference)
    human = [ContactSchedule(s.frame, list(s.windows)) for s in schedules]
    grounding += down_from_the_start(schedules, START_BLEND)
    down = [robot.contacts[i].frame_id for i, s in enumerate(schedules) if s.active(0.0)]
    if not down:
        raise PlanError(0.0, "no sole of the reference is on the floor at the start")
    start_q = over_the_soles(robot, flat_on_floor(robot, reference_q(0.0), down), down)
    contacts = make_contact_plan(robot, schedules, reference_q, DT, knots, start_q, human)
    contacts.changes[:0] = grounding
    for distance, k, sole in contacts.human_slides():
        contacts.changes.append({"sole": robot.contacts[sole].frame, "at_s": round(k * DT, 4),
                                 "change": f"step not taken: from here the reference's sole travels {distance:.2f} m "
                                           "in a stance that the robot keeps"})
        if distance > MAX_SLIDE:
            raise PlanError(k * DT, f"the reference's {robot.contacts[sole].frame} has travelled {distance:.2f} m while "
                            f"the robot must keep it down (more than {MAX_SLIDE} m: a step too short or too fast to "
                            "take, or a flight, carries the human where the robot's feet cannot follow)")
    return contacts, start_q


def _info(windows: list[dict], knots: int, contacts: ContactPlan, wall: float) -> dict:
    """metrics.json's `plan` (its `violations` added by the caller)."""
    work = sum(w["iterations"] * w["knots"] for w in windows)
    return {"solver": "crocoddyl BoxFDDP", "dt_s": DT, "knots": knots, "window_s": WINDOW, "commit_s": COMMIT,
            "max_iterations": MAX_ITER, "windows": windows,
            "iterations": int(sum(w["iterations"] for w in windows)),
            "converged": all(w["converged"] for w in windows), "wall_s": round(wall, 3),
            "costs": {kind: round(sum(w["committed_costs"].get(kind, 0.0) for w in windows), 6)
                      for kind in sorted({kind for w in windows for kind in w["committed_costs"]})},
            "peak_memory_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
            "us_per_knot_iteration": round(sum(w["solve_s"] for w in windows) * 1e6 / max(1, work), 1),
            "contact_changes": contacts.changes}


def _solve_windows(models: KnotModels, knots: int, start_q: np.ndarray, threads: int):
    """BoxFDDP over each window in turn (the module's doc); the stitched xs (knots) and us (knots − 1)."""
    nv = models.robot.nv
    xs = [np.concatenate([start_q, np.zeros(nv)])] * knots   # (beyond the last window's answer: _guess)
    us: list[np.ndarray | None] = [None] * (knots - 1)
    a = np.zeros((knots - 1, nv))
    wrenches = np.zeros((knots - 1, len(models.robot.contacts), 6))
    soles = [c.frame for c in models.robot.contacts]
    window, commit = int(round(WINDOW / DT)), int(round(COMMIT / DT))
    first, known, report = 0, 0, []   # known: the last knot of the last window's answer
    while first < knots - 1:
        last = min(first + window, knots - 1)
        keep = last if last == knots - 1 else first + commit
        xs[known + 1:last + 1] = _guess(models, xs[known], known, range(known + 1, last + 1))
        problem = crocoddyl.ShootingProblem(xs[first], [models.running(k) for k in range(first, last)],
                                            models.terminal(last))
        problem.nthreads = threads
        guess_us = list(problem.quasiStatic(xs[first:last]))
        guess_us = [u if u is not None else np.clip(g, *models.u_bounds) for u, g in zip(us[first:last], guess_us)]
        solver = crocoddyl.SolverBoxFDDP(problem)
        solver.th_stop = 1e-5 * (last - first)
        started = time.perf_counter()
        converged = solver.solve(xs[first:last + 1], guess_us, MAX_ITER, False, 1e-9)
        retried = not _acceptable(solver, problem)
        if retried:   # again from there, regularised from the start: a guess far off wastes the first
            # iterations raising the regularisation, or ends them at its ceiling
            converged = solver.solve(list(solver.xs), list(solver.us), RETRY_ITER, False, 1.0)
        elapsed = time.perf_counter() - started
        _check_window(solver, problem, first, last)
        xs[first:last + 1] = [np.array(x) for x in solver.xs]   # (kept to `keep`, the rest a guess)
        known = last
        us[first:last] = [np.array(u) for u in solver.us]
        problem.calc(solver.xs, solver.us)   # (the datas at the answer: the last trial step may have been refused)
        for k in range(first, keep):
            data = problem.runningDatas[k - first].differential
            a[k] = data.xout
            for name, c in data.multibody.contacts.contacts.todict().items():
                wrenches[k, soles.index(name)] = c.f.vector
        report.append({"start_s": round(first * DT, 3), "end_s": round(last * DT, 3), "knots": last - first,
                       "iterations": int(solver.iter) + (MAX_ITER if retried else 0), "converged": bool(converged),
                       "retried": retried, "cost": float(solver.cost), "solve_s": round(elapsed, 3),
                       "committed_costs": term_costs(problem, range(keep - first))})
        first = keep
        del solver, problem   # (before the next window's models are made: the peak memory is one window's)
    return xs, us, a, wrenches, report



def _guess(models: KnotModels, x_known: np.ndarray, known: int, knots) -> list[np.ndarray]:
    """States past the last answer (knot `known`), knot after knot from there: the reference's velocity,
    changed the least (in the velocity metric) so that the soles on the floor at that knot move toward
    their footholds (closing their error over GUESS_CONTACT s) and no faster, integrated; the answer's
    difference from the reference's velocity at `known` fading over GUESS_FADE s. The reference itself
    is no guess there (a pose over no support: its quasi-static torques break every cone), nor the last
    state held (a moving state stopped dead), nor the reference's moves applied to the robot (05_02's
    leap carried the stance soles 40 cm off their footholds: the contacts' Baumgarte terms then asked
    for tens of m/s², and BoxFDDP never left that guess)."""
    robot, targets, contacts = models.robot, models.targets, models.plan
    model, data, nq = robot.model, robot.model.createData(), robot.nq
    q, v_offset = x_known[:nq].copy(), x_known[nq:] - targets.v[known]
    fade = int(round(GUESS_FADE / DT))
    out = []
    for k in knots:
        v = targets.v[k] + max(0.0, 1.0 - (k - known) / fade) * v_offset
        stances = contacts.in_contact(k)
        if stances:
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            J, want = [], []
            for stance in stances:
                frame_id = robot.contacts[stance.sole].frame_id
                J.append(pin.getFrameJacobian(model, data, frame_id, LOCAL))
                want.append(-pin.log6(stance.foothold.inverse() * data.oMf[frame_id]).vector / GUESS_CONTACT)
            J = np.vstack(J)
            v = v + np.linalg.lstsq(J, np.concatenate(want) - J @ v, rcond=1e-6)[0]
        q = pin.integrate(model, q, v * DT)
        q[7:] = np.clip(q[7:], robot.q_lower[7:], robot.q_upper[7:])
        out.append(np.concatenate([q, v]))
    return out


# The cost terms that are constraints (ocp.KnotModels' names), and what they hold
BARRIER_NAMES = {"cone": "soles' friction and centre-of-pressure cones", "limits": "joint limits",
                 "above-floor": "swinging soles' clearance of the floor"}
BARRIERS = tuple(BARRIER_NAMES)


def term_costs(problem, knots: range | None = None) -> dict[str, float]:
    """Each cost term's share of the problem's cost at its current datas (calc), summed over its kind
    (the part of its name before ':', as ocp.KnotModels names them), over `knots` (all by default)."""
    totals: dict[str, float] = {}
    datas = problem.runningDatas
    for k in knots if knots is not None else range(len(datas)):
        dt = problem.runningModels[k].dt
        for name, item in datas[k].differential.costs.costs.todict().items():
            kind = name.split(":")[0]
            totals[kind] = totals.get(kind, 0.0) + dt * item.cost
    return totals


def _acceptable(solver, problem) -> bool:
    """Whether an answer is a motion: its shooting gaps closed, its barrier terms (the constraints of
    BARRIERS) grazed at most (a fall in the rollout breaks its cones by hundreds of N)."""
    gap = max(float(np.abs(f).max()) for f in solver.fs)
    if not (gap <= MAX_DEFECT and np.isfinite(solver.cost)):
        return False
    problem.calc(solver.xs, solver.us)
    terms = term_costs(problem)
    return sum(terms.get(kind, 0.0) for kind in BARRIERS) <= MAX_BARRIER


def _check_window(solver, problem, first: int, last: int) -> None:
    """A PlanError where a window's answer is no motion (_acceptable); it names the first knot whose
    barriers are out of bounds, or that of the largest gap, and the constraint most broken."""
    if _acceptable(solver, problem):
        return
    gaps = np.array([np.abs(f).max() for f in solver.fs])
    per_knot = [term_costs(problem, range(k, k + 1)) for k in range(len(problem.runningDatas))]
    barrier = np.array([sum(t.get(kind, 0.0) for kind in BARRIERS) for t in per_knot])
    over = np.flatnonzero(barrier > MAX_BARRIER / len(barrier))
    worst = int(np.argmax(gaps[1:])) if gaps.max() > MAX_DEFECT else int(over[0] if over.size else np.argmax(barrier))
    terms = term_costs(problem)
    broken = max(BARRIERS, key=lambda kind: terms.get(kind, 0.0))
    raise PlanError((first + worst) * DT, f"the optimisation over [{first * DT:.2f}, {last * DT:.2f}] s found no "
                    f"motion close to it (after {solver.iter} BoxFDDP iterations, shooting gaps up to "
                    f"{gaps.max():.2g}, its {BARRIER_NAMES[broken]} broken from here: barrier cost "
                    f"{terms.get(broken, 0.0):.3g}): the reference asks for more than the robot's dynamics, contacts "
                    "and limits allow")


def _check_root(robot: RobotModel, plan: Plan) -> None:
    """A PlanError where the root body (the mocap map's, the hips) is MAX_ROOT_ERROR from the reference's
    on the floor's plane (in height a jump's flight is followed as far as a sole kept down allows)."""
    root = robot.mocap_root
    model, data = robot.model, robot.model.createData()
    for k, q in enumerate(plan.q):
        pin.framesForwardKinematics(model, data, q)
        error = np.linalg.norm((data.oMf[root.frame_id].translation - plan.targets.positions[root.frame_id][k])[:2])
        if error > MAX_ROOT_ERROR:
            raise PlanError(plan.t[k], f"the robot's {root.frame} is {error:.2f} m from the reference's (at most "
                            f"{MAX_ROOT_ERROR} m): the reference travels faster than the robot's steps can follow")
