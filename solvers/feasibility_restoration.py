"""Feasibility restoration for IDDP's filter line search (``solver.filter_restoration``).

IPOPT (Wächter & Biegler, Math. Prog. 106 (2006), §3.3) leaves the filter SQP when it cannot compute
or accept a step (the inertia correction exceeds its largest perturbation, or the filter accepts no step
length) and minimizes the infeasibility from the current point, until it reaches a point the filter
accepts with ``θ ≤ κ_R θ_R`` (θ_R: the infeasibility where restoration began, whose entry is added to the
filter). The optimization then restarts with fresh multipliers and no primal regularization. That is
what the `workspace` failures of the filter SQP (today's `solver=iddp`, then `iddp_filter`) lacked: there the multipliers of a waypoint row
grow to ~10⁷ while ‖c‖ stays at 0.1–0.5, ``λ·F''`` with them, until no ρ ≤ `rho_max` passes the inertia
test (IPOPT, on the same rows, ends such a phase in its restoration and then converges).

The restoration step is eq. (17) with no cost and no multipliers (``ℓ = h = 0``, ``λ = λᵏ = 0``, ``μ = 1``,
``ρ = ζ``): the stage-wise Levenberg–Marquardt step of ``min_δ ½‖c + Cδ‖² + ½δᵀHδ + ½ζ‖δ‖²`` over every
stage row, the terminal rows and the initial-state residual (which the rollout closes), on the same
multiple-shooting structure and the same backward pass. ``hessian="gauss_newton"``: ``H = 0`` (the
Gauss–Newton model of ½‖c‖²); ``hessian="exact"``: ``H = Σᵢ cᵢ∇²cᵢ``, so the model is Newton's for ½‖c‖²
(IPOPT's restoration problem has its exact Hessian too). A Gauss–Newton restoration stops at points where
``Cᵀc ≈ 0`` with ``c ≠ 0`` that the curvature term lets it leave (measured: PROTOCOL.md, "An eleventh round").
``Σᵢ cᵢ∇²cᵢ`` comes from the OCP's derivatives with the constraint values as multipliers, less those with zero
multipliers (the cost's Hessian): two derivative evaluations per restoration step.
It backtracks on ``½‖c‖²`` (Armijo); ζ falls ×``zeta_decrease`` after a full step and rises
×``zeta_increase`` after a shortened or failed one. The caller (`solvers/iddp.py`) enters it only from a
point with θ > θ_min (`FilterLineSearch.infeasible`): at a nearly feasible point there is nothing to restore,
and re-entering restoration there after every exit (with λ = 0 each time) loops to round-off (measured on
the acrobot).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from problems import validation as check
from solvers import iddp_kernels as kernels


def multipliers_exceed(lams: np.ndarray, lamT: np.ndarray, bound: float) -> bool:
    """Whether ``‖(λ, λ_N)‖∞ > bound`` (``bound = 0``: never), the trigger of ``filter_restoration_multiplier_max``.

    At an infeasible point whose constraint Jacobian is (nearly) rank deficient, e.g. a UR5 configuration near
    a kinematic singularity, the linearization of eq. (17) is inconsistent; with the dual regularization 1/μ
    its multipliers grow to about μ times the residual outside the Jacobian's range (measured on the
    `workspace` protocol: the terminal rows' to 10⁷ at μ = 10⁸, against ‖λ‖∞ ≤ 522 at 60 solved runs, median
    24). ``λ·F''`` with them then decides every step, steps shrink to α ~ 10⁻³, and the iterate crawls without
    ever failing the line search that would start restoration. IPOPT has the same test as a heuristic
    (``expect_infeasible_problem_ytol``); restoration ends with λ = 0."""
    return bound > 0 and kernels.largest_multiplier(lams, lamT) > bound


class FeasibilityRestoration:
    """The restoration phase of one solve: `begin`, then `step` until `done` (or a failed step)."""

    kappa = 0.9  #: κ_R: restoration ends once θ ≤ κ_R θ_R at a point the filter accepts (IPOPT's 0.9)
    armijo = 1e-4  #: sufficient decrease of ½‖c‖²
    zeta_decrease, zeta_increase = 0.1, 10.0

    HESSIANS = ("gauss_newton", "exact")

    def __init__(self, hessian: str = "gauss_newton", zeta_init: float = 1e-4, zeta_min: float = 1e-10,
                 zeta_max: float = 1e8):
        self.hessian = check.choice("solver.filter_restoration_hessian", hessian, self.HESSIANS)
        self.zeta_init, self.zeta_min, self.zeta_max = zeta_init, zeta_min, zeta_max
        self.active = False
        self.theta_R = None
        self.zeta = zeta_init

    def begin(self, theta: float, phi: float, filt) -> None:
        """Enter restoration at the iterate ``(θ, φ)``: its entry goes into the filter (IPOPT)."""
        filt.entries.append((theta, phi))
        self.active, self.theta_R, self.zeta = True, theta, self.zeta_init

    def done(self, theta: float, phi: float, filt) -> bool:
        """Whether the restored point ends the phase: θ ≤ κ_R θ_R and the filter does not dominate it."""
        ok = theta <= self.kappa * self.theta_R and filt.admissible(theta, phi)
        if ok:
            self.active = False
        return ok

    def step(self, be, d, dx0: np.ndarray, xs: np.ndarray, us: np.ndarray, alpha_min: float, beta: float):
        """One restoration step from the iterate of ``d``: ``(stage values, α)`` at the accepted trial point
        (which is ``be.accepted()``), or None when no ζ ≤ zeta_max gives a decrease of ½‖c‖²."""
        N, nc = d.c.shape
        zeros, zerosT = np.zeros((N, nc)), np.zeros(d.cT.shape[0])
        if self.hessian == "exact":
            # Σᵢ cᵢ∇²cᵢ = H(λ = c) − H(λ = 0); copies first: a fused evaluator overwrites d's arrays in place
            d = replace(d, c=d.c.copy(), cT=d.cT.copy(), Cx=d.Cx.copy(), Cu=d.Cu.copy(), Cy=d.Cy.copy(),
                        CT=d.CT.copy())
            cost_only = be.derivatives(xs, us, zeros, zerosT)
            H0, hxx0 = cost_only.H.copy(), cost_only.hxx.copy()
            with_c = be.derivatives(xs, us, d.c, d.cT)
            H, hxx = with_c.H - H0, with_c.hxx - hxx0
        else:
            H, hxx = np.zeros_like(d.H), np.zeros_like(d.hxx)
        feas = replace(d, H=H, lx=np.zeros_like(d.lx), lu=np.zeros_like(d.lu), hx=np.zeros_like(d.hx), hxx=hxx)
        phi0 = _half_squared_infeasibility(d, dx0)
        while self.zeta <= self.zeta_max:
            bp = be.backward(feas, zeros, zeros, zerosT, zerosT, 1.0, self.zeta)
            if bp is None:  # H = 0: only round-off fails the test; a larger ζ is the answer anyway
                self.zeta *= self.zeta_increase
                continue
            dxs, dus, _, _ = be.rollout(bp, dx0)
            # slope of ½‖c‖² along the step: the merit's (eq. 23) with no cost, λᵏ = 0 and μ = 1; the
            # initial-state residual x̄₀ ⊖ x₀ = −δx₀ closes with the step
            slope = be.slope(feas, dxs, dus, zeros, zerosT, 1.0) - kernels.sum_of_squares(dx0)
            be.set_direction(xs, dxs, us, dus)
            alpha = 1.0
            while alpha >= alpha_min and slope < 0.0:
                v = be.trial(alpha)
                phi = _half_squared_infeasibility(v, be.accepted()[2])
                if np.isfinite(phi) and phi <= phi0 + self.armijo * alpha * slope:
                    self.zeta = (max(self.zeta_min, self.zeta * self.zeta_decrease) if alpha == 1.0
                                 else self.zeta * self.zeta_increase)
                    return v, alpha
                alpha *= beta
            self.zeta *= self.zeta_increase
        return None


def _half_squared_infeasibility(values, dx0: np.ndarray) -> float:
    """½‖c‖² over the stage rows, the terminal rows and the initial-state residual: what restoration minimizes."""
    return 0.5 * kernels.squared_infeasibility(values.c, values.cT, dx0)
