"""Crocoddyl's FDDP (or DDP) with soft penalties — the paper's baseline (§IV, eq. 32), on the native
problem of `solvers.crocoddyl_problem` (hard terms as penalties ``w_g‖r‖²``, the torque box as control
limits with SolverBoxFDDP / SolverBoxDDP)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from problems import validation as check
from solvers.base import Problem, Solver, SolverOptions
from solvers.crocoddyl_problem import RK4_COST_MODES, NativeSolve, build_problem, is_control_box
from solvers.result import Result


# -- trace -----------------------------------------------------------------------------------
def _make_callback(sink: list, user: Callable | None):
    import crocoddyl

    class TraceCallback(crocoddyl.CallbackAbstract):
        def __init__(self):
            crocoddyl.CallbackAbstract.__init__(self)

        def __call__(self, solver):
            entry = dict(iter=len(sink), cost=float(solver.cost), primal_residual=float(solver.ffeas),
                         dual_residual=float(solver.stop), mu=math.nan, alpha=float(solver.stepLength),
                         rho=float(solver.preg), dreg=float(solver.dreg), dV=float(solver.dV),
                         dVexp=float(solver.dVexp), merit=math.nan)
            sink.append(entry)
            if user is not None:
                user(entry)

    return TraceCallback()


# -- the plug-in ---------------------------------------------------------------------------------
SOLVER_VARIANTS = ("fddp", "ddp")


@dataclass
class CrocoddylOptions(SolverOptions):
    """`configs/solver/crocoddyl_fddp.yaml`."""

    solver_name = "crocoddyl_fddp"

    penalty_weight: float = 600.0  #: w_g: hard terms cost w_g‖r‖² (eq. 32)
    variant: str = "fddp"  #: fddp (SolverFDDP) | ddp (SolverDDP); Box variants when the task has a torque box
    max_iter: int = 500
    th_stop: float = 1e-9  #: Crocoddyl's stopping threshold
    reg_init: float | None = None  #: initial regularization; None = Crocoddyl's default
    rk4_cost: str = "node"  #: rk4 only: node | quadrature
    nthreads: int = 1
    verbose: bool = False

    def validate(self) -> None:
        check.choice("solver.variant", self.variant, SOLVER_VARIANTS)
        check.choice("solver.rk4_cost", self.rk4_cost, RK4_COST_MODES)
        check.real("solver.penalty_weight", self.penalty_weight, gt=0)
        check.integer("solver.max_iter", self.max_iter, ge=0)
        check.real("solver.th_stop", self.th_stop, gt=0)
        check.real("solver.reg_init", self.reg_init, ge=0, none=True)
        check.integer("solver.nthreads", self.nthreads, ge=1)
        check.boolean("solver.verbose", self.verbose)


class CrocoddylFDDP(Solver):
    """Crocoddyl FDDP/DDP on the native problem compiled from the spec; hard terms as penalties."""

    name = "crocoddyl_fddp"
    penalty = True
    transcription = "native"
    schemes = ("euler", "rk4")
    Options = CrocoddylOptions

    def build(self, spec, integrator_name: str, dt):
        return build_problem(spec, integrator_name, dt, penalty_weight=self.opt.penalty_weight,
                             rk4_cost=self.opt.rk4_cost, nthreads=self.opt.nthreads, control_limits=True)

    def prepare(self, problem: Problem, callback=None) -> None:
        import crocoddyl

        o = self.opt
        native = self.build(problem.spec, problem.integrator, problem.dt)
        # a task with a torque box: the box-constrained variants (projected Newton on the control box). Read
        # from the task, not from `has_control_limits`: Crocoddyl fills u_lb/u_ub from the URDF's effort limits
        # on every model, and the paper's baseline is the plain FDDP
        boxed = any(is_control_box(t) for t in problem.spec.terms)
        solver = {("fddp", False): crocoddyl.SolverFDDP, ("ddp", False): crocoddyl.SolverDDP,
                  ("fddp", True): crocoddyl.SolverBoxFDDP, ("ddp", True): crocoddyl.SolverBoxDDP}[
                      (o.variant, boxed)](native)
        solver.th_stop = o.th_stop
        self._trace: list[dict] = []
        cbs = [_make_callback(self._trace, callback)]
        if o.verbose:
            cbs.append(crocoddyl.CallbackVerbose())
        solver.setCallbacks(cbs)
        extra = () if o.reg_init is None else (float(o.reg_init),)
        self._job = NativeSolve(solver, problem.xs0, problem.us0, o.max_iter, self._trace, self.name, extra,
                                why_stopped=lambda: f"Crocoddyl stopped after {len(self._trace)} iterations "
                                f"(regularization reached its maximum {solver.reg_max:g})")

    def run(self) -> None:
        self._job.run()

    def result(self) -> Result:
        return self._job.result()
