"""A problem specification (robot + terms + horizon) and its transcription with an
integrator into the implicit OCP of `problems/ocp.py`."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from problems.joint_path_guess import JointPath
from problems.ocp import OCP
from problems.robot import Robot
from problems.terms import RUNNING, Term


@dataclass
class ProblemSpec:
    """What is solved: data only (no solver, no integrator)."""

    name: str
    robot: Robot
    T: float  # horizon [s]
    q0: np.ndarray
    v0: np.ndarray
    terms: list[Term]
    tolerance: float = 1e-6  #: a hard task constraint counts as met when |r|∞ ≤ tolerance
    contact_frames: list[str] = field(default_factory=list)  # feet held fixed (constrained integrator)
    info: dict[str, Any] = field(default_factory=dict)  # waypoints etc., for reports
    #: integrator names the task is meaningful with (None = any), e.g. contact tasks need the
    #: constrained variational integrator; checked by `check_integrator` before any solve
    integrators: tuple[str, ...] | None = None
    #: the shared initial guess: None holds the initial state at gravity compensation; a path is tracked
    #: through the OCP's dynamics rows (`problems.joint_path_guess.JointPath`)
    guess_path: JointPath | None = None

    def check_integrator(self, integrator) -> None:
        if self.integrators is not None and integrator.name not in self.integrators:
            raise ValueError(f"problem {self.name!r} supports integrator in {list(self.integrators)}, "
                             f"got {integrator.name!r}")

    @property
    def x0(self) -> np.ndarray:
        return np.concatenate([self.q0, self.v0])

    def stages_of(self, term: Term, dt: float, N: int | None = None) -> list[int]:
        """Stage indices of a term on the grid of step ``dt`` (``N`` is the terminal node; pass it when
        known, it is ``horizon_steps(T, dt)``)."""
        N = horizon_steps(self.T, dt) if N is None else N
        if term.times == RUNNING:
            return list(range(N))
        out = []
        for t in term.times:
            k = round(float(t) / dt)
            if abs(k * dt - float(t)) > 1e-9 * max(1.0, abs(t)) or not 0 <= k <= N:
                raise ValueError(f"term {term.name!r}: time {t} is not on the grid of dt={dt} over T={self.T}")
            out.append(k)
        return out


def horizon_steps(T: float, dt: float) -> int:
    """N = T/dt, which must be a whole number."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    N = round(T / dt)
    if N < 1 or abs(N * dt - T) > 1e-9 * max(1.0, T):
        raise ValueError(f"T={T} is not a multiple of dt={dt}")
    return N


def penalty_coefficient(term, hard_as_penalty: bool, penalty_weight: float) -> float:
    """``c`` in a term's cost ``c‖r‖²``: a soft term costs ``w/2‖r‖²``; a hard term turned into a
    penalty costs ``w_g‖r‖²`` (paper eq. 32, no ½). Running terms are then scaled by Δt."""
    return penalty_weight if (term.hard and hard_as_penalty) else 0.5 * term.weight


@dataclass(frozen=True)
class ScheduledTerm:
    """One term of a task on the grid of a time step: where it applies and what it costs there. The one
    schedule the transcription, the DDP residual model and the Crocoddyl builder read."""

    term: Term
    running: tuple[int, ...]  #: running stages k < N where it applies
    terminal: bool  #: it applies at the terminal node N
    hard: bool  #: a constraint (equality, or a box when ``term.inequality``); False = a cost
    coefficient: float  #: ``c`` of the cost ``c‖r‖²`` (``c‖r − Π(r)‖²`` for a box turned into a penalty)
    dt_scaled: bool  #: at a running stage the cost is ``Δt c‖r‖²`` (a running integral), else ``c‖r‖²``

    def running_weight(self, dt: float) -> float:
        """The factor of ``‖r‖²`` at a running stage: ``c·Δt`` or ``c``."""
        return self.coefficient * (dt if self.dt_scaled else 1.0)


def term_schedule(spec: ProblemSpec, dt: float, *, hard_as_penalty: bool = False, penalty_weight: float = 600.0,
                  N: int | None = None) -> list[ScheduledTerm]:
    """Every term of ``spec`` on the grid of ``dt`` (``N = T/dt`` computed once), in the spec's order.
    ``hard_as_penalty``: hard terms become the penalty ``w_g‖r‖²`` (paper eq. 32)."""
    N = horizon_steps(spec.T, dt) if N is None else N
    out = []
    for term in spec.terms:
        stages = spec.stages_of(term, dt, N)
        out.append(ScheduledTerm(term=term, running=tuple(k for k in stages if k < N), terminal=N in stages,
                                 hard=term.hard and not hard_as_penalty,
                                 coefficient=penalty_coefficient(term, hard_as_penalty, penalty_weight),
                                 dt_scaled=term.integral))
    return out


def transcribe(spec: ProblemSpec, integrator, dt: float, *, hard_as_penalty: bool = False,
               penalty_weight: float = 600.0, compile: bool = False, cache_dir: str | None = None) -> OCP:
    """Build the implicit OCP: dynamics ``F`` from ``integrator``, terms as costs / constraints.

    ``hard_as_penalty`` turns every hard term into ``w_g‖r‖²`` (paper eq. 32) for the
    penalty-based baselines, a hard box into ``w_g‖r − Π(r)‖²`` (its distance to the box);
    the harness still measures the hard-constraint errors.

    Hard boxes ``lower ≤ r ≤ upper`` are the last ``n_inequality`` stage-constraint rows, with
    per-stage bounds ``stage_lower``, ``stage_upper`` (``(−inf, inf)`` where the term is off).
    """
    robot = spec.robot
    N = horizon_steps(spec.T, dt)
    space = integrator.state_space(robot, spec)
    nx, nu, nq, nv = space.nx, robot.nu, robot.nq, robot.nv
    x, y, u = ca.SX.sym("x", nx), ca.SX.sym("y", nx), ca.SX.sym("u", nu)
    # Δt is a stage parameter, not a constant: one compiled function serves every time step
    dt_p = ca.SX.sym("dt")
    q, v = x[:nq], x[nq:nq + nv]

    term_params = []  # numeric terminal targets, in parameter order
    run_cost, run_cons, run_labels = 0, [], []
    ineq_cons, ineq_labels, ineq_bounds = [], [], []  # hard boxes: rows after the equality path rows
    fin_cost, fin_cons, fin_labels = 0, [], []
    p_run, p_fin = [dt_p], []  # symbolic parameter pieces
    stage_values = []  # (stage indices, column offset, values) to fill the numeric parameter arrays
    for sched in term_schedule(spec, dt, hard_as_penalty=hard_as_penalty, penalty_weight=penalty_weight, N=N):
        term, hard, coef, running, terminal = sched.term, sched.hard, sched.coefficient, list(sched.running), sched.terminal
        target = np.asarray(term.target, float).ravel()
        if running:
            flag, tgt = ca.SX.sym(f"{term.name}_on"), ca.SX.sym(f"{term.name}_tgt", target.size)
            r = term.residual(robot, q, v, u, tgt)
            if hard and term.inequality:
                ineq_cons.append(flag * r)
                ineq_labels += [term.name] * r.numel()
                ineq_bounds.append((running, *term.bounds(r.numel())))
            elif hard:
                run_cons.append(flag * r)
                run_labels += [term.name] * r.numel()
            else:  # a cost; a box as a penalty costs w_g‖r − Π_[lower, upper](r)‖², the distance to the box
                scale = dt_p if sched.dt_scaled else 1.0
                run_cost = run_cost + flag * (coef * scale) * ca.sumsqr(box_distance(term, r) if term.inequality else r)
            offset = sum(int(pp.numel()) for pp in p_run)
            p_run += [flag, tgt]
            stage_values.append((running, offset, np.concatenate([[1.0], target])))
        if terminal:
            if term.uses_control:
                raise ValueError(f"term {term.name!r} depends on the control and cannot apply at t = T")
            if term.inequality:
                raise ValueError(f"term {term.name!r}: bounds (lower/upper) apply at running stages only, "
                                 f"not at t = T")
            tgt = ca.SX.sym(f"{term.name}_tgtT", target.size)
            r = term.residual(robot, q, v, ca.DM.zeros(nu), tgt)
            if hard:
                fin_cons.append(r)
                fin_labels += [term.name] * r.numel()
            else:
                fin_cost = fin_cost + coef * ca.sumsqr(r)
            p_fin.append(tgt)
            term_params.append(target)
    p = ca.vertcat(*p_run)
    pT = ca.vertcat(*p_fin) if p_fin else ca.SX.sym("pT", 0)
    params = np.zeros((N, int(p.numel())))
    params[:, 0] = dt
    for stages, offset, values in stage_values:
        # the target is set on every stage (a valid point even where the term is off, so a
        # residual such as a quaternion log stays finite); the flag selects the active stages
        params[:, offset + 1:offset + values.size] = values[1:]
        params[np.asarray(stages), offset] = 1.0
    n_ineq = sum(int(c.numel()) for c in ineq_cons)
    lower, upper = np.full((N, n_ineq), -np.inf), np.full((N, n_ineq), np.inf)
    col = 0
    for stages, lo, up in ineq_bounds:  # stages where the term is off keep (−inf, inf): never active
        lower[np.asarray(stages), col:col + lo.size] = lo
        upper[np.asarray(stages), col:col + lo.size] = up
        col += lo.size
    Fxuy = integrator.residual_expr(robot, spec, x, u, y, dt_p)
    cons = ca.vertcat(Fxuy, *run_cons, *ineq_cons)
    xT = x
    return OCP(
        space=space, nu=nu, dt=dt, x0=integrator.initial_state(robot, spec),
        stage_cost=ca.Function("l", [x, u, p], [run_cost + 0 * ca.sum1(u)]),
        stage_constraint=ca.Function("c", [x, u, y, p], [cons]),
        terminal_cost=ca.Function("h", [xT, pT], [fin_cost + 0 * ca.sum1(xT)]),
        terminal_constraint=ca.Function("cT", [xT, pT], [ca.vertcat(*fin_cons) if fin_cons else ca.SX(0, 1)]),
        stage_params=params, terminal_params=np.concatenate(term_params) if term_params else np.zeros(0),
        n_dynamics=int(Fxuy.numel()), constraint_labels=["dynamics"] * int(Fxuy.numel()) + run_labels + ineq_labels,
        n_inequality=n_ineq, stage_lower=lower, stage_upper=upper,
        explicit_step=integrator.step(robot, spec, dt) if integrator.explicit else None,
        terminal_labels=fin_labels, name=spec.name, compile=compile, cache_dir=cache_dir,
    )


def box_distance(term: Term, r):
    """``r − Π_[lower, upper](r)`` (symbolic): zero inside the box, the signed excess outside."""
    lo, up = (ca.DM(b) for b in term.bounds(r.numel()))
    return r - ca.fmin(ca.fmax(r, lo), up)


def initial_guess(spec: ProblemSpec, ocp: OCP) -> tuple[np.ndarray, np.ndarray]:
    """The one guess policy every solver gets: the initial state held over the horizon
    and the gravity-compensating control at ``q0`` (least squares through ``B``), or the task's
    joint path (``spec.guess_path``) with inverse-dynamics controls."""
    if spec.guess_path is not None:
        return spec.guess_path.guess(spec.robot, ocp)
    xs = np.tile(ocp.x0, (ocp.N + 1, 1))
    us = np.tile(spec.robot.gravity_compensation(spec.q0), (ocp.N, 1))
    return xs, us
