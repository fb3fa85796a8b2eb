"""mim-solvers' CSQP (constrained SQP with an ADMM QP solver over Crocoddyl's shooting problem).

Same explicit transcription as the Crocoddyl baseline (`solvers/crocoddyl_fddp.py`:
native Crocoddyl residual models per node, semi-implicit Euler at ``dt``), but the
hard task terms are *equality constraints* — ``ConstraintModelResidual`` with
``lower = upper = 0`` (mim-solvers rejects Crocoddyl's ``nh`` equality API) — and
only the soft terms are costs. The objective is therefore exactly
``transcribe(spec, integrator, dt).values(xs, us).total_cost``.

Line search: mim-solvers' default filter line search accepts full Gauss–Newton
steps that blow the dynamics gaps up from the suite's non-dynamic initial guess
(UR5, dt = 0.1: max_iter on seeds 0–2, seed 2 diverges to cost 1e7); the default
here is its ℓ₁ merit line search with the penalty set from the multipliers
(``use_filter_line_search: false``, ``mu_dynamic = mu_constraint = −1``), which
converges on those seeds to the optimum IPOPT/IDDP find.

Convergence is mim-solvers' own test: the KKT residual (∞-norm of the Lagrangian
gradient, the dynamics gaps and the ℓ₁ constraint violation) below
``termination_tolerance``; the solver also returns (unconverged) when its filter line
search finds no step, reported here as ``diverged``.
"""
from __future__ import annotations

import math

from dataclasses import dataclass


from problems import validation as check
from solvers.base import Problem, Solver, SolverOptions
from solvers.crocoddyl_problem import NativeSolve, build_problem
from solvers.result import Result


def _make_callback(sink: list, user):
    import crocoddyl  # noqa: F401  (loads the shared libraries mim_solvers links against)
    import mim_solvers

    class TraceCallback(mim_solvers.CallbackAbstract):
        def __init__(self):
            mim_solvers.CallbackAbstract.__init__(self)

        def __call__(self, solver, solver_type=None):
            entry = dict(iter=len(sink), cost=float(solver.cost), primal_residual=float(solver.gap_norm),
                         constraint_norm=float(solver.constraint_norm), dual_residual=float(solver.KKT),
                         mu=math.nan, alpha=float(solver.stepLength), rho=float(solver.preg),
                         qp_iters=int(solver.qp_iters), merit=float(solver.merit))
            sink.append(entry)
            if user is not None:
                user(entry)

    return TraceCallback()


@dataclass
class CSQPOptions(SolverOptions):
    """`configs/solver/csqp.yaml`."""

    solver_name = "csqp"

    max_iter: int = 500
    termination_tolerance: float = 1e-6
    eps_abs: float = 1e-6
    eps_rel: float = 0.0
    max_qp_iters: int = 1000
    use_filter_line_search: bool = False
    mu_dynamic: float = -1.0  #: < 0 = from the multipliers
    mu_constraint: float = -1.0
    nthreads: int = 1
    verbose: bool = False

    def validate(self) -> None:
        check.integer("solver.max_iter", self.max_iter, ge=0)
        check.real("solver.termination_tolerance", self.termination_tolerance, gt=0)
        check.real("solver.eps_abs", self.eps_abs, ge=0)
        check.real("solver.eps_rel", self.eps_rel, ge=0)
        if self.eps_abs == 0 and self.eps_rel == 0:
            raise ValueError("solver.eps_abs and solver.eps_rel cannot both be 0 (the QP would never meet its tolerance)")
        check.integer("solver.max_qp_iters", self.max_qp_iters, ge=1)
        check.boolean("solver.use_filter_line_search", self.use_filter_line_search)
        check.real("solver.mu_dynamic", self.mu_dynamic)
        check.real("solver.mu_constraint", self.mu_constraint)
        check.integer("solver.nthreads", self.nthreads, ge=1)
        check.boolean("solver.verbose", self.verbose)


class CSQP(Solver):
    """mim-solvers SolverCSQP; hard task terms as equality constraints, explicit Euler dynamics."""

    name = "csqp"
    penalty = False
    transcription = "native"
    schemes = ("euler",)
    Options = CSQPOptions

    def build(self, spec, integrator_name: str, dt):
        return build_problem(spec, integrator_name, dt, hard_as="constraint", nthreads=self.opt.nthreads)

    def prepare(self, problem: Problem, callback=None) -> None:
        import crocoddyl  # noqa: F401
        import mim_solvers

        o = self.opt
        solver = mim_solvers.SolverCSQP(self.build(problem.spec, problem.integrator, problem.dt))
        solver.termination_tolerance = float(o.termination_tolerance)
        solver.eps_abs, solver.eps_rel = float(o.eps_abs), float(o.eps_rel)
        solver.max_qp_iters = int(o.max_qp_iters)
        solver.use_filter_line_search = bool(o.use_filter_line_search)
        solver.mu_dynamic, solver.mu_constraint = float(o.mu_dynamic), float(o.mu_constraint)
        self._trace: list[dict] = []
        cbs = [_make_callback(self._trace, callback)]
        if o.verbose:
            cbs.append(mim_solvers.CallbackVerbose())
        solver.setCallbacks(cbs)
        self._job = NativeSolve(solver, problem.xs0, problem.us0, o.max_iter, self._trace, self.name,
                                why_stopped=lambda: f"CSQP stopped at iteration {solver.iter} "
                                "(no acceptable step or QP failure)", count_iterations=True)

    def run(self) -> None:
        self._job.run()

    def result(self) -> Result:
        return self._job.result()
