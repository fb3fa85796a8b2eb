"""Implicit DDP (Jallet, Mansard & Carpentier, ICRA 2022, §II).

* Backward pass: per stage, the proximal KKT system (eq. 17) with primal
  regularization ρ (eq. 22), solved for the affine gains of control, next state
  and multipliers (eq. 11): ``δu = k + Kδx``, ``δy = a + Aδx``, ``δλ = ξ + Ξδx``.
* Forward pass: the *linear* rollout (eq. 13), then ``x ⊕ αδx``, ``u + αδu``,
  ``λ + αδλ`` with α from Armijo backtracking on the augmented Lagrangian (eq. 23).
* Outer loop: BCL updates of ``λᵏ``, ``μ`` and the inner tolerance (solvers/bcl.py);
  stop when ``‖c‖∞ ≤ η*`` (eq. 21) and ``‖∇L‖∞ ≤ ε*``.

Path constraints are stacked with the dynamics in ``c_t`` (the paper's "g_t
included within f_t"), so every stage has the same constraint size. Hard boxes
``lower ≤ b ≤ upper`` (the OCP's last rows, when the task has limits) enter the same
AL through their shifted residual ``b − Π(b + λᵏ/μ)`` (solvers/box_rows.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from problems import validation as check
from problems.dynamics_solve import policy_rollout
from problems.fused import fused_derivatives, trial_evaluator
from problems.ocp import OCP, StageDerivatives
from solvers.base import Problem, Solver, SolverOptions
from solvers.box_rows import BoxRows, PredictedPieces
from solvers.feasibility_restoration import FeasibilityRestoration, multipliers_exceed
from solvers.filter_line_search import FilterLineSearch, objective
from solvers.bcl import bcl_initial, bcl_update
from solvers import iddp_kernels as kernels
from solvers import iddp_filter_loop, iddp_loop
from solvers.result import Result


@dataclass
class IDDPOptions(SolverOptions):
    """IDDP constants. ``mu`` is the AL penalty weight (eq. 16), not its inverse."""

    solver_name = "IDDP"

    max_iter: int = 500  #: iteration cap (paper §IV: 500)
    tol_primal: float = 1e-8  #: η*: stop when ‖c‖∞ ≤ η* (eq. 21), dynamics included
    tol_dual: float = 1e-6  #: ε*: and ‖∇_{x,u} L‖∞ ≤ ε*
    mu_init: float = 10.0  #: μ₀ (paper: 10 on Solo)
    mu_factor: float = 10.0  #: BCL penalty increase when ‖c‖ did not fall below η_k
    mu_max: float = 1e8  #: cap on μ, keeps the KKT systems well scaled
    eta0: float = 1.0  #: η̄ in η_k = η̄/μ^α
    omega0: float = 1.0  #: ω̄ in ω_k = ω̄/μ
    bcl_alpha: float = 0.1  #: exponent α of the η reset after a μ increase
    bcl_beta: float = 0.9  #: exponent β of the η decrease after a multiplier update
    rho_init: float = 1e-8  #: primal proximal weight ρ₀ (eq. 22)
    rho_min: float = 1e-9  #: ρ never drops below this
    rho_max: float = 1e6  #: beyond this the solve is declared diverged
    rho_increase: float = 10.0  #: factor on ρ when a stage KKT matrix has the wrong inertia or the line search fails
    rho_decrease: float = 0.1  #: factor on ρ after an accepted step
    rho_update: str = "always"  #: after an accepted step: "always" ρ ← rho_decrease·ρ (the paper's); "unit_ratio": after a shortened step (α < 1), from r = actual/predicted merit decrease of the full step (problems without inequality rows; with them, "always"); "step_length": from α itself (`rho_from_step_length`, Crocoddyl's rule)
    rho_ratio_low: float = 0.1  #: rho_update=unit_ratio: ρ ← rho_increase·ρ after a shortened step with r < this (the model overrated the full step)
    rho_ratio_high: float = 0.5  #: rho_update=unit_ratio: ρ ← rho_decrease·ρ after a shortened step with r > this; unchanged in between
    rho_alpha_low: float = 0.01  #: rho_update=step_length: ρ ← rho_increase·ρ after a step accepted at α ≤ this (Crocoddyl's th_stepInc)
    rho_alpha_high: float = 0.5  #: rho_update=step_length: ρ ← rho_decrease·ρ after a step accepted at α ≥ this (Crocoddyl's th_stepDec, where only α > it lowers ρ); unchanged in between
    box_model: str = "predicted"  #: box rows' piece in eq. (17): "current" (the semismooth linearization at the iterate) or "predicted" (re-chosen at the step's predicted point until it repeats; solvers/box_rows.py:PredictedPieces)
    box_model_passes: int = 5  #: box_model=predicted: at most this many extra backward passes per step
    armijo_c1: float = 1e-4  #: sufficient-decrease constant of the Armijo condition
    ls_beta: float = 0.5  #: backtracking contraction factor
    alpha_min: float = 1e-6  #: smallest step tried before the line search is declared failed
    exact_hessian: bool = True  #: λ·F'' terms in Q (eq. 9); False = Gauss–Newton
    backend: str = "numba"  #: "numba": compiled kernels and fused OCP evaluations; "numpy": the straightforward reference
    threads: int = 1  #: threads of the compiled loop's stage derivatives (eq. 9), each a contiguous block of stages: the same outputs bit for bit on any count; 1 in sweeps, whose jobs already share the cores. The Python loop evaluates them on one thread
    loop: str = "compiled"  #: "compiled": the whole solve in one numba call when the options allow it (solvers/iddp_loop.py; same iterates); "python": always the Python loop
    hessian_multipliers: str = "current"  #: λ in λ·F'': "current" (eq. 9) or "estimate" (λᵏ + μc)
    rollout: str = "linear"  #: "linear" (eq. 13, the paper's) or "nonlinear" (F = 0 solved by Newton along the feedback policy)
    mu_dynamics_factor: float = 1.0  #: penalty of the dynamics rows μ_dyn = factor·μ (1: one μ for all rows, as the paper)
    multiplier_update: str = "newton"  #: inner λ after a step: "newton" (λ + αδλ, eq. 13) or "primal" (λᵏ + μc)
    dynamics_row_scaling: str = "none"  #: "none" | "jacobian": dynamics rows equilibrated by their ∂F/∂y at the first iterate (`dynamics_row_scale`)
    line_search: str = "armijo"  #: "armijo": backtracking on the merit (eq. 23) | "filter": IPOPT's filter on (θ = ‖c‖, φ = f) (solvers/filter_line_search.py; linear rollout only)
    filter_theta_norm: str = "l1"  #: line_search=filter: the norm of the infeasibility θ, "l1" (IPOPT's ‖c‖₁) or "l2" (‖c‖₂, whose square the restoration phase minimizes)
    filter_theta_max_factor: float = 1e4  #: line_search=filter: θ_max = factor · max(1, θ at the first iterate); no trial point beyond it is accepted (IPOPT: 10⁴)
    filter_max_resets: int = 0  #: line_search=filter: IPOPT's filter reset heuristic, at most this many resets per solve (IPOPT: 5; 0 = off)
    filter_reset_trigger: int = 5  #: line_search=filter: reset after this many successive iterations whose last rejected trial the filter alone rejected (IPOPT: 5)
    soc_max: int = 4  #: line_search=filter: at most this many second-order corrections of a rejected full step (IPOPT's default)
    filter_fallback: bool = True  #: line_search=filter: when the filter accepts no step, the merit's Armijo test decides and the filter restarts
    filter_restoration: bool = False  #: line_search=filter: when no ρ ≤ rho_max passes the inertia test, or no step length is accepted (after the fallback, if on), at a point with θ > θ_min, IPOPT's way out: a feasibility restoration phase (solvers/feasibility_restoration.py), then fresh multipliers and ρ = rho_init
    filter_restoration_hessian: str = "gauss_newton"  #: filter_restoration: the model of ½‖c‖² in a restoration step, "gauss_newton" (CᵀC) or "exact" (CᵀC + Σ cᵢ∇²cᵢ: two more derivative evaluations per restoration step)
    filter_restoration_multiplier_max: float = 0.0  #: filter_restoration: also enter restoration (at θ > θ_min) when ‖λ‖∞ exceeds this at the iterate: multipliers that large mean a degenerate linearization (e.g. the UR5's kinematic singularities), whose step λ·F'' then governs; restoration ends with λ = 0. 0 = off
    proximal_center: str = "bcl"  #: "bcl": λᵏ and μ by the BCL rule (paper §II-C) | "every_step": λᵏ ← λ at every iteration and μ = mu_init throughout (SQP with the dual regularization 1/μ of eq. 17)
    merit: str = "al"  #: line-search merit: "al" (eq. 23, primal AL) or "pdal" (primal–dual AL of Gill & Robinson, §II-C)
    verbose: bool = False
    print_every: int = 1
    compile: bool = True  #: the plug-in's transcription: C code generation of the stage functions (cached on disk)
    cache_dir: str | None = None  #: where the compiled libraries go (None: IDDP_BENCH_CACHE or ~/.cache/iddp-bench)

    def validate(self) -> None:
        """Option values (names are checked by `options_from_dict`): errors name the config key."""
        if self.dynamics_row_scaling not in ("none", "jacobian"):
            raise ValueError(f"solver.dynamics_row_scaling must be 'none' or 'jacobian', got {self.dynamics_row_scaling!r}")
        if self.box_model not in ("current", "predicted"):
            raise ValueError(f"solver.box_model must be 'current' or 'predicted', got {self.box_model!r}")
        check.integer("solver.box_model_passes", self.box_model_passes, ge=1)
        if self.rho_update not in ("always", "unit_ratio", "step_length"):
            raise ValueError(f"solver.rho_update must be 'always', 'unit_ratio' or 'step_length', got {self.rho_update!r}")
        check.real("solver.rho_alpha_low", self.rho_alpha_low, gt=0, lt=1)
        check.real("solver.rho_alpha_high", self.rho_alpha_high, gt=self.rho_alpha_low, le=1)
        if self.merit not in ("al", "pdal"):
            raise ValueError(f"solver.merit must be 'al' or 'pdal', got {self.merit!r}")
        if self.line_search not in ("armijo", "filter"):
            raise ValueError(f"solver.line_search must be 'armijo' or 'filter', got {self.line_search!r}")
        if self.line_search == "filter" and self.rollout != "linear":
            raise ValueError("solver.line_search=filter needs solver.rollout=linear (the filter judges the linear step's trial points)")
        if self.proximal_center not in ("bcl", "every_step"):
            raise ValueError(f"solver.proximal_center must be 'bcl' or 'every_step', got {self.proximal_center!r}")
        check.integer("solver.soc_max", self.soc_max, ge=0)
        check.choice("solver.filter_theta_norm", self.filter_theta_norm, FilterLineSearch.NORMS)
        check.real("solver.filter_theta_max_factor", self.filter_theta_max_factor, gt=1)
        check.integer("solver.filter_max_resets", self.filter_max_resets, ge=0)
        check.integer("solver.filter_reset_trigger", self.filter_reset_trigger, ge=1)
        check.boolean("solver.filter_fallback", self.filter_fallback)
        check.boolean("solver.filter_restoration", self.filter_restoration)
        check.real("solver.filter_restoration_multiplier_max", self.filter_restoration_multiplier_max, ge=0)
        check.choice("solver.filter_restoration_hessian", self.filter_restoration_hessian, FeasibilityRestoration.HESSIANS)
        if self.filter_restoration_multiplier_max > 0 and not self.filter_restoration:
            raise ValueError("solver.filter_restoration_multiplier_max > 0 needs solver.filter_restoration=true")
        if self.filter_restoration and self.line_search != "filter":
            raise ValueError("solver.filter_restoration=true needs solver.line_search=filter (the restoration phase "
                             "ends at a point the filter accepts)")
        check.integer("solver.threads", self.threads, ge=1)
        if self.loop not in ("compiled", "python"):
            raise ValueError(f"solver.loop must be 'compiled' or 'python', got {self.loop!r}")
        if self.backend not in _BACKENDS:
            raise ValueError(f"solver.backend must be one of {sorted(_BACKENDS)}, got {self.backend!r}")
        if self.multiplier_update not in ("newton", "primal"):
            raise ValueError(f"solver.multiplier_update must be 'newton' or 'primal', got {self.multiplier_update!r}")
        if self.rollout not in ("linear", "nonlinear"):
            raise ValueError(f"solver.rollout must be 'linear' or 'nonlinear', got {self.rollout!r}")
        if self.hessian_multipliers not in ("current", "estimate"):
            raise ValueError(f"solver.hessian_multipliers must be 'current' or 'estimate', "
                             f"got {self.hessian_multipliers!r}")
        check.integer("solver.max_iter", self.max_iter, ge=0)
        check.integer("solver.print_every", self.print_every, ge=1)
        for key in ("exact_hessian", "verbose", "compile"):
            check.boolean(f"solver.{key}", getattr(self, key))
        check.optional_path("solver.cache_dir", self.cache_dir)
        for key in ("tol_primal", "tol_dual", "mu_init", "eta0", "omega0", "rho_init", "rho_min"):
            check.real(f"solver.{key}", getattr(self, key), gt=0)
        check.real("solver.mu_dynamics_factor", self.mu_dynamics_factor, gt=0)
        check.real("solver.mu_factor", self.mu_factor, ge=1)  # 1 = fixed penalty weight
        check.real("solver.mu_max", self.mu_max, ge=self.mu_init * max(1.0, self.mu_dynamics_factor))
        check.real("solver.rho_max", self.rho_max, ge=max(self.rho_init, self.rho_min))
        # ρ must grow when the inertia is wrong, or the inertia loop never ends
        check.real("solver.rho_increase", self.rho_increase, gt=1)
        check.real("solver.rho_decrease", self.rho_decrease, gt=0, le=1)
        check.real("solver.bcl_alpha", self.bcl_alpha, gt=0, le=1)
        check.real("solver.bcl_beta", self.bcl_beta, gt=0, le=1)
        check.real("solver.armijo_c1", self.armijo_c1, gt=0, lt=1)
        check.real("solver.ls_beta", self.ls_beta, gt=0, lt=1)
        check.real("solver.alpha_min", self.alpha_min, gt=0, le=1)
        check.real("solver.rho_ratio_low", self.rho_ratio_low, gt=0, lt=1)
        check.real("solver.rho_ratio_high", self.rho_ratio_high, ge=self.rho_ratio_low, lt=1)


@dataclass
class BackwardPassResult:
    k: np.ndarray  # (N, nu)
    K: np.ndarray  # (N, nu, ndx)
    a: np.ndarray  # (N, ndx)
    A: np.ndarray  # (N, ndx, ndx)
    xi: np.ndarray  # (N, nc)
    Xi: np.ndarray  # (N, nc, ndx)
    xiT: np.ndarray  # (nT,)
    XiT: np.ndarray  # (nT, ndx)
    #: the compiled pass's stage factors and what its rollout reads, ``(L, Y, c, λ, λᵏ, μ, C_x, C_u, C_y)``
    #: (`iddp_kernels.factor_rollout_kernel`); None for the NumPy pass
    factors: tuple | None = None


def backward_pass(d: StageDerivatives, lams: np.ndarray, lam_k: np.ndarray, lamT: np.ndarray,
                  lamT_k: np.ndarray, mu: float, rho: float) -> BackwardPassResult | None:
    """Riccati-like recursion on the proximal KKT systems (eq. 17).

    Eliminating ``δλ = μ(ĉ + C_x δx + C_w δw)`` from eq. (17), with
    ``ĉ = c − (λ − λᵏ)/μ`` and ``w = (u, y)``, leaves one symmetric system per
    stage whose matrix ``Q_ww + ρI + μ C_wᵀC_w`` must be positive definite (that is
    the correct inertia of 𝒦_μ); one Cholesky factorization per stage.
    Returns None when a stage fails the inertia test (caller raises ρ).
    """
    N, nc, ndx = d.Cx.shape
    nu = d.Cu.shape[2]
    nw = nu + ndx
    k, K = np.empty((N, nu)), np.empty((N, nu, ndx))
    a, A = np.empty((N, ndx)), np.empty((N, ndx, ndx))
    xi, Xi = np.empty((N, nc)), np.empty((N, nc, ndx))
    # terminal value function: max over δλ_N of the proximal terminal Lagrangian
    cT_hat = d.cT - (lamT - lamT_k) / mu
    Vx = d.hx + d.CT.T @ lamT + mu * d.CT.T @ cT_hat
    Vxx = d.hxx + mu * d.CT.T @ d.CT
    xiT, XiT = mu * cT_hat, mu * d.CT
    reg = np.full(nw, rho)
    for t in range(N - 1, -1, -1):
        H = d.H[t]
        Cx, Cw = d.Cx[t], np.concatenate([d.Cu[t], d.Cy[t]], axis=1)
        lam = lams[t]
        c_hat = d.c[t] - (lam - lam_k[t]) / mu
        # eq. (9): gradients of the Hamiltonian Q
        Qx = d.lx[t] + Cx.T @ lam
        Qw = np.concatenate([d.lu[t] + d.Cu[t].T @ lam, Vx + d.Cy[t].T @ lam])
        Qww = H[ndx:, ndx:].copy()
        Qww[nu:, nu:] += Vxx
        Qwx = H[ndx:, :ndx]
        # condensed proximal system
        muCwT = mu * Cw.T
        Mww = Qww + muCwT @ Cw
        Mww[np.diag_indices(nw)] += reg
        Mwx = Qwx + muCwT @ Cx
        mw = Qw + muCwT @ c_hat
        try:
            L = np.linalg.cholesky(Mww)
        except np.linalg.LinAlgError:
            return None
        rhs = np.concatenate([mw[:, None], Mwx], axis=1)
        sol = -kernels.cho_solve(L, rhs)
        kw, Kw = sol[:, 0], sol[:, 1:]
        k[t], a[t] = kw[:nu], kw[nu:]
        K[t], A[t] = Kw[:nu], Kw[nu:]
        xi[t] = mu * (c_hat + Cw @ kw)
        Xi[t] = mu * (Cx + Cw @ Kw)
        # value function of stage t (envelope of the saddle point)
        Vx = Qx + mu * Cx.T @ c_hat + Mwx.T @ kw
        Vxx = H[:ndx, :ndx] + mu * Cx.T @ Cx + Mwx.T @ Kw
        Vxx = 0.5 * (Vxx + Vxx.T)
    return BackwardPassResult(k, K, a, A, xi, Xi, xiT, XiT)


def backward_pass_compiled(d: StageDerivatives, lams, lam_k, lamT, lamT_k, mu, rho) -> BackwardPassResult | None:
    """`backward_pass` through the numba kernels (solvers/iddp_kernels.py): the stage factors
    (`backward_pass_factors`, which the compiled loops run), and the gains from them (`gains_from_factors`)."""
    N, nc, ndx = d.Cx.shape
    nu, nT = d.Cu.shape[2], d.CT.shape[0]
    bp = BackwardPassResult(np.empty((N, nu)), np.empty((N, nu, ndx)), np.empty((N, ndx)), np.empty((N, ndx, ndx)),
                            np.empty((N, nc)), np.empty((N, nc, ndx)), np.empty(nT), np.empty((nT, ndx)))
    Ls, Ys = kernels.factor_buffers(N, nu, ndx)
    mu = float(mu)
    if not kernels.backward_pass_factors(d.H, d.lx, d.lu, d.c, d.Cx, d.Cu, d.Cy, d.hx, d.hxx, d.cT, d.CT, lams, lam_k,
                                         lamT, lamT_k, mu, float(rho), bp.xiT, bp.XiT, Ls, Ys):
        return None
    kernels.gains_from_factors(d.c, d.Cx, d.Cu, d.Cy, lams, lam_k, mu, Ls, Ys, bp.k, bp.K, bp.a, bp.A, bp.xi, bp.Xi)
    # what the rollout reads, copied: the caller may edit the derivative arrays in place before it rolls out
    bp.factors = (Ls, Ys, d.c.copy(), np.array(lams, float), np.array(lam_k, float), mu, d.Cx.copy(), d.Cu.copy(),
                  d.Cy.copy())
    return bp


def linear_rollout_compiled(bp: BackwardPassResult, dx0: np.ndarray):
    """`linear_rollout` through the numba kernels: from the stage factors (`factor_rollout_kernel`, the compiled
    loops' rollout) when the pass has them, else from the gains."""
    N, nu = bp.k.shape
    out = (np.empty((N + 1, bp.a.shape[1])), np.empty((N, nu)), np.empty(bp.xi.shape), np.empty(bp.xiT.shape))
    if bp.factors is not None:
        Ls, Ys, c, lams, lam_k, mu, Cx, Cu, Cy = bp.factors
        kernels.factor_rollout_kernel(Ls, Ys, Ys, c, lams, lam_k, mu, Cx, Cu, Cy, bp.xiT, bp.XiT,
                                      np.asarray(dx0, float), *out)
    else:
        kernels.linear_rollout_kernel(bp.k, bp.K, bp.a, bp.A, bp.xi, bp.Xi, bp.xiT, bp.XiT, np.asarray(dx0, float),
                                      *out)
    return out


def linear_rollout(bp: BackwardPassResult, dx0: np.ndarray):
    """Eq. (13): δx_{t+1} = a + Aδx_t, δu_t = k + Kδx_t, δλ_t = ξ + Ξδx_t."""
    N, nu = bp.k.shape
    ndx = bp.a.shape[1]
    dxs, dus, dlams = np.empty((N + 1, ndx)), np.empty((N, nu)), np.empty(bp.xi.shape)
    dxs[0] = dx0
    for t in range(N):
        dus[t] = bp.k[t] + bp.K[t] @ dxs[t]
        dlams[t] = bp.xi[t] + bp.Xi[t] @ dxs[t]
        dxs[t + 1] = bp.a[t] + bp.A[t] @ dxs[t]
    dlamT = bp.xiT + bp.XiT @ dxs[N]
    return dxs, dus, dlams, dlamT


def lagrangian_gradient(d: StageDerivatives, lams: np.ndarray, lamT: np.ndarray):
    """∇_x L for x_1..x_N and ∇_u L for u_0..u_{N-1} (x_0 is fixed)."""
    gx = np.einsum("tcx,tc->tx", d.Cx, lams)
    gx[:, :] += d.lx
    gy = np.einsum("tcx,tc->tx", d.Cy, lams)
    grad_x = np.empty_like(gx)
    grad_x[:-1] = gx[1:] + gy[:-1]
    grad_x[-1] = d.hx + d.CT.T @ lamT + gy[-1]
    grad_u = d.lu + np.einsum("tcu,tc->tu", d.Cu, lams)
    return grad_x, grad_u


def _inf(*arrays) -> float:
    return max((float(np.max(np.abs(a))) if a.size else 0.0) for a in arrays)


def merit(v, lam_k, lamT_k, mu, lams=None, lamT=None) -> float:
    """Line-search merit.

    Primal AL (eq. 16/23) ``f + λᵏᵀc + μ/2‖c‖²``; when the inner multipliers ``λ`` are
    given, the primal–dual AL adds ``1/(2μ)‖μc − (λ − λᵏ)‖²``, which is zero exactly
    on the first-order estimate ``λ = λᵏ + μc`` and so lets the line search judge the
    dual step too (Gill & Robinson 2012, the paper's ref. [36]).
    """
    val = (v.total_cost + float(np.sum(lam_k * v.c)) + float(lamT_k @ v.cT)
           + 0.5 * mu * (float(np.sum(v.c ** 2)) + float(v.cT @ v.cT)))
    if lams is not None:
        r, rT = mu * v.c - (lams - lam_k), mu * v.cT - (lamT - lamT_k)
        val += 0.5 / mu * (float(np.sum(r ** 2)) + float(rT @ rT))
    return val


def merit_slope(d: StageDerivatives, dxs, dus, lam_k, lamT_k, mu, lams=None, lamT=None, dlams=None,
                dlamT=None) -> float:
    """Directional derivative of `merit` along (δx, δu[, δλ]) at α = 0."""
    pi = lam_k + mu * d.c
    piT = lamT_k + mu * d.cT
    dual_term = 0.0
    if lams is not None:
        r, rT = mu * d.c - (lams - lam_k), mu * d.cT - (lamT - lamT_k)
        pi, piT = pi + r, piT + rT
        dual_term = -(float(np.sum(r * dlams)) + float(rT @ dlamT)) / mu
    s = float(np.vdot(d.lx, dxs[:-1]) + np.vdot(d.lu, dus))
    s += kernels.constraint_directional(d.Cx, d.Cu, d.Cy, np.ascontiguousarray(pi), dxs, dus)
    s += float((d.hx + d.CT.T @ piT) @ dxs[-1])
    return s + dual_term


class ReferenceBackend:
    """The straightforward path: NumPy backward pass and rollout, general OCP evaluations.

    It is the definition the compiled path is tested against (same iterates)."""

    backward = staticmethod(backward_pass)
    rollout = staticmethod(linear_rollout)

    def __init__(self, ocp: OCP, opt: IDDPOptions):
        self.ocp, self.exact = ocp, opt.exact_hessian
        self._trial = None

    def derivatives(self, xs, us, lams, lamT) -> StageDerivatives:
        return self.ocp.derivatives(xs, us, lams, lamT, self.exact)

    def kkt_residuals(self, d, dx0, lams, lamT) -> tuple[float, float]:
        """(‖c‖∞ with the initial-state residual, ‖∇L‖∞) of eq. (21)."""
        gx, gu = lagrangian_gradient(d, lams, lamT)
        return _inf(d.c, d.cT, dx0), _inf(gx, gu)

    def prox_residual(self, d, lams, lam_k, lamT, lamT_k, mu) -> float:
        return _inf(d.c - (lams - lam_k) / mu, d.cT - (lamT - lamT_k) / mu)

    def merit(self, v, lam_k, lamT_k, mu, duals=None, alpha=0.0) -> float:
        if duals is None:
            return merit(v, lam_k, lamT_k, mu)
        lams, lamT, dlams, dlamT = duals
        return merit(v, lam_k, lamT_k, mu, lams + alpha * dlams, lamT + alpha * dlamT)

    def slope(self, d, dxs, dus, lam_k, lamT_k, mu, duals=None) -> float:
        return merit_slope(d, dxs, dus, lam_k, lamT_k, mu, *(duals or ()))

    def set_direction(self, xs, dxs, us, dus) -> None:
        self._dir = (xs, dxs, us, dus)

    rows = None  #: the solve loop's `RowMap` (dynamics-row scaling, box-row shift); None = identity

    def trial(self, alpha: float):
        """Stage values at ``(xs ⊕ αδx, us + αδu)``."""
        xs, dxs, us, dus = self._dir
        self._trial = (self.ocp.space.integrate(xs, alpha * dxs), us + alpha * dus)
        v = self.ocp.values(*self._trial)
        if self.rows is not None:
            self.rows(v.c)
        return v

    def accepted(self):
        """``(xs, us, x̄₀ ⊖ x₀)`` at the last trial."""
        xt, ut = self._trial
        return xt, ut, self.ocp.space.difference(xt[0], self.ocp.x0)


class CompiledBackend(ReferenceBackend):
    """Numba backward pass, rollout and residual kernels; fused persistent OCP evaluations
    (problems/fused.py): one CasADi call per derivative evaluation and per trial point."""

    backward = staticmethod(backward_pass_compiled)
    rollout = staticmethod(linear_rollout_compiled)

    def __init__(self, ocp: OCP, opt: IDDPOptions):
        super().__init__(ocp, opt)
        self._der = fused_derivatives(ocp, opt.exact_hessian)
        self._trials = trial_evaluator(ocp)
        self._none = np.zeros((0, 0)), np.zeros(0)  # placeholders for the PDAL arrays under the AL merit

    def derivatives(self, xs, us, lams, lamT) -> StageDerivatives:
        return self._der(xs, us, lams, lamT)

    def kkt_residuals(self, d, dx0, lams, lamT) -> tuple[float, float]:
        return (kernels.primal_inf(d.c, d.cT, dx0),
                kernels.lagrangian_gradient_inf(d.lx, d.lu, d.Cx, d.Cu, d.Cy, d.hx, d.CT, lams, lamT))

    def prox_residual(self, d, lams, lam_k, lamT, lamT_k, mu) -> float:
        return kernels.prox_inf(d.c, d.cT, lams, lam_k, lamT, lamT_k, mu)

    def merit(self, v, lam_k, lamT_k, mu, duals=None, alpha=0.0) -> float:
        e2, e1 = self._none
        lams, lamT, dlams, dlamT = duals if duals is not None else (e2, e1, e2, e1)
        return kernels.merit_value(v.costs, v.terminal_cost, v.c, v.cT, lam_k, lamT_k, mu, duals is not None,
                             lams, lamT, dlams, dlamT, alpha)

    def slope(self, d, dxs, dus, lam_k, lamT_k, mu, duals=None) -> float:
        e2, e1 = self._none
        lams, lamT, dlams, dlamT = duals if duals is not None else (e2, e1, e2, e1)
        return kernels.merit_slope_kernel(d.lx, d.lu, d.Cx, d.Cu, d.Cy, d.hx, d.CT, d.c, d.cT, lam_k, lamT_k, mu, dxs,
                                          dus, duals is not None, lams, lamT, dlams, dlamT)

    def set_direction(self, xs, dxs, us, dus) -> None:
        self._trials.set_direction(xs, dxs, us, dus)

    def trial(self, alpha: float):
        v = self._trials(alpha)
        if self.rows is not None:
            self.rows(v.c)
        return v

    def accepted(self):
        return self._trials.point()


_BACKENDS = {"numpy": ReferenceBackend, "numba": CompiledBackend}


def warm_up(ocp: OCP, xs: np.ndarray, us: np.ndarray, opt: IDDPOptions) -> None:
    """Build (or load the compiled) evaluation functions and load the numba kernels from their
    disk cache, once, before a solve is timed: one pass of every call an iteration makes."""
    if iddp_loop.unsupported(ocp, opt) is None:
        if opt.line_search == "filter":  # the timed solve's buffers, made here
            iddp_filter_loop.buffers(iddp_loop.compiled_loop(ocp, opt.exact_hessian), opt.max_iter)
        run_compiled_loop(ocp, xs, us, replace(opt, max_iter=0))  # numba's load, once
    be = _BACKENDS[opt.backend](ocp, opt)
    lams, lamT = np.zeros((ocp.N, ocp.nc)), np.zeros(ocp.nT)
    d = be.derivatives(xs, us, lams, lamT)
    be.kkt_residuals(d, np.zeros(ocp.space.ndx), lams, lamT)
    be.prox_residual(d, lams, lams, lamT, lamT, opt.mu_init)
    duals = (lams, lamT, lams, lamT) if opt.merit == "pdal" else None
    be.merit(d, lams, lamT, opt.mu_init, duals)
    bp = be.backward(d, lams, lams, lamT, lamT, opt.mu_init, opt.rho_max)  # a large ρ: the inertia test passes
    if bp is not None:
        dxs, dus, dlams, dlamT = be.rollout(bp, np.zeros(ocp.space.ndx))
        be.slope(d, dxs, dus, lams, lamT, opt.mu_init, duals and (lams, lamT, dlams, dlamT))
    be.set_direction(xs, np.zeros((ocp.N + 1, ocp.space.ndx)), us, np.zeros_like(us))
    be.trial(1.0)
    if opt.line_search == "filter":  # the filter's and restoration's measures (the Python loop calls them)
        dx0 = np.zeros(ocp.space.ndx)
        for l2 in (False, True):
            kernels.infeasibility(d.c, d.cT, dx0, l2)
        objective(d)
        kernels.cost_slope(d.lx, d.lu, d.hx, np.zeros((ocp.N + 1, ocp.space.ndx)), np.zeros_like(us))
        kernels.largest_multiplier(lams, lamT)
        kernels.sum_of_squares(dx0)
    if opt.hessian_multipliers == "estimate":
        ocp.values(xs, us)
    if opt.rollout == "nonlinear":
        policy_rollout(ocp)


def solve(ocp: OCP, xs0: np.ndarray, us0: np.ndarray, options: IDDPOptions | dict | None = None,
          callback: Callable[[dict], None] | None = None, clock=None) -> Result:
    """Solve ``ocp`` from the guess ``(xs0, us0)`` (multipliers start at zero). ``clock``: an object with
    ``tic() -> t0`` and ``toc(phase, t0)`` that accumulates time per phase (``make bench``'s breakdown,
    runners/bench.py:PhaseClock); none by default: the solver keeps no stopwatch."""
    opt = options if isinstance(options, IDDPOptions) else IDDPOptions.from_dict(options)
    opt.validate()
    xs, us = np.array(xs0, float), np.array(us0, float)
    N, nc, nT = ocp.N, ocp.nc, ocp.nT
    if xs.shape != (N + 1, ocp.space.nx) or us.shape != (N, ocp.nu):
        raise ValueError(f"initial guess shapes {xs.shape}, {us.shape} do not match N={N}, "
                         f"nx={ocp.space.nx}, nu={ocp.nu}")
    if iddp_loop.unsupported(ocp, opt, clock) is None:
        return solve_compiled(ocp, xs, us, opt, callback)
    be = _BACKENDS[opt.backend](ocp, opt)
    lams, lamT = np.zeros((N, nc)), np.zeros(nT)
    lam_k, lamT_k = lams.copy(), lamT.copy()
    bcl_kw = dict(eta0=opt.eta0, omega0=opt.omega0, alpha=opt.bcl_alpha, beta=opt.bcl_beta,
                  mu_factor=opt.mu_factor, mu_max=opt.mu_max / opt.mu_dynamics_factor, tol_primal=opt.tol_primal,
                  tol_dual=opt.tol_dual)  # μ_dyn = factor·μ stays ≤ mu_max: the KKT systems stay as well scaled as the paper's
    bcl = bcl_initial(opt.mu_init, opt.eta0, opt.omega0, opt.bcl_alpha, opt.tol_primal, opt.tol_dual)
    rho = opt.rho_init
    pd = opt.merit == "pdal"
    trace: list[dict] = []
    clock = clock if clock is not None else _NO_CLOCK
    status, message, K_last = "max_iter", "", None
    dx0 = ocp.space.difference(xs[0], ocp.x0)
    nd = ocp.n_dynamics
    # μ_dyn = mu_dynamics_factor·μ on the dynamics rows: the same as scaling those rows by
    # s = √factor (and their multipliers by 1/s) in eq. (16)-(17); every quantity below is scaled
    s_dyn = math.sqrt(opt.mu_dynamics_factor)
    boxes = BoxRows(ocp) if ocp.n_inequality else None
    sl = boxes.rows if boxes is not None else slice(0, 0)
    rows = RowMap(s_dyn, nd, boxes)
    rows.center(lam_k[:, sl], bcl.mu)
    nonlinear = NonlinearRollout(ocp, rows) if opt.rollout == "nonlinear" else None
    be.rows = rows
    linear_step = nonlinear is None  # True on every iteration of the paper's rollout
    # on box rows the model of eq. (17) is the semismooth one of the current active set: its error at a
    # step that changes the set is the kink's, which no ρ reduces (measured: ρ then stays high for
    # hundreds of iterations), so the ratio rule applies to equality-constrained problems only
    ratio_rule = opt.rho_update == "unit_ratio" and boxes is None
    filt = (FilterLineSearch(opt.filter_theta_norm, opt.filter_theta_max_factor, opt.filter_max_resets,
                             opt.filter_reset_trigger) if opt.line_search == "filter" else None)
    resto = FeasibilityRestoration(opt.filter_restoration_hessian) if filt is not None and opt.filter_restoration else None
    if filt is not None and boxes is not None:
        raise ValueError("solver.line_search=filter measures θ = ‖c‖ of equality rows: the task's limits (box rows) "
                         "need the Armijo line search: solver=iddp_paper or solver=iddp_feasible")
    for it in range(opt.max_iter + 1):
        if opt.hessian_multipliers == "estimate":
            v = ocp.values(xs, us)
            rows(v.c)
            lh, lhT = lam_k + bcl.mu * v.c, lamT_k + bcl.mu * v.cT
        else:
            lh, lhT = lams, lamT
        if np.any(s_dyn != 1.0):  # λ·F'' needs the multipliers of the unscaled rows
            lh = lh.copy()
            lh[:, :nd] *= s_dyn
        t0 = clock.tic()
        d = be.derivatives(xs, us, lh, lhT)
        if it == 0 and opt.dynamics_row_scaling == "jacobian":
            s_dyn = s_dyn * dynamics_row_scale(d.Cy[:, :nd])  # fixed for the solve: one problem, one metric
            s_dyn = float(s_dyn[0]) if np.all(s_dyn == s_dyn[0]) else s_dyn
            rows.s = s_dyn
        _scale_rows(s_dyn, nd, d.c, d.Cx, d.Cu, d.Cy)
        if boxes is not None:  # the stopping test reads the natural residual (feasibility and complementarity)
            b = d.c[:, sl].copy()
            d.c[:, sl] = boxes.natural(b, lams[:, sl])
        clock.toc("derivatives", t0)
        primal, dual = be.kkt_residuals(d, dx0, lams, lamT)
        if np.any(s_dyn != 1.0):  # the stopping test reads ‖c‖∞ of the task's rows, not of the scaled ones
            primal = max(float(np.max(np.abs(d.c[:, :nd] / s_dyn))), _inf(d.c[:, nd:], d.cT, dx0))
        if not (math.isfinite(primal) and math.isfinite(dual)):
            status, message = "diverged", f"non-finite residuals at iteration {it}"
            break
        if primal <= opt.tol_primal and dual <= opt.tol_dual:
            status = "converged"
            break
        if opt.proximal_center == "every_step":  # the proximal centre follows the iterate: no inner problem, μ fixed
            lam_k, lamT_k = lams.copy(), lamT.copy()
            prox = 0.0
        else:  # BCL outer update when the inner (proximal) problem is solved to ω_k, eq. (19)
            for _ in range(20):
                if boxes is not None:  # the inner problem's box residual at the current (λᵏ, μ)
                    d.c[:, sl] = boxes.shifted(b, lam_k[:, sl], bcl.mu)
                prox = be.prox_residual(d, lams, lam_k, lamT, lamT_k, bcl.mu)
                if max(dual, prox) > bcl.omega:
                    break
                bcl, accept = bcl_update(bcl, primal, **bcl_kw)
                if accept:
                    lam_k, lamT_k = lams.copy(), lamT.copy()
        if it == opt.max_iter:
            break
        pieces = model = None
        if boxes is not None:  # eq. (17) on the active box rows: the semismooth linearization of Π
            if opt.box_model == "predicted":
                pieces = PredictedPieces(boxes, d, b, lam_k[:, sl], bcl.mu)  # reads the full Jacobian rows
            boxes.linearize(d, b, lam_k[:, sl], bcl.mu)
            rows.center(lam_k[:, sl], bcl.mu)
            if pieces is not None:
                model = replace(d, c=d.c.copy(), Cx=d.Cx.copy(), Cu=d.Cu.copy(), Cy=d.Cy.copy())
        v0 = be.merit(d, lam_k, lamT_k, bcl.mu, (lams, lamT, lams, lamT) if pd else None)
        alpha, bp = None, None
        theta_k = filt.theta(d, dx0) if resto is not None else None  # the iterate's θ, if restoration may start
        restorable = resto is not None and not resto.active and filt.infeasible(theta_k)  # restoration may begin here
        if restorable and multipliers_exceed(lams, lamT, opt.filter_restoration_multiplier_max):
            resto.begin(theta_k, objective(d), filt)  # a degenerate linearization: no step of eq. (17) from here
        while rho <= opt.rho_max and not (resto is not None and resto.active):
            t0 = clock.tic()
            bp = be.backward(d, lams, lam_k, lamT, lamT_k, bcl.mu, rho)
            clock.toc("backward_pass", t0)
            if bp is None:
                rho *= opt.rho_increase
                continue
            t0 = clock.tic()
            dxs, dus, dlams, dlamT = be.rollout(bp, dx0)
            clock.toc("linear_rollout", t0)
            duals = (lams, lamT, dlams, dlamT) if pd else None
            slope = be.slope(d, dxs, dus, lam_k, lamT_k, bcl.mu, duals)
            if pieces is not None:
                t0 = clock.tic()  # the extra passes are backward passes (and their rollouts)
                bp_p, step_p, _ = refine_box_pieces(be, pieces, model, bp, (dxs, dus, dlams, dlamT), dx0,
                                                 opt.box_model_passes, (lams, lam_k, lamT, lamT_k, bcl.mu, rho))
                clock.toc("backward_pass", t0)
                if bp_p is not bp:
                    duals_p = (lams, lamT, step_p[2], step_p[3]) if pd else None
                    slope_p = be.slope(d, step_p[0], step_p[1], lam_k, lamT_k, bcl.mu, duals_p)
                    if slope_p < 0.0:  # the true merit's slope (δ = 0 pieces); else keep the first step
                        bp, (dxs, dus, dlams, dlamT), duals, slope = bp_p, step_p, duals_p, slope_p
            t0 = clock.tic()
            if filt is not None:
                be.set_direction(xs, dxs, us, dus)
                be.full_step_ratio = 1.0  # rho_update=unit_ratio: no model test of a filter step (the fallback's sets its own)

                def correct(c_soc, cT_soc, _d=d, _args=(lams, lam_k, lamT, lamT_k, bcl.mu, rho)):
                    """Eq. (17) with other constraint values (the second-order correction)."""
                    bp_soc = be.backward(replace(_d, c=c_soc, cT=cT_soc), *_args)
                    return None if bp_soc is None else be.rollout(bp_soc, dx0)

                alpha = filt.search(be, d, dx0, (xs, dxs, us, dus), opt.alpha_min, opt.ls_beta, opt.soc_max, correct)
                if alpha is not None and filt.soc_step is not None:
                    dxs, dus, dlams, dlamT = filt.soc_step
                if alpha is None and opt.filter_fallback:  # no restoration phase: the merit decides, the filter restarts
                    alpha = _armijo(be, be, duals, v0, slope, lam_k, lamT_k, bcl.mu, opt)
                    if alpha is not None:
                        filt.entries.clear()
            elif nonlinear is None:
                be.set_direction(xs, dxs, us, dus)
                alpha = _armijo(be, be, duals, v0, slope, lam_k, lamT_k, bcl.mu, opt)
            else:
                nonlinear.set_policy(xs, us, bp, dx0, d.c[:, :nd] / s_dyn)
                tdx, tdu = nonlinear.tangent(d, bp, dx0, be.rollout)
                slope_nl = be.slope(d, tdx, tdu, lam_k, lamT_k, bcl.mu, duals)
                # a non-negative slope is tried too: near the solution it is round-off, and the
                # merit's round-off slack then accepts the full step
                alpha = _armijo(be, nonlinear, duals, v0, slope_nl, lam_k, lamT_k, bcl.mu, opt)
                linear_step = alpha is None
                if linear_step:  # the rolled-out path does not descend: the paper's linear step instead
                    be.set_direction(xs, dxs, us, dus)
                    alpha = _armijo(be, be, duals, v0, slope, lam_k, lamT_k, bcl.mu, opt)
            clock.toc("line_search", t0)
            if alpha is not None:
                ratio = (be if linear_step else nonlinear).full_step_ratio  # of the step taken
                break
            if restorable:
                break  # a rejected step goes to restoration, not to a larger ρ
            rho *= opt.rho_increase
        if alpha is None and restorable and not resto.active:
            resto.begin(theta_k, objective(d), filt)  # no step, or no ρ ≤ rho_max passes
        if resto is not None and resto.active:
            t0 = clock.tic()
            out = resto.step(be, d, dx0, xs, us, opt.alpha_min, opt.ls_beta)
            clock.toc("restoration", t0)
            if out is None:
                status, message = "diverged", f"feasibility restoration failed at iteration {it}"
                break
            v, alpha = out
            xs, us, dx0 = be.accepted()
            if resto.done(filt.theta(v, dx0), objective(v), filt):
                # the restored point's multipliers are the next SQP step's, unregularized (IPOPT)
                lams, lamT = np.zeros_like(lams), np.zeros_like(lamT)
                rho = opt.rho_init
            entry = _trace_entry(it, primal, dual, prox, bcl, resto.zeta, alpha, float("nan"), d.total_cost,
                                 restoration=True)
            trace.append(entry)
            if callback is not None:
                callback(entry)
            if opt.verbose and it % opt.print_every == 0:
                print(f"[iddp] it={it:3d} restoration prim={primal:.2e} zeta={resto.zeta:.1e} alpha={alpha:.3g}")
            continue
        if alpha is None:
            status, message = "diverged", f"ρ exceeded rho_max={opt.rho_max:g} at iteration {it}"
            break
        if linear_step:
            xs, us, dx0 = be.accepted()  # the accepted trial point: (xs ⊕ αδx, us + αδu)
            lams = lams + alpha * dlams
            lamT = lamT + alpha * dlamT
        else:
            xs, us, dx0, dxs_nl = nonlinear.accepted()
            # multipliers along the same feedback policy: δλ = αξ + Ξδx (eq. 11) at the rolled-out δx
            lams = lams + alpha * bp.xi + np.einsum("tcx,tx->tc", bp.Xi, dxs_nl[:-1])
            lamT = lamT + alpha * bp.xiT + bp.XiT @ dxs_nl[-1]
            # the rollout keeps F = 0: the costates are not anchored to a proximal centre
            lam_k[:, :nd] = lams[:, :nd]
        if opt.multiplier_update == "primal":
            # first-order estimate λ = λᵏ + μc at the new point (the inner AL minimizer's multiplier)
            v = (be if linear_step else nonlinear).last_values
            first = 0 if linear_step else nd  # the costates of a feasible rollout keep their Newton step
            lams[:, first:] = lam_k[:, first:] + bcl.mu * v.c[:, first:]
            lamT = lamT_k + bcl.mu * v.cT
        K_last = bp.K
        entry = _trace_entry(it, primal, dual, prox, bcl, rho, alpha, v0, d.total_cost)
        trace.append(entry)
        if callback is not None:
            callback(entry)
        if opt.verbose and it % opt.print_every == 0:
            print(f"[iddp] it={it:3d} cost={d.total_cost:.6e} prim={primal:.2e} dual={dual:.2e} "
                  f"prox={prox:.2e} mu={bcl.mu:.1e} rho={rho:.1e} alpha={alpha:.3g} omega={bcl.omega:.1e}")
        if ratio_rule:
            rho = rho_from_ratio(rho, ratio, alpha, opt)
        elif opt.rho_update == "step_length":
            rho = rho_from_step_length(rho, alpha, opt)
        else:
            rho = lowered_rho(rho, opt)
    final = dict(iter=len(trace), primal_residual=primal, dual_residual=dual, mu=bcl.mu, rho=rho,
                 alpha=float("nan"), merit=float("nan"), cost=d.total_cost, omega=bcl.omega, eta=bcl.eta)
    trace.append(final)
    if np.any(s_dyn != 1.0):
        lams = lams.copy()
        lams[:, :nd] *= s_dyn  # λ of the task rows = s·λ of the scaled rows
    return Result(status=status, xs=xs, us=us, iterations=len(trace) - 1, trace=trace, lams=lams, lamT=lamT,
                  timings=dict(getattr(clock, "totals", {})), K=K_last, message=message, solver="iddp")


def _trace_entry(it: int, primal: float, dual: float, prox: float, bcl, rho: float, alpha: float, merit_value: float,
                 cost: float, **extra) -> dict:
    """One iteration's trace entry (a step of eq. 17, or a restoration step with ``restoration=True``)."""
    return dict(iter=it, primal_residual=primal, dual_residual=dual, prox_residual=prox, mu=bcl.mu, rho=rho,
                alpha=alpha, merit=merit_value, cost=cost, omega=bcl.omega, eta=bcl.eta, **extra)


def run_compiled_loop(ocp: OCP, xs: np.ndarray, us: np.ndarray, opt: IDDPOptions):
    """The OCP's compiled loop from ``(xs, us)``: the filter SQP's (solvers/iddp_filter_loop.py) or the
    Armijo one's (solvers/iddp_loop.py); `iddp_loop.CompiledLoop.outputs`."""
    loop = iddp_loop.compiled_loop(ocp, opt.exact_hessian)
    return iddp_filter_loop.run(loop, xs, us, opt) if opt.line_search == "filter" else loop.run(xs, us, opt)


def solve_compiled(ocp: OCP, xs: np.ndarray, us: np.ndarray, opt: IDDPOptions,
                   callback: Callable[[dict], None] | None = None) -> Result:
    """`solve` in one numba call (solvers/iddp_loop.py, or solvers/iddp_filter_loop.py for the filter): the same
    iterates, trace and result; ``callback`` gets each iteration's entry after the solve, in order."""
    code, n, rows, resto_rows, xs, us, lams, lamT, K, final = run_compiled_loop(ocp, xs, us, opt)
    if code == iddp_loop.C_FAILED:
        raise RuntimeError(f"a compiled CasADi function of the OCP returned an error at iteration {n}")
    trace = [dict(iter=i, **dict(zip(iddp_loop.TRACE_KEYS, map(float, row))), **({"restoration": True} if r else {}))
             for i, (row, r) in enumerate(zip(rows, resto_rows))]
    if callback is not None:
        for entry in trace:
            callback(entry)
    status, message = {iddp_loop.CONVERGED: ("converged", ""), iddp_loop.MAX_ITER: ("max_iter", ""),
                       iddp_loop.NON_FINITE: ("diverged", f"non-finite residuals at iteration {n}"),
                       iddp_loop.RHO_EXCEEDED: ("diverged", f"ρ exceeded rho_max={opt.rho_max:g} at iteration {n}"),
                       iddp_loop.RESTORATION_FAILED: ("diverged", f"feasibility restoration failed at iteration {n}"),
                       }[code]
    trace.append(dict(iter=len(trace), primal_residual=final["primal_residual"], dual_residual=final["dual_residual"],
                      mu=final["mu"], rho=final["rho"], alpha=float("nan"), merit=float("nan"), cost=final["cost"],
                      omega=final["omega"], eta=final["eta"]))
    return Result(status=status, xs=xs, us=us, iterations=len(trace) - 1, trace=trace, lams=lams, lamT=lamT,
                  timings={}, K=K, message=message, solver="iddp")


class _NoClock:
    """The default phase clock: keeps no time."""

    totals: dict = {}

    @staticmethod
    def tic() -> float:
        return 0.0

    @staticmethod
    def toc(phase: str, t0: float) -> None:
        pass


_NO_CLOCK = _NoClock()


def refine_box_pieces(be, pieces: PredictedPieces, model: StageDerivatives, bp: BackwardPassResult, step: tuple,
                      dx0: np.ndarray, passes: int, bargs: tuple):
    """``box_model: predicted``: the backward pass (eq. 17) and rollout (eq. 13) again on the box pieces of
    the predicted point, until they repeat or ``passes`` are spent: the last step whose backward pass had
    the right inertia, and the pieces it was computed on. ``bargs``: the backward pass's
    ``(λ, λᵏ, λ_T, λᵏ_T, μ, ρ)``."""
    used = pieces.pieces0
    for _ in range(passes):
        new = pieces.predicted(step[0], step[1])
        if pieces.same(new, used):
            break
        pieces.write(model, new)
        bp_new = be.backward(model, *bargs)
        if bp_new is None:
            break
        bp, step, used = bp_new, be.rollout(bp_new, dx0), new
    return bp, step, used


def full_step_ratio(v0: float, unit_merit: float, slope: float) -> float:
    """r = actual / predicted decrease of the merit at the full step α = 1 (``rho_update: unit_ratio``).

    The step minimizes the ρ-regularized quadratic model along its direction, so the model's value at
    α = 1 is ``v0 + slope/2``: predicted decrease ``−slope/2``. r ≥ 1 when the model is exact (an LQ
    problem: the regularization only underrates the step), r < 0 when the full step raises the merit.
    A predicted decrease at the merit's round-off level (near the solution) gives r = 1: no test."""
    predicted = -0.5 * slope
    if predicted <= 1e-13 * max(1.0, abs(v0)):
        return 1.0
    return (v0 - unit_merit) / predicted  # unit_merit = inf (no trial point at α = 1): r = −inf


def rho_from_ratio(rho: float, ratio: float, alpha: float, opt: IDDPOptions) -> float:
    """ρ after a step accepted at ``alpha`` under ``rho_update: unit_ratio``: a full step (α = 1) lowers ρ
    as the paper's rule does; a shortened one is a trust-region test of the full step: ×rho_increase when
    r < rho_ratio_low, ×rho_decrease when r > rho_ratio_high, unchanged in between. (Testing full steps too
    keeps ρ high on the box rows' kinks, where r sits in between for hundreds of full steps: measured.)"""
    if alpha < 1.0 and ratio < opt.rho_ratio_low:
        return raised_rho(rho, opt)
    if alpha == 1.0 or ratio > opt.rho_ratio_high:
        return lowered_rho(rho, opt)
    return rho


def rho_from_step_length(rho: float, alpha: float, opt: IDDPOptions) -> float:
    """ρ after a step accepted at ``alpha`` under ``rho_update: step_length`` (Crocoddyl's regularization rule and
    thresholds, except that α = rho_alpha_high itself lowers ρ here):
    a step cut to α ≤ rho_alpha_low means the model of eq. (17) overrates the full step far from the iterate,
    so the proximal term (eq. 22) grows and shortens the next one (×rho_increase); α ≥ rho_alpha_high lowers it
    (×rho_decrease) towards the Newton step; in between ρ stays."""
    if alpha <= opt.rho_alpha_low:
        return raised_rho(rho, opt)
    if alpha >= opt.rho_alpha_high:
        return lowered_rho(rho, opt)
    return rho


def raised_rho(rho: float, opt: IDDPOptions) -> float:
    """ρ × rho_increase after an accepted step, capped at rho_max."""
    return min(opt.rho_max, rho * opt.rho_increase)


def lowered_rho(rho: float, opt: IDDPOptions) -> float:
    """ρ × rho_decrease after an accepted step (the paper's rule), floored at rho_min."""
    return max(opt.rho_min, rho * opt.rho_decrease)


def _armijo(be, trials, duals, v0, slope, lam_k, lamT_k, mu, opt) -> float | None:
    """Backtracking on the merit (eq. 23): the accepted α (its point is ``trials.accepted()``),
    or None when no step in [alpha_min, 1] decreases it enough. ``trials.trial(α)`` gives the
    stage values at step α (None when that trial point cannot be computed)."""
    alpha = 1.0
    slack = 1e-13 * max(1.0, abs(v0))  # round-off floor: near the solution the merit is flat
    bound = opt.armijo_c1 * min(slope, 0.0)
    # the full step's actual/predicted decrease, for rho_update=unit_ratio (−inf when α = 1 has no trial point)
    trials.full_step_ratio = full_step_ratio(v0, math.inf, slope)
    while alpha >= opt.alpha_min:
        v = trials.trial(alpha)
        if v is not None:
            val = be.merit(v, lam_k, lamT_k, mu, duals, alpha)
            if alpha == 1.0 and math.isfinite(val):
                trials.full_step_ratio = full_step_ratio(v0, val, slope)
            if math.isfinite(val) and val <= v0 + alpha * bound + slack:
                trials.last_values = v
                return alpha
        alpha *= opt.ls_beta
    return None


class RowMap:
    """What the solve loop does to the constraint rows of a trial point before the merit sees them:
    the dynamics rows scaled by ``s`` (``μ_dyn = s²μ``), the box rows replaced by their shifted residual
    ``b − Π(b + λᵏ/μ)`` at the current proximal centre (`center`)."""

    def __init__(self, s: float = 1.0, nd: int = 0, boxes: BoxRows | None = None):
        self.s, self.nd, self.boxes = s, nd, boxes
        self.lam_k, self.mu = None, None

    def center(self, lam_k_boxes: np.ndarray, mu: float) -> None:
        self.lam_k, self.mu = lam_k_boxes.copy(), float(mu)

    def __call__(self, c: np.ndarray) -> None:
        _scale_rows(self.s, self.nd, c)
        if self.boxes is not None:
            sl = self.boxes.rows
            c[:, sl] = self.boxes.shifted(c[:, sl], self.lam_k, self.mu)


def _scale_rows(s, nd: int, *arrays: np.ndarray) -> None:
    """Multiply the dynamics rows ``[:, :nd]`` of per-stage constraint arrays by ``s`` (in place): a number,
    or one factor per row (``(nd,)``)."""
    if np.any(s != 1.0):
        for a in arrays:
            a[:, :nd] *= s if np.ndim(s) == 0 or a.ndim == 2 else np.asarray(s)[:, None]


def dynamics_row_scale(Cy: np.ndarray) -> np.ndarray:
    """Per-row factors ``max_i n_i / n_i`` with ``n_i = max_{t,j} |∂F_i/∂y_j|`` over the stages (``Cy``:
    ``(N, nd, ndx)``): every dynamics row scaled to the largest row's Jacobian norm in the next state ``y``,
    the unknown Newton solves each row for (``δy = −F_y⁻¹F``). The variational integrator's DEL rows are
    momenta (``∂/∂q⁺ ≈ M/Δt``: 1.7–430× the kinematic rows' on the UR5 at 10 ms); Euler's rows are
    all 1 (same iterates as no scaling). A zero row keeps factor 1."""
    n = np.abs(Cy).max(axis=(0, 2))
    n = np.where(n > 0, n, n.max() if n.max() > 0 else 1.0)
    return n.max() / n


class NonlinearRollout:
    """Trial points along the feedback policy of the backward pass with the dynamics solved:
    ``u_t = ū_t + αk_t + K_t δx_t``, ``x_{t+1}`` from ``F(x_t, u_t, x_{t+1}) = (1 − α) F̄_t``
    (Newton, warm started at the linear prediction ``x̄_{t+1} ⊕ (αa_t + A_t δx_t)``),
    ``δx_t = x_t ⊖ x̄_t``; ``F̄_t`` is the current iterate's dynamics residual.

    The gaps ``F̄`` close as α → 1, as in Crocoddyl's FDDP, so the path starts at the current
    iterate even when it is not dynamically feasible (a first guess, Solo's least-squares λ)
    and every full step is feasible; the merit then mostly weighs the cost and the path
    constraints. The backward pass (eq. 17) is unchanged. A stage whose Newton solve fails
    makes that trial fail (the line search backtracks)."""

    def __init__(self, ocp: OCP, rows: RowMap | None = None, tol: float = 1e-11):
        self.ocp, self.rows, self.tol = ocp, rows or RowMap(), tol
        self.roll = policy_rollout(ocp)

    def set_policy(self, xs, us, bp: BackwardPassResult, dx0, gaps: np.ndarray) -> None:
        """``gaps``: the dynamics residuals ``F̄_t`` of the current iterate (unscaled rows)."""
        self._base = (xs, us, bp, dx0)
        self._gaps = np.ascontiguousarray(gaps)

    def tangent(self, d: StageDerivatives, bp: BackwardPassResult, dx0, rollout=linear_rollout):
        """Derivative of the rolled-out path at α = 0: the policy through the linearized dynamics,
        ``F̄_t + F_x δx_t + F_u δu_t + F_y δx_{t+1} = 0``, ``δu_t = k_t + K_t δx_t``.

        That is the linear rollout (eq. 13) with the state gains ``a_t = −F_y⁻¹(F_u k_t + F̄_t)``,
        ``A_t = −F_y⁻¹(F_x + F_u K_t)`` (one batched solve over the stages), rolled out by ``rollout``."""
        nd = self.ocp.n_dynamics
        Cx, Cu, Cy = d.Cx[:, :nd], d.Cu[:, :nd], d.Cy[:, :nd]
        rhs = np.concatenate([Cu @ bp.k[:, :, None] + d.c[:, :nd, None], Cx + Cu @ bp.K], axis=2)
        gains = -np.linalg.solve(Cy, rhs)
        # other state gains: the pass's stage factors (which give its own step) no longer describe this rollout
        dxs, dus, _, _ = rollout(replace(bp, a=np.ascontiguousarray(gains[:, :, 0]),
                                         A=np.ascontiguousarray(gains[:, :, 1:]), factors=None), dx0)
        return dxs, dus

    def trial(self, alpha: float):
        """Stage values at the rolled-out point of step α, or None when a stage's Newton solve
        does not reach ``‖F − (1 − α)F̄‖₂ ≤ tol``."""
        xs, us, bp, dx0 = self._base
        sp = self.ocp.space
        x0 = sp.integrate(xs[0], alpha * dx0)
        ys, dys, ut, res = self.roll(x0, alpha * dx0, alpha, us, bp.k, bp.K, bp.a, bp.A, xs[1:], self._gaps,
                                     self.ocp.stage_params)
        if not float(np.max(res)) <= self.tol:  # also catches NaN
            return None
        xt = np.concatenate([x0[None], ys])
        dxt = np.concatenate([alpha * dx0[None], dys])
        ut = ut.copy()
        self._point = (xt, ut, sp.difference(xt[0], self.ocp.x0), dxt)
        v = self.ocp.values(xt, ut)
        self.rows(v.c)
        return v

    def accepted(self):
        """``(xs, us, x̄₀ ⊖ x₀, δxs)`` at the last trial."""
        return self._point


class IDDP(Solver):
    """IDDP as a plug-in: implicit transcription with hard constraints, any integrator."""

    name = "iddp"
    Options = IDDPOptions
    #: set by a caller that wants the time per phase (runners/bench.py); None: no timing inside the solver
    phase_clock = None

    def transcribe_options(self) -> dict:
        return dict(compile=self.opt.compile, cache_dir=self.opt.cache_dir)

    def prepare(self, problem: Problem, callback=None) -> None:
        self._problem, self._callback = problem, callback
        warm_up(problem.ocp, problem.xs0, problem.us0, self.opt)

    def run(self) -> None:
        p = self._problem
        self._result = solve(p.ocp, p.xs0, p.us0, self.opt, callback=self._callback, clock=self.phase_clock)

    def result(self) -> Result:
        return self._result
