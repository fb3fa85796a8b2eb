"""Our own penalty-based explicit DDP / FDDP on the suite's shared OCP (the paper's baseline,
re-implemented on the same transcription and derivative code as IDDP).

Problem. ``transcribe(spec, integrator, dt, hard_as_penalty=True, penalty_weight=w_g)``:
hard task terms are penalties ``w_g‖r‖²`` (paper eq. 32) in the stage / terminal costs, and
the only constraints are the dynamics rows ``F(x_t, u_t, x_{t+1}) = 0``.

Dynamics as an explicit map. DDP needs ``x_{t+1} = φ(x_t, u_t)``. Its Jacobians come from
the implicit residual by the implicit function theorem, at the current iterate
``(x_t, u_t, x_{t+1})``::

    f_x = −F_y⁻¹ F_x,   f_u = −F_y⁻¹ F_u,   gap f̄_{t+1} = −F_y⁻¹ F   (tangent at x_{t+1})

i.e. the Newton linearization ``δy = f̄ + f_x δx + f_u δu`` of ``F = 0``. For an explicit
scheme ``F = φ(x, u) ⊖ y``; on a vector space (the UR5) ``F_y = −I`` exactly, so these are
exactly ``φ``'s Jacobians and Crocoddyl's gaps ``f̄_{t+1} = φ(x_t, u_t) ⊖ x_{t+1}``. On a
Lie group with nonzero gaps they are the transported ones (Crocoddyl mixes the tangent
spaces at ``φ`` and ``x_{t+1}``); both coincide on a feasible trajectory.

Q model: Gauss–Newton in the dynamics (no ``V_x·f''`` tensor term), like Crocoddyl. The cost
curvature (option ``hessian``): ``residual`` (default) is Crocoddyl's model, the Gauss–Newton
``2 J_rᵀ J_r`` of the cost residuals, built from the spec's terms with the transcription's
weights (`ResidualGaussNewton`, checked against the OCP's cost); ``cost`` is the OCP's own
exact ``ℓ''`` (what the shared derivative code returns), which differs where a residual is
nonlinear (frame positions, gravity-compensated effort) and can be indefinite there. With
``residual`` this solver reproduces Crocoddyl's iterates on the UR5 (tests/solvers/test_ddp.py); with
``cost`` it follows a different path and may stop in a different local minimum.

Algorithm (Crocoddyl 3's ``SolverDDP`` / ``SolverFDDP``, Mastalli et al. 2020), in the
Crocoddyl sign convention ``u⁺ = u − αk − K(x⁺ ⊖ x)``:

* backward pass: ``Q_uu + ρI`` factorized by Cholesky (failure ⇒ ρ ← ρ·reg_increase and
  retry), ``V_xx + ρI`` (``reg_vxx``), gaps in the value gradient ``V_x += V_xx f̄``
  while the iterate is not (known to be) feasible;
* forward pass: nonlinear rollout through the integrator. Explicit schemes evaluate ``φ``
  (the whole rollout is one CasADi ``mapaccum`` call); implicit ones (variational) solve
  ``F(x, u, y) = 0`` for ``y`` by Newton–Raphson at every stage
  (`problems.dynamics_solve.StageNewton` on the OCP's dynamics rows, warm-started at the linear prediction
  ``x_{t+1} ⊕ (f̄ + f_x δx + f_u δu)``, retried once from the constant-velocity
  prediction). A Newton failure (or a non-finite value) rejects that trial step length;
  failures are counted per iteration in the trace and in total in the result message.
  FDDP keeps the gaps open by ``(1 − α)`` (``x⁺_t = φ(·) ⊕ (α − 1) f̄_t``), DDP closes them
  (pure rollout from ``x̄_0``);
* line search over ``α ∈ {1, ½, …, 2^{1−n_alphas}}`` on the cost, accepting when
  ``ΔV > th_acceptstep·ΔV_exp`` (FDDP: Crocoddyl's expected improvement with gaps,
  ``ΔV_exp = α(d₁ + ½αd₂)``; an ascent prediction is accepted when
  ``ΔV > th_acceptnegstep·ΔV_exp``; DDP accepts any step from an infeasible iterate);
* ρ ← ρ/reg_decrease when ``α > th_stepdec``, ρ ← ρ·reg_increase when ``α ≤ th_stepinc``
  (or no step was accepted); ρ reaching ``reg_max`` ends the solve (``diverged``);
* stop when the accepted step started from a feasible iterate and Crocoddyl's stopping
  criterion ``|d₁ + ½d₂|`` (the expected cost decrease of a full step) is below ``th_stop``.

Trace entry per iteration (Crocoddyl's callback semantics, so it lines up with
``crocoddyl_fddp``): ``cost`` after the step, ``primal_residual`` = max gap ``‖f̄‖∞`` of the
iterate the direction was computed at, ``dual_residual`` = the stopping criterion,
``grad_u`` = ``‖∇_u L‖∞`` (the reduced gradient through the adjoint ``p_t = ℓ_x + f_xᵀ p_{t+1}``),
``alpha`` (the accepted step, 0 when none was), ``reg`` (= ``rho``, ρ after the update), ``dV``,
``dVexp``, ``newton_failures`` (trial steps rejected because a Newton solve failed).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from problems.dynamics_solve import StageNewton
from problems.ocp import OCP
from problems import validation as check
from solvers.base import Problem, Solver, SolverOptions
from solvers.ddp_backward import backward_pass, backward_pass_compiled, reduced_gradient
from solvers.ddp_model import ResidualGaussNewton, linearize
from solvers.ddp_newton_rollout import CompiledNewtonRollout
from solvers.ddp_rollout import make_rollout
from solvers.result import Result

VARIANTS = ("fddp", "ddp")
HESSIANS = ("residual", "cost")
BACKENDS = ("numba", "numpy")


@dataclass
class DDPOptions(SolverOptions):
    """DDP / FDDP constants; defaults are Crocoddyl 3's."""

    solver_name = "ddp"

    variant: str = "fddp"  #: fddp (feasibility-driven, gaps kept open by 1−α) | ddp (classic, closes gaps)
    max_iter: int = 500  #: iteration cap (paper §IV: 500)
    th_stop: float = 1e-9  #: stop when |d₁ + ½d₂| < th_stop after a step from a feasible iterate
    reg_init: float | None = None  #: initial ρ; None = reg_min (Crocoddyl)
    reg_min: float = 1e-9  #: ρ never drops below this
    reg_max: float = 1e9  #: ρ reaching this ends the solve (diverged)
    reg_increase: float = 10.0  #: ρ factor after a failed Cholesky or a step α ≤ th_stepinc
    reg_decrease: float = 10.0  #: ρ divisor after a step α > th_stepdec
    reg_vxx: bool = True  #: add ρI to V_xx too (Crocoddyl), not only to Q_uu
    th_stepdec: float = 0.5  #: step length above which ρ decreases
    th_stepinc: float = 0.01  #: step length at or below which ρ increases
    th_acceptstep: float = 0.1  #: Armijo-like ratio ΔV / ΔV_exp to accept a descent step
    th_acceptnegstep: float = 2.0  #: FDDP: ratio accepting a step whose prediction is an ascent
    th_grad: float = 1e-12  #: |d₁| below this accepts any descent step (flat model)
    n_alphas: int = 10  #: line search α = 2^-i, i < n_alphas
    #: cost Hessian: residual (Gauss–Newton 2JᵀJ of the cost residuals, Crocoddyl's) | cost (exact ℓ'')
    hessian: str = "residual"
    newton_tol: float = 1e-10  #: implicit schemes: ‖F‖∞ tolerance of the per-stage Newton solve
    newton_max_iter: int = 50  #: implicit schemes: Newton iterations per stage (per attempt)
    backend: str = "numba"  #: numba (compiled backward pass and implicit Newton rollout, same iterates) | numpy (reference)
    verbose: bool = False
    print_every: int = 1
    penalty_weight: float = 600.0  #: the plug-in's transcription: w_g of the penalty w_g‖r‖² (eq. 32)
    compile: bool = True  #: the plug-in's transcription: C code generation of the stage functions
    cache_dir: str | None = None  #: where the compiled libraries go (None: the default cache)

    def validate(self) -> None:
        check.choice("solver.variant", self.variant, VARIANTS)
        check.choice("solver.hessian", self.hessian, HESSIANS)
        check.choice("solver.backend", self.backend, BACKENDS)
        check.integer("solver.max_iter", self.max_iter, ge=0)
        check.integer("solver.n_alphas", self.n_alphas, ge=1)
        check.integer("solver.newton_max_iter", self.newton_max_iter, ge=0)
        check.integer("solver.print_every", self.print_every, ge=1)
        for key in ("reg_vxx", "verbose", "compile"):
            check.boolean(f"solver.{key}", getattr(self, key))
        check.real("solver.penalty_weight", self.penalty_weight, gt=0)
        check.real("solver.th_stop", self.th_stop, gt=0)
        check.real("solver.reg_min", self.reg_min, ge=0)
        check.real("solver.reg_max", self.reg_max, ge=self.reg_min)
        check.real("solver.reg_init", self.reg_init, ge=self.reg_min, le=self.reg_max, none=True)
        check.real("solver.reg_increase", self.reg_increase, gt=1)
        check.real("solver.reg_decrease", self.reg_decrease, gt=1)
        check.real("solver.th_stepdec", self.th_stepdec, gt=0, le=1)
        check.real("solver.th_stepinc", self.th_stepinc, ge=0, lt=1)
        check.real("solver.th_acceptstep", self.th_acceptstep, gt=0, lt=1)
        check.real("solver.th_acceptnegstep", self.th_acceptnegstep, gt=0)
        check.real("solver.th_grad", self.th_grad, ge=0)
        check.real("solver.newton_tol", self.newton_tol, gt=0)


# -- the solver ------------------------------------------------------------------------------------
def solve(ocp: OCP, xs0: np.ndarray, us0: np.ndarray, dynamics, options: DDPOptions | dict | None = None,
          callback: Callable[[dict], None] | None = None, gn: ResidualGaussNewton | None = None) -> Result:
    """DDP / FDDP on ``ocp`` from ``(xs0, us0)``; ``dynamics`` as in `make_rollout`.

    ``gn``: the residual Gauss–Newton cost Hessian (needs the problem spec, see
    `ResidualGaussNewton`); required when ``options.hessian == "residual"``."""
    opt = options if isinstance(options, DDPOptions) else DDPOptions.from_dict(options)
    if ocp.nc != ocp.n_dynamics or ocp.nT != 0:
        raise ValueError(f"DDP handles dynamics only: the OCP {ocp.name!r} has {ocp.nc - ocp.n_dynamics} path and "
                         f"{ocp.nT} terminal constraint rows; transcribe it with hard_as_penalty=True")
    N, ndx = ocp.N, ocp.space.ndx
    xs, us = np.array(xs0, float), np.array(us0, float)
    if xs.shape != (N + 1, ocp.space.nx) or us.shape != (N, ocp.nu):
        raise ValueError(f"initial guess shapes {xs.shape}, {us.shape} do not match N={N}, "
                         f"nx={ocp.space.nx}, nu={ocp.nu}")
    if opt.hessian == "residual" and gn is None:
        raise ValueError("solver.hessian='residual' needs the residual model (gn=ResidualGaussNewton(spec, ocp, "
                         "dt, w_g)); use hessian='cost' for a bare OCP")
    if opt.hessian == "cost":
        gn = None
    rollout = make_rollout(dynamics, ocp.space, N, ocp.maybe_compiled if ocp.compile else None,
                           compiled_newton=opt.backend == "numba")
    backward = backward_pass_compiled if opt.backend == "numba" else backward_pass
    fddp = opt.variant == "fddp"
    alphas = [2.0 ** -i for i in range(opt.n_alphas)]
    zeros = np.zeros((N + 1, ndx))
    reg = opt.reg_min if opt.reg_init is None else float(opt.reg_init)
    is_feasible = was_feasible = False
    recalc = True
    trace: list[dict] = []
    status, message = "max_iter", ""
    total_failures = 0
    lin = bp = None
    d0 = d1 = 0.0
    for it in range(opt.max_iter):
        while True:  # direction: derivatives once per iterate, backward pass until Q_uu is PD
            if recalc:
                lin = linearize(ocp, xs, us, gn)
                cost = lin.cost
                if not math.isfinite(cost):
                    status, message = "diverged", f"non-finite cost at iteration {it}"
                    break
                ffeas = float(np.max(np.abs(lin.fs)))
                grad_u = float(np.max(np.abs(reduced_gradient(lin))))
            bp = backward(lin, reg, not is_feasible, opt.reg_vxx)
            if bp is not None:
                break
            recalc = False
            reg = min(reg * opt.reg_increase, opt.reg_max)
            if reg == opt.reg_max:
                status, message = "diverged", f"regularization reached reg_max={opt.reg_max:g} in the backward pass"
                break
        if status == "diverged":
            break
        # expected improvement, model part (Crocoddyl's updateExpectedImprovement)
        m0, m1 = float(np.sum(bp.Qu * bp.k)), -float(np.sum(bp.k * bp.Quuk))
        dg, dq = m0, m1
        if not is_feasible:
            fs = lin.fs
            dg -= float(np.sum(bp.Vx * fs))
            dq += float(np.einsum("ti,tij,tj->", fs, bp.Vxx, fs))
        if not fddp:
            d0, d1 = m0, m1
        recalc = False
        failures = 0
        accepted = False
        dV = dVexp = math.nan
        for alpha in alphas:
            keep_gaps = fddp and not is_feasible and alpha != 1.0
            gaps = (alpha - 1.0) * lin.fs if keep_gaps else zeros
            xs_try, us_try, failed = rollout(ocp.x0, xs, us, gaps, alpha * bp.k, bp.K, lin)
            if failed:
                failures += 1
                continue
            if not (np.all(np.isfinite(xs_try)) and np.all(np.isfinite(us_try))):
                continue
            cost_try = ocp.values(xs_try, us_try).total_cost
            if not math.isfinite(cost_try):
                continue
            dV = cost - cost_try
            if fddp:
                dv = 0.0
                if not is_feasible:
                    dx = ocp.space.difference(xs_try, xs)  # xs ⊖ xs_try, as Crocoddyl
                    dv = -float(np.einsum("ti,tij,tj->", lin.fs, bp.Vxx, dx))
                d0, d1 = dg + dv, dq - 2.0 * dv
            dVexp = alpha * (d0 + 0.5 * alpha * d1)
            if dVexp >= 0:
                ok = abs(d0) < opt.th_grad or dV > opt.th_acceptstep * dVexp or (not fddp and not is_feasible)
            else:
                ok = fddp and dV > opt.th_acceptnegstep * dVexp
            if ok:
                was_feasible = is_feasible
                is_feasible = (was_feasible or alpha == 1.0) if fddp else True
                xs, us, cost = xs_try, us_try, cost_try
                recalc = accepted = True
                break
        total_failures += failures
        steplength = alpha
        if steplength > opt.th_stepdec:
            reg = max(reg / opt.reg_decrease, opt.reg_min)
        if steplength <= opt.th_stepinc:
            reg = min(reg * opt.reg_increase, opt.reg_max)
            if reg == opt.reg_max:
                status = "diverged"
                message = (f"regularization reached reg_max={opt.reg_max:g} at iteration {it} "
                           f"(no acceptable step)")
        stop = abs(d0 + 0.5 * d1)
        entry = dict(iter=it, cost=float(cost), primal_residual=ffeas, dual_residual=stop, grad_u=grad_u,
                     mu=math.nan, alpha=float(alpha) if accepted else 0.0, reg=float(reg), rho=float(reg),
                     dV=float(dV), dVexp=float(dVexp), newton_failures=failures, merit=math.nan)
        if status == "diverged":
            break  # Crocoddyl returns before its callbacks here
        trace.append(entry)
        if callback is not None:
            callback(entry)
        if opt.verbose and it % opt.print_every == 0:
            print(f"[ddp:{opt.variant}] it={it:3d} cost={cost:.6e} gap={ffeas:.2e} stop={stop:.2e} "
                  f"|grad_u|={grad_u:.2e} alpha={entry['alpha']:.3g} reg={reg:.1e} newton_fail={failures}")
        if was_feasible and stop < opt.th_stop:
            status = "converged"
            break
    if total_failures:
        note = f"Newton rollout failed in {total_failures} trial step(s)"
        message = f"{message}; {note}" if message else note
    K = -bp.K if bp is not None else None
    return Result(status=status, xs=xs, us=us, iterations=len(trace), trace=trace, K=K, message=message,
                  solver="ddp")


class DDP(Solver):
    """Penalty-based DDP / FDDP (ours) on ``transcribe(..., hard_as_penalty=True)``; any integrator."""

    name = "ddp"
    penalty = True
    transcription = "penalty"
    Options = DDPOptions

    def transcribe_options(self) -> dict:
        return dict(compile=self.opt.compile, cache_dir=self.opt.cache_dir)

    def dynamics(self, ocp: OCP):
        """The OCP's step map ``φ`` (explicit schemes) or a Newton solve of its dynamics rows (implicit ones)."""
        if ocp.explicit_step is not None:
            return ocp.explicit_step
        return StageNewton(ocp, tol=self.opt.newton_tol, max_iter=self.opt.newton_max_iter)

    def prepare(self, problem: Problem, callback=None) -> None:
        ocp, xs, us = problem.ocp, problem.xs0, problem.us0
        self._gn = (ResidualGaussNewton(problem.spec, ocp, problem.dt, self.opt.penalty_weight)
                    if self.opt.hessian == "residual" else None)
        self._dynamics = self.dynamics(ocp)
        self._problem, self._callback = problem, callback
        # build (or load the compiled) evaluation functions, and the numba kernels from their disk cache
        ocp.values(xs, us)
        lin = linearize(ocp, xs, us, self._gn)
        reduced_gradient(lin)
        if self.opt.backend == "numba":
            bp = backward_pass_compiled(lin, 1.0, True)
            if isinstance(self._dynamics, StageNewton) and bp is not None:  # the compiled rollout's libraries, kernels
                rollout = make_rollout(self._dynamics, ocp.space, ocp.N, compiled_newton=True)
                if isinstance(rollout, CompiledNewtonRollout):
                    rollout(ocp.x0, xs, us, np.zeros_like(lin.fs), np.zeros_like(bp.k), bp.K, lin)

    def run(self) -> None:
        p = self._problem
        self._result = solve(p.ocp, p.xs0, p.us0, self._dynamics, self.opt, callback=self._callback, gn=self._gn)

    def result(self) -> Result:
        return self._result
