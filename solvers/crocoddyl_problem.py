"""The task in Crocoddyl's terms: a native shooting problem built from a problem spec, shared by the
Crocoddyl plug-in (solvers/crocoddyl_fddp.py, penalties) and mim-solvers' CSQP (solvers/csqp.py, constraints).

The problem spec's terms are compiled into a *native* Crocoddyl shooting problem:
``StateMultibody``, free forward dynamics (``DifferentialActionModelFreeFwdDynamics``)
with the robot's actuation, one cost manager per node, integrated at ``dt`` with
``IntegratedActionModelEuler`` (semi-implicit Euler, the same scheme as the suite's ``euler``)
or Crocoddyl's RK4. Hard terms become penalties ``w_g ‖r‖²`` (paper eq. 32, no ½)
with ``w_g = penalty_weight``: exactly what ``transcribe(..., hard_as_penalty=True,
penalty_weight=w_g)`` builds. Crocoddyl's quadratic activation is ``½‖r‖²``, so the
Crocoddyl cost weight of a hard term is ``2 w_g``; soft terms ``½ w‖r‖²`` keep ``w``.
A hard box ``lower ≤ r ≤ upper`` (the task's limits) is the penalty ``w_g‖r − Π(r)‖²``
(``ActivationModelQuadraticBarrier``: the same function as the transcription's), except a
box on the control itself, which becomes the action models' control limits and switches the
solver to ``SolverBoxFDDP`` / ``SolverBoxDDP`` (projected Newton steps on the control box).

Objective bookkeeping, so the Crocoddyl total cost equals the transcription's:

* a running node's cost is multiplied by ``dt`` inside ``IntegratedActionModel*``;
  running (integral) terms already carry that ``dt`` in the transcription, point
  terms at a running node (a waypoint at ``t < T``) do not, so their Crocoddyl
  weight is ``w/dt``;
* the terminal node is evaluated with ``calc(data, x)``, which does not scale by dt;
* Crocoddyl's RK4 model integrates the running cost along its four RK stages; the
  transcription evaluates ``ℓ(x_t, u_t)`` at the node. With ``rk4_cost: node``
  (default) a small action model takes the dynamics from
  ``IntegratedActionModelRK`` (no costs) and the cost from an Euler model at the
  node, so the objective is the transcription's exactly; ``rk4_cost: quadrature``
  uses Crocoddyl's RK cost quadrature as is (a different objective).

Gains: Crocoddyl's rollout is ``u = ū − k − K(x ⊖ x̄)``; ``Result.K`` follows the
suite's convention ``δu = K δx`` and is therefore ``−solver.K`` (`NativeSolve`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import numpy as np

from solvers.base import UnsupportedProblem
from solvers.result import Result

# Note: import crocoddyl before mim_solvers (its wheel resolves shared libraries that way).


# -- residual builders: one per Term class ------------------------------------------
@dataclass
class CrocoTerm:
    """A term compiled for Crocoddyl: residual model and activation weights (None = plain ½‖r‖²)."""

    residual: object
    weights: np.ndarray | None = None


def _state_reference(robot, q=None, v=None) -> np.ndarray:
    import pinocchio as pin

    q = pin.neutral(robot.model) if q is None else np.asarray(q, float)
    v = np.zeros(robot.nv) if v is None else np.asarray(v, float)
    return np.concatenate([q, v])


def _control_effort(term, robot, state, nu):
    import crocoddyl

    target = np.asarray(term.target, float).ravel()
    if target.size:
        return CrocoTerm(crocoddyl.ResidualModelControl(state, target))
    return CrocoTerm(crocoddyl.ResidualModelControl(state, nu))


def _gravity_compensated_effort(term, robot, state, nu):
    import crocoddyl

    if robot.nu != robot.nv:
        raise ValueError(f"term {term.name!r} ({type(term).__name__}) needs a fully actuated robot; "
                         f"{robot.name} has nu={robot.nu}, nv={robot.nv}")
    return CrocoTerm(crocoddyl.ResidualModelControlGrav(state, nu))


def _joint_velocity(term, robot, state, nu):
    import crocoddyl

    target = np.asarray(term.target, float).ravel()
    xref = _state_reference(robot, v=target if target.size else None)
    weights = np.concatenate([np.zeros(robot.nv), np.ones(robot.nv)])  # rows of x ⊖ xref: (δq, δv)
    return CrocoTerm(crocoddyl.ResidualModelState(state, xref, nu), weights)


def _configuration_target(term, robot, state, nu):
    import crocoddyl

    xref = _state_reference(robot, q=np.asarray(term.target, float).ravel())
    wq = np.ones(robot.nv) if term.selection is None else np.isin(np.arange(robot.nv), term.selection).astype(float)
    return CrocoTerm(crocoddyl.ResidualModelState(state, xref, nu), np.concatenate([wq, np.zeros(robot.nv)]))


def _frame_position(term, robot, state, nu):
    import crocoddyl

    fid = robot.frame_id(term.frame)
    return CrocoTerm(crocoddyl.ResidualModelFrameTranslation(state, fid, np.asarray(term.target, float).ravel(), nu))


def _joint_position(term, robot, state, nu):
    import crocoddyl

    target = np.asarray(term.target, float).ravel()
    xref = _state_reference(robot, q=target if target.size else np.zeros(robot.nq))
    return CrocoTerm(crocoddyl.ResidualModelState(state, xref, nu), np.concatenate([np.ones(robot.nv), np.zeros(robot.nv)]))


def _frame_velocity(term, robot, state, nu):
    import crocoddyl
    import pinocchio as pin

    fid = robot.frame_id(term.frame)
    res = crocoddyl.ResidualModelFrameVelocity(state, fid, pin.Motion.Zero(), pin.ReferenceFrame.LOCAL, nu)
    return CrocoTerm(res, np.array([1.0, 1, 1, 0, 0, 0]) if term.linear_only else None)


def _builders() -> dict:
    from problems.terms import (ConfigurationTarget, ControlEffort, FramePosition, FrameVelocity,
                                GravityCompensatedEffort, JointPosition, JointVelocity)

    return {
        ControlEffort: _control_effort,
        GravityCompensatedEffort: _gravity_compensated_effort,
        JointVelocity: _joint_velocity,
        ConfigurationTarget: _configuration_target,
        FramePosition: _frame_position,
        FrameVelocity: _frame_velocity,
        JointPosition: _joint_position,
    }


#: Term class -> builder(term, robot, state, nu) -> CrocoTerm (filled on first use)
RESIDUAL_BUILDERS: dict = {}


def compile_term(term, robot, state, nu) -> CrocoTerm:
    """The Crocoddyl residual of ``term`` (looked up along the class hierarchy)."""
    if not RESIDUAL_BUILDERS:
        RESIDUAL_BUILDERS.update(_builders())
    for cls in type(term).__mro__:
        if cls in RESIDUAL_BUILDERS:
            return RESIDUAL_BUILDERS[cls](term, robot, state, nu)
    raise UnsupportedProblem(f"term {term.name!r} of type {type(term).__name__} has no Crocoddyl residual; "
                              f"supported: {sorted(c.__name__ for c in RESIDUAL_BUILDERS)}")


def _cost_model(state, compiled: CrocoTerm):
    import crocoddyl

    if compiled.weights is None:
        return crocoddyl.CostModelResidual(state, compiled.residual)
    return crocoddyl.CostModelResidual(state, crocoddyl.ActivationModelWeightedQuad(compiled.weights), compiled.residual)


def _constraint_model(state, compiled: CrocoTerm):
    """Equality ``r = 0`` as mim-solvers wants it: bounds ``0 ≤ r ≤ 0`` (rows with zero
    activation weight are unconstrained: bounds ±∞)."""
    import crocoddyl

    nr = compiled.residual.nr
    lb, ub = np.zeros(nr), np.zeros(nr)
    if compiled.weights is not None:
        free = compiled.weights == 0
        lb[free], ub[free] = -np.inf, np.inf
    return crocoddyl.ConstraintModelResidual(state, compiled.residual, lb, ub)


def residual_box(term, compiled: CrocoTerm) -> tuple[np.ndarray, np.ndarray]:
    """The box ``lower ≤ r ≤ upper`` of an inequality term on its Crocoddyl residual's rows: the term's
    rows are the rows of weight 1 (in order), the others are free (±∞)."""
    nr = compiled.residual.nr
    if compiled.weights is None:
        return term.bounds(nr)
    sel = compiled.weights != 0
    lo, up = np.full(nr, -np.inf), np.full(nr, np.inf)
    lo[sel], up[sel] = term.bounds(int(sel.sum()))
    return lo, up


def _box_cost_model(state, term, compiled: CrocoTerm):
    """``½‖r − Π(r)‖²`` (ActivationModelQuadraticBarrier): the distance to the box, zero inside."""
    import crocoddyl

    act = crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(*residual_box(term, compiled)))
    return crocoddyl.CostModelResidual(state, act, compiled.residual)


def is_control_box(term) -> bool:
    """A box on the control itself (``ControlEffort`` without target): native control limits for
    SolverBoxFDDP."""
    from problems.terms import ControlEffort

    return type(term) is ControlEffort and term.inequality and not np.size(term.target)


# -- actuation ---------------------------------------------------------------------
def _make_actuation(robot, state):
    """ActuationModelFull for ``B = I``; a constant selection ``τ = B u`` otherwise (acrobot)."""
    import crocoddyl

    if robot.nu == robot.nv and np.array_equal(robot.B, np.eye(robot.nv)):
        return crocoddyl.ActuationModelFull(state)
    if robot.has_free_flyer and robot.actuated == list(range(6, robot.nv)):
        return crocoddyl.ActuationModelFloatingBase(state)
    return _selection_actuation_class()(state, robot.B)


@lru_cache(maxsize=None)
def _selection_actuation_class():
    """The actuation model class (defined on first use: crocoddyl is imported only when a peer runs)."""
    import crocoddyl

    class ActuationModelSelection(crocoddyl.ActuationModelAbstract):
        """``τ = B u`` with a constant actuation matrix ``B`` (nv × nu)."""

        def __init__(self, state, B):
            crocoddyl.ActuationModelAbstract.__init__(self, state, B.shape[1])
            self.B = np.asarray(B, float)
            self.B_pinv = np.linalg.pinv(self.B)

        def calc(self, data, x, u=None):
            if u is not None:
                data.tau[:] = self.B @ u

        def calcDiff(self, data, x, u=None):
            if u is not None:
                data.dtau_du[...] = self.B.reshape(data.dtau_du.shape)

        def commands(self, data, x, tau):
            data.u[:] = self.B_pinv @ tau

        def torqueTransform(self, data, x, u):
            data.Mtau[...] = self.B_pinv.reshape(data.Mtau.shape)

    return ActuationModelSelection


# -- RK4 with the cost at the node -----------------------------------------------------
@lru_cache(maxsize=None)
def _node_cost_rk_class():
    """Action model: dynamics of ``dynamics`` (RK4, no cost), cost of ``cost`` (Euler, at the node)."""
    import crocoddyl

    class NodeCostData(crocoddyl.ActionDataAbstract):
        def __init__(self, model):
            crocoddyl.ActionDataAbstract.__init__(self, model)
            self.dyn = model.dynamics.createData()
            self.cst = model.cost.createData()

    class ActionModelNodeCost(crocoddyl.ActionModelAbstract):
        def __init__(self, dynamics, cost):
            crocoddyl.ActionModelAbstract.__init__(self, dynamics.state, dynamics.nu, cost.nr)
            self.dynamics, self.cost = dynamics, cost

        def createData(self):
            return NodeCostData(self)

        def calc(self, data, x, u=None):
            if u is None:
                self.cost.calc(data.cst, x)
                data.xnext[:] = x
            else:
                self.dynamics.calc(data.dyn, x, u)
                self.cost.calc(data.cst, x, u)
                data.xnext[:] = data.dyn.xnext
            data.cost = data.cst.cost

        def calcDiff(self, data, x, u=None):
            c = data.cst
            if u is None:
                self.cost.calcDiff(c, x)
                data.Lx[:] = c.Lx
                data.Lxx[...] = c.Lxx
                return
            self.dynamics.calcDiff(data.dyn, x, u)
            self.cost.calcDiff(c, x, u)
            d = data.dyn
            data.Fx[...] = d.Fx
            data.Fu[...] = np.reshape(d.Fu, data.Fu.shape)
            data.Lx[:] = c.Lx
            data.Lu[:] = c.Lu
            data.Lxx[...] = c.Lxx
            data.Luu[...] = np.reshape(c.Luu, data.Luu.shape)
            data.Lxu[...] = np.reshape(c.Lxu, data.Lxu.shape)

    return ActionModelNodeCost


def _euler(dam_cost, dam_free, dt, rk4_cost):
    import crocoddyl

    return crocoddyl.IntegratedActionModelEuler(dam_cost, dt)


def _rk4(dam_cost, dam_free, dt, rk4_cost):
    import crocoddyl

    if rk4_cost == "quadrature":
        return crocoddyl.IntegratedActionModelRK(dam_cost, crocoddyl.RKType.four, dt)
    dyn = crocoddyl.IntegratedActionModelRK(dam_free, crocoddyl.RKType.four, dt)
    return _node_cost_rk_class()(dyn, crocoddyl.IntegratedActionModelEuler(dam_cost, dt))


#: integrator name -> builder of a running action model
INTEGRATED_MODELS: dict[str, Callable] = {"euler": _euler, "rk4": _rk4}
RK4_COST_MODES = ("node", "quadrature")


# -- the shooting problem ----------------------------------------------------------------
def node_terms(spec, dt: float, penalty_weight: float = 600.0) -> list[list]:
    """For nodes 0..N, the `problems.spec.ScheduledTerm` (hard terms as penalties) active there."""
    from problems.spec import horizon_steps, term_schedule

    N = horizon_steps(spec.T, dt)
    schedule = term_schedule(spec, dt, hard_as_penalty=True, penalty_weight=penalty_weight, N=N)
    nodes = [[] for _ in range(N + 1)]
    for sched in schedule:
        for k in sched.running + ((N,) if sched.terminal else ()):
            nodes[k].append(sched)
    return nodes


def build_problem(spec, integrator_name: str, dt: float, *, penalty_weight: float = 600.0,
                  hard_as: str = "penalty", rk4_cost: str = "node", nthreads: int = 1, control_limits: bool = False):
    """Native Crocoddyl ``ShootingProblem`` of ``spec``.

    ``hard_as``: ``penalty`` (``w_g‖r‖²`` costs, eq. 32; a box term ``w_g‖r − Π(r)‖²``) or
    ``constraint`` (``0 ≤ r ≤ 0``, a box ``lower ≤ r ≤ upper``, for mim-solvers).
    ``control_limits``: a box on the control becomes the action models' ``u_lb``/``u_ub`` (for
    SolverBoxFDDP) instead of a penalty.
    """
    import crocoddyl

    if integrator_name not in INTEGRATED_MODELS:
        raise ValueError(f"Crocoddyl integrator must be one of {sorted(INTEGRATED_MODELS)}, got {integrator_name!r}")
    if hard_as not in ("penalty", "constraint"):
        raise ValueError(f"hard_as must be 'penalty' or 'constraint', got {hard_as!r}")
    if rk4_cost not in RK4_COST_MODES:
        raise ValueError(f"solver.rk4_cost must be one of {list(RK4_COST_MODES)}, got {rk4_cost!r}")
    robot = spec.robot
    state = crocoddyl.StateMultibody(robot.model)
    actuation = _make_actuation(robot, state)
    nu = actuation.nu
    nodes = node_terms(spec, dt, penalty_weight)
    N = len(nodes) - 1
    compiled = {}  # term name -> CrocoTerm (a residual model can be shared by nodes)

    def dam_for(k: int, with_costs: bool = True):
        costs = crocoddyl.CostModelSum(state, nu)
        constraints = crocoddyl.ConstraintModelManager(state, nu) if hard_as == "constraint" else None
        u_box = None
        for sched in nodes[k] if with_costs else []:
            term = sched.term
            if k == N and term.uses_control:
                raise ValueError(f"term {term.name!r} depends on the control and cannot apply at t = T")
            if term.name not in compiled:
                compiled[term.name] = compile_term(term, robot, state, nu)
            ct = compiled[term.name]
            if term.hard and term.inequality and constraints is not None:
                constraints.addConstraint(term.name, crocoddyl.ConstraintModelResidual(state, ct.residual,
                                                                                       *residual_box(term, ct)))
                continue
            if term.hard and constraints is not None:
                constraints.addConstraint(term.name, _constraint_model(state, ct))
                continue
            if term.inequality and control_limits and is_control_box(term):
                u_box = term.bounds(nu)
                continue
            # the schedule's c‖r‖² is Crocoddyl's w·½‖r‖² (its activation has the ½), times dt at a running node
            # (IntegratedActionModel): w = 2c, divided by dt for a point term at a running node
            w = 2.0 * sched.coefficient
            if k < N and not sched.dt_scaled:
                w = w / dt
            model = _box_cost_model(state, term, ct) if term.inequality else _cost_model(state, ct)
            costs.addCost(term.name, model, float(w))
        if constraints is not None:
            dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs, constraints)
        else:
            dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
        if u_box is not None:
            dam.u_lb, dam.u_ub = u_box
        return dam

    make = INTEGRATED_MODELS[integrator_name]
    free = dam_for(0, with_costs=False) if integrator_name == "rk4" else None
    running = [make(dam_for(k), free, dt, rk4_cost) for k in range(N)]
    terminal = crocoddyl.IntegratedActionModelEuler(dam_for(N), 0.0)
    problem = crocoddyl.ShootingProblem(np.asarray(spec.x0, float), running, terminal)
    if problem.nthreads != int(nthreads):  # problems with Python nodes are single-threaded already
        problem.nthreads = int(nthreads)
    return problem


def as_array(seq) -> np.ndarray:
    """A Crocoddyl list of vectors (xs, us, K) as one float array."""
    return np.array([np.asarray(a, float) for a in seq])


class NativeSolve:
    """One ``solver.solve`` of a Crocoddyl-style solver (Crocoddyl, mim-solvers) from the guess: `run` is the
    solve alone (what the harness times), `result` its `Result` — status from the returned flag and the
    iteration count (``solver.iter`` when ``count_iterations``, else the trace length), a raised exception
    as the ``error`` status, ``why_stopped()`` explaining a stop short of ``max_iter``."""

    def __init__(self, solver, xs0, us0, max_iter: int, trace: list, name: str, extra_args=(),
                 why_stopped: Callable[[], str] = str, count_iterations: bool = False):
        self.solver, self.xs0, self.us0, self.max_iter = solver, xs0, us0, int(max_iter)
        self.trace, self.name, self.extra_args = trace, name, tuple(extra_args)
        self.why_stopped, self.count_iterations = why_stopped, count_iterations
        self.converged, self.error = None, None

    def run(self) -> None:
        try:
            self.converged = self.solver.solve(list(self.xs0), list(self.us0), self.max_iter, False, *self.extra_args)
        except Exception as exc:  # noqa: BLE001 — a crashed solve is a record, not a crash
            self.error = exc

    def result(self) -> Result:
        if self.error is not None:
            return Result(status="error", xs=self.xs0, us=self.us0, iterations=len(self.trace), trace=self.trace,
                          message=f"{type(self.error).__name__}: {self.error}", solver=self.name)
        solver = self.solver
        xs, us = as_array(solver.xs), as_array(solver.us)
        iterations = int(solver.iter) if self.count_iterations else len(self.trace)
        if self.converged:
            status, message = "converged", ""
        elif max(iterations, len(self.trace)) >= self.max_iter:
            status, message = "max_iter", ""
        else:
            status, message = "diverged", self.why_stopped()
        K = -as_array(solver.K).reshape(len(us), us.shape[1], -1)
        return Result(status=status, xs=xs, us=us, iterations=iterations, trace=self.trace, K=K, message=message,
                      solver=self.name)
