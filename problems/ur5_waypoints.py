"""UR5 waypoints (paper §IV, "pick-and-place"): the end-effector passes through
``p₀`` at ``t₀`` and ``p₁`` at ``t₁``, reaches ``p_T`` at ``T`` and the arm is at
rest there; all hard constraints. Waypoints are drawn reproducibly by ``seed``
as end-effector positions of random configurations (hence reachable)."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from problems import validation as check
from problems.inverse_kinematics import frame_position_ik
from problems.joint_path_guess import JointPath
from problems.robot import Robot
from problems.spec import ProblemSpec
from problems.terms import (ControlEffort, FramePosition, FrameVelocity, GravityCompensatedEffort, JointPosition,
                            JointVelocity)

#: the shared initial guesses (``problem.initial_guess``)
GUESSES = ("rest", "waypoint_ik")
#: the limits a task can switch on (``problem.limits``): hard boxes on every running stage
LIMITS = ("effort", "velocity", "position")


def sample_waypoints(robot: Robot, frame: str, q_center: np.ndarray, spread: float, n: int, seed: int,
                     min_height: float) -> np.ndarray:
    """``n`` end-effector positions of configurations ``q_center + U(−spread, spread)``,
    rejecting those below ``min_height`` (the table)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(10000):
        q = q_center + rng.uniform(-spread, spread, size=q_center.size)
        p = robot.frame_position(q, frame)
        if p[2] >= min_height:
            out.append(p)
            if len(out) == n:
                return np.array(out)
    raise ValueError(f"could not sample {n} waypoints above problem.min_height={min_height:g} m in 10000 draws "
                     f"with problem.waypoint_spread={spread:g}: lower problem.min_height")


def build(seed: int = 0, T: float = 1.0, waypoint_times: Sequence[float] = (0.3, 0.7),
          q0: Sequence[float] = (0.0, -1.2, 1.5, -1.9, -1.57, 0.0), ee_frame: str = "tool0",
          waypoint_spread: float = 0.8, min_height: float = 0.05, control_weight: float = 1e-2,
          velocity_weight: float = 0.1, terminal_rest: str = "joint_velocity", effort: str = "gravity_compensated",
          tolerance: float = 1e-6, limits: Sequence[str] = (), effort_limit: Sequence[float] | None = None,
          velocity_limit: Sequence[float] | None = None, position_lower: Sequence[float] | None = None,
          position_upper: Sequence[float] | None = None, initial_guess: str = "rest") -> ProblemSpec:
    """``terminal_rest``: ``joint_velocity`` (v_N = 0) or ``ee_velocity`` (6D end-effector
    twist = 0). Both mean "at rest" away from singularities; see paper/PROTOCOL.md.
    ``effort``: running cost on ``u − g(q)`` (``gravity_compensated``) or on ``u`` (``torque``).
    ``limits``: any of `LIMITS`, hard boxes at every running stage: ``|u| ≤ effort_limit``,
    ``|v| ≤ velocity_limit``, ``position_lower ≤ q ≤ position_upper``; a limit left None is the
    URDF's (Pinocchio's ``effortLimit``, ``velocityLimit``, ``lower/upperPositionLimit``).
    ``initial_guess``: ``rest`` (q0 held, gravity compensation) or ``waypoint_ik`` (a clamped cubic
    spline through an IK configuration of each waypoint, `waypoint_path`)."""
    check.task_common(T, tolerance, control_weight=control_weight, velocity_weight=velocity_weight)
    check.integer("seed", seed)
    waypoint_times = check.increasing_times("problem.waypoint_times", waypoint_times, 2, T)
    check.real("problem.waypoint_spread", waypoint_spread, ge=0)
    check.real("problem.min_height", min_height)
    check.choice("problem.terminal_rest", terminal_rest, ("joint_velocity", "ee_velocity"))
    check.choice("problem.effort", effort, ("gravity_compensated", "torque"))
    check.choice("problem.initial_guess", initial_guess, GUESSES)
    robot = Robot("ur5")
    q0 = check.vector("problem.q0", q0, robot.nq, f"robot ur5: nq = {robot.nq}")
    if not isinstance(ee_frame, str) or not robot.model.existFrame(ee_frame):
        raise ValueError(f"problem.ee_frame must be a frame of robot ur5 (e.g. tool0, ee_link, wrist_3_link), "
                         f"got {ee_frame!r}")
    limit_terms = _limit_terms(robot, limits, effort_limit, velocity_limit, position_lower, position_upper)
    pts = sample_waypoints(robot, ee_frame, q0, waypoint_spread, 3, seed, min_height)
    rest = {
        "joint_velocity": lambda: JointVelocity("terminal_rest", times=[T], hard=True, target=np.zeros(robot.nv)),
        "ee_velocity": lambda: FrameVelocity("terminal_rest", times=[T], hard=True, frame=ee_frame),
    }
    if terminal_rest not in rest:
        raise ValueError(f"problem.terminal_rest must be one of {sorted(rest)}, got {terminal_rest!r}")
    efforts = {"gravity_compensated": GravityCompensatedEffort, "torque": ControlEffort}
    if effort not in efforts:
        raise ValueError(f"problem.effort must be one of {sorted(efforts)}, got {effort!r}")
    terms = [
        efforts[effort]("control", weight=control_weight),
        JointVelocity("velocity", weight=velocity_weight, target=np.zeros(robot.nv)),
        FramePosition("waypoint_0", times=[waypoint_times[0]], hard=True, target=pts[0], frame=ee_frame),
        FramePosition("waypoint_1", times=[waypoint_times[1]], hard=True, target=pts[1], frame=ee_frame),
        FramePosition("terminal_position", times=[T], hard=True, target=pts[2], frame=ee_frame),
        rest[terminal_rest](),
        *limit_terms,
    ]
    path = None if initial_guess == "rest" else waypoint_path(robot, ee_frame, q0, pts, (*waypoint_times, T))
    return ProblemSpec(name="ur5_waypoints", robot=robot, T=T, q0=q0, v0=np.zeros(robot.nv), terms=terms,
                       tolerance=tolerance, info={"waypoints": pts.tolist(), "seed": seed}, guess_path=path)


def waypoint_path(robot: Robot, frame: str, q0: np.ndarray, points: np.ndarray, times: Sequence[float]) -> JointPath:
    """The joint path of ``initial_guess: waypoint_ik``: from ``q0`` at ``t = 0`` through an IK solution of each
    waypoint at its time, each found from the previous knot (least-norm steps: the nearest branch)."""
    knots, q = [tuple(q0)], q0
    for p in points:
        q, err = frame_position_ik(robot, frame, p, q)
        if err > 1e-6:
            raise ValueError(f"problem.initial_guess=waypoint_ik: no IK solution for waypoint {p.tolist()} "
                             f"(residual {err:.2e} m)")
        knots.append(tuple(q))
    return JointPath(times=(0.0, *map(float, times)), configurations=tuple(knots))


def _limit_terms(robot: Robot, limits, effort_limit, velocity_limit, position_lower, position_upper) -> list:
    """The hard boxes of ``problem.limits`` (see `build`), checked before anything is built."""
    if isinstance(limits, str) or not all(isinstance(k, str) for k in limits):
        raise ValueError(f"problem.limits must be a list of names from {list(LIMITS)}, got {limits!r}")
    unknown = [k for k in limits if k not in LIMITS]
    if unknown:
        raise ValueError(f"problem.limits entries must be in {list(LIMITS)}, got {unknown}")
    model, nv = robot.model, robot.nv

    def limit(key, value, default, positive=True):
        vec = check.vector(f"problem.{key}", default if value is None else value, nv, f"robot ur5: nv = {nv}")
        if positive and not (vec > 0).all():
            raise ValueError(f"problem.{key} must be > 0 entrywise, got {vec.tolist()}")
        return vec

    terms = []
    if "effort" in limits:
        e = limit("effort_limit", effort_limit, model.effortLimit)
        terms.append(ControlEffort("effort_limit", hard=True, lower=-e, upper=e))
    if "velocity" in limits:
        w = limit("velocity_limit", velocity_limit, model.velocityLimit)
        terms.append(JointVelocity("velocity_limit", hard=True, lower=-w, upper=w))
    if "position" in limits:
        lo = limit("position_lower", position_lower, model.lowerPositionLimit, positive=False)
        up = limit("position_upper", position_upper, model.upperPositionLimit, positive=False)
        if not (lo < up).all():
            raise ValueError(f"problem.position_lower must be < problem.position_upper entrywise, "
                             f"got {lo.tolist()} and {up.tolist()}")
        terms.append(JointPosition("position_limit", hard=True, lower=lo, upper=up))
    return terms
