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

import time


from problems import validation as check
from solvers.base import Solver
from solvers.crocoddyl_fddp import _as_array, build_problem, guess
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


class CSQP(Solver):
    """mim-solvers SolverCSQP; hard task terms as equality constraints, explicit Euler dynamics."""

    name = "csqp"
    penalty = False
    integrators = ("euler",)

    _ALLOWED = ("max_iter", "termination_tolerance", "eps_abs", "eps_rel", "max_qp_iters",
                "use_filter_line_search", "mu_dynamic", "mu_constraint", "nthreads", "verbose")

    def __init__(self, max_iter: int = 500, termination_tolerance: float = 1e-6, eps_abs: float = 1e-6,
                 eps_rel: float = 0.0, max_qp_iters: int = 1000, use_filter_line_search: bool = False,
                 mu_dynamic: float = -1.0, mu_constraint: float = -1.0, nthreads: int = 1, verbose: bool = False,
                 **options):
        if options:
            raise ValueError(f"unknown csqp option(s) {sorted(options)}; allowed: {sorted(self._ALLOWED)}")
        check.integer("solver.max_iter", max_iter, ge=0)
        check.real("solver.termination_tolerance", termination_tolerance, gt=0)
        check.real("solver.eps_abs", eps_abs, ge=0)
        check.real("solver.eps_rel", eps_rel, ge=0)
        if eps_abs == 0 and eps_rel == 0:
            raise ValueError("solver.eps_abs and solver.eps_rel cannot both be 0 (the QP would never meet its tolerance)")
        check.integer("solver.max_qp_iters", max_qp_iters, ge=1)
        check.boolean("solver.use_filter_line_search", use_filter_line_search)
        check.real("solver.mu_dynamic", mu_dynamic)  # < 0 = from the multipliers
        check.real("solver.mu_constraint", mu_constraint)
        check.integer("solver.nthreads", nthreads, ge=1)
        check.boolean("solver.verbose", verbose)
        super().__init__(max_iter=max_iter, termination_tolerance=termination_tolerance, eps_abs=eps_abs,
                         eps_rel=eps_rel, max_qp_iters=max_qp_iters, use_filter_line_search=use_filter_line_search,
                         mu_dynamic=mu_dynamic, mu_constraint=mu_constraint, nthreads=nthreads, verbose=verbose)

    def build(self, spec, integrator, dt):
        self.check_integrator(integrator)
        return build_problem(spec, integrator.name, dt, hard_as="constraint", nthreads=self.options["nthreads"])

    def solve_problem(self, spec, integrator, dt, callback=None) -> Result:
        import crocoddyl  # noqa: F401
        import mim_solvers

        o = self.options
        problem = self.build(spec, integrator, dt)
        xs0, us0 = guess(spec, integrator, dt)
        solver = mim_solvers.SolverCSQP(problem)
        solver.termination_tolerance = float(o["termination_tolerance"])
        solver.eps_abs, solver.eps_rel = float(o["eps_abs"]), float(o["eps_rel"])
        solver.max_qp_iters = int(o["max_qp_iters"])
        solver.use_filter_line_search = bool(o["use_filter_line_search"])
        solver.mu_dynamic, solver.mu_constraint = float(o["mu_dynamic"]), float(o["mu_constraint"])
        trace: list[dict] = []
        cbs = [_make_callback(trace, callback)]
        if o["verbose"]:
            cbs.append(mim_solvers.CallbackVerbose())
        solver.setCallbacks(cbs)
        max_iter = int(o["max_iter"])
        t0 = time.perf_counter()
        try:
            converged = solver.solve(list(xs0), list(us0), max_iter, False)
        except Exception as exc:  # noqa: BLE001
            return Result(status="error", xs=xs0, us=us0, iterations=len(trace), trace=trace,
                          message=f"{type(exc).__name__}: {exc}", solver=self.name)
        solve_time = time.perf_counter() - t0
        xs, us = _as_array(solver.xs), _as_array(solver.us)
        iterations = int(solver.iter)
        if converged:
            status, message = "converged", ""
        elif iterations >= max_iter:
            status, message = "max_iter", ""
        else:
            status, message = "diverged", f"CSQP stopped at iteration {iterations} (no acceptable step or QP failure)"
        K = -_as_array(solver.K).reshape(len(us), us.shape[1], -1)
        return Result(status=status, xs=xs, us=us, iterations=iterations, trace=trace, K=K, message=message,
                      solver=self.name, timings={"solve": solve_time})
