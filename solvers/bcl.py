"""Bound-constrained Lagrangian (BCL) outer-loop schedule (Conn, Gould & Toint 1991; paper §II-C).

Convention: ``mu`` is the *penalty weight* of the augmented Lagrangian
``L + μ/2‖c‖²`` (paper eq. 16), so a larger ``μ`` enforces the constraints
harder and the dual regularization in the KKT matrix is ``-1/μ`` (eq. 17).
(aligator's ProxDDP stores the inverse, ``mu_init = 0.01`` there is ``μ = 100`` here.)
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BCLState:
    mu: float  # penalty weight μ_k
    eta: float  # primal tolerance η_k of the current outer iteration
    omega: float  # inner (dual / proximal) tolerance ω_k


def bcl_initial(mu0: float, eta0: float, omega0: float, alpha: float, tol_primal: float,
                tol_dual: float) -> BCLState:
    """η_0 = η̄/μ₀^α, ω_0 = ω̄/μ₀, floored at the final tolerances."""
    return BCLState(mu0, max(eta0 / mu0 ** alpha, tol_primal), max(omega0 / mu0, tol_dual))


def bcl_update(state: BCLState, primal_infeasibility: float, *, eta0: float, omega0: float, alpha: float,
               beta: float, mu_factor: float, mu_max: float, tol_primal: float,
               tol_dual: float) -> tuple[BCLState, bool]:
    """One outer update once the inner problem is solved to ``ω_k``.

    Returns the new state and whether the current multipliers become the new
    proximal centre ``λᵏ`` (constraints decreased enough), the BCL rule:
    * ``‖c‖∞ ≤ η_k``: accept λ, tighten ``η ← η/μ^β``, ``ω ← ω/μ``;
    * otherwise: keep λᵏ, increase ``μ ← min(μ·factor, μ_max)``, reset ``η = η̄/μ^α``, ``ω = ω̄/μ``.
    """
    mu = state.mu
    if primal_infeasibility <= state.eta:
        eta = max(state.eta / mu ** beta, tol_primal)
        omega = max(state.omega / mu, tol_dual)
        return BCLState(mu, eta, omega), True
    mu = min(mu * mu_factor, mu_max)
    return BCLState(mu, max(eta0 / mu ** alpha, tol_primal), max(omega0 / mu, tol_dual)), False
