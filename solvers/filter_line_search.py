"""A line-search filter for IDDP's step (``solver.line_search: filter``).

Wächter & Biegler, "On the implementation of an interior-point filter line-search algorithm
for large-scale nonlinear programming", Math. Prog. 106 (2006), §2.3–2.4 (IPOPT), without
the barrier (the UR5 tasks have no inequalities); the restoration phase is its own module
(`solvers/feasibility_restoration.py`):

* the two measures are the infeasibility θ, ``‖c‖₁`` (IPOPT's) or ``‖c‖₂`` (``theta_norm``), over every
  stage row, the terminal rows and the initial-state residual, and the objective ``φ = f``;
* a trial point is acceptable to the filter when it is not dominated by any entry and
  ``θ ≤ θ_max``; it is accepted when it also decreases θ or φ enough with respect to the
  current iterate (``θ ≤ (1 − γ_θ)θ_k`` or ``φ ≤ φ_k − γ_φ θ_k``), or, when the current
  iterate is nearly feasible (``θ_k ≤ θ_min``) and the step is a descent direction of φ that
  dominates the infeasibility (the switching condition), when φ satisfies Armijo's test;
* an entry ``((1 − γ_θ)θ_k, φ_k − γ_φ θ_k)`` is added after every step accepted by the first
  rule (an h-type step);
* a rejected full step that did not reduce θ gets up to ``soc_max`` second-order corrections:
  the same KKT system (eq. 17) with the constraint values ``c_k + c(x_k + d)`` (§2.4);
* IPOPT's filter reset heuristic (its options ``max_filter_resets``, ``filter_reset_trigger``): when in
  ``reset_trigger`` successive iterations the last trial rejected before the accepted one was rejected by the
  filter alone (it decreased θ or φ enough with respect to the iterate), the filter is emptied, at most
  ``max_resets`` times per solve: old entries then stop blocking the progress the iterate itself allows.

The constants are IPOPT's defaults. What happens when no step length is accepted is the caller's
(`solvers/iddp.py`): ``filter_fallback`` lets the AL merit's Armijo test decide and empties the filter;
``filter_restoration`` enters the restoration phase (also when no ρ ≤ `rho_max` passes the inertia test).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from problems import validation as check
from solvers import iddp_kernels as kernels


def objective(values) -> float:
    """φ = f, the filter's objective measure, summed in the order of `kernels.total_cost`."""
    return kernels.total_cost(values.costs, float(values.terminal_cost))


class FilterLineSearch:
    """The filter of one solve; `search` backtracks one direction."""

    gamma_theta = 1e-5  #: γ_θ: required fraction of θ_k a θ-decrease must remove
    gamma_phi = 1e-8  #: γ_φ: φ-decrease required per unit of θ_k
    eta_phi = 1e-4  #: Armijo constant of an f-type step
    delta, s_theta, s_phi = 1.0, 1.1, 2.3  #: switching condition α(−∇φᵀd)^s_φ > δ θ_k^s_θ
    theta_min_factor = 1e-4  #: θ_min = factor · max(1, θ at the first iterate)
    kappa_soc = 0.99  #: a further correction only if the last one reduced θ to this fraction
    NORMS = ("l1", "l2")

    def __init__(self, theta_norm: str = "l1", theta_max_factor: float = 1e4, max_resets: int = 0,
                 reset_trigger: int = 5):
        """``theta_norm``: the norm of θ, ``l1`` (IPOPT's) or ``l2`` (the norm whose square the restoration
        phase minimizes); ``theta_max_factor``: θ_max = factor · max(1, θ at the first iterate) (IPOPT: 10⁴);
        ``max_resets``, ``reset_trigger``: the filter reset heuristic (IPOPT: 5 and 5; ``max_resets = 0``: off)."""
        self.theta_norm = check.choice("solver.filter_theta_norm", theta_norm, self.NORMS)
        self.theta_max_factor = check.real("solver.filter_theta_max_factor", theta_max_factor, gt=1)
        self.max_resets = check.integer("solver.filter_max_resets", max_resets, ge=0)
        self.reset_trigger = check.integer("solver.filter_reset_trigger", reset_trigger, ge=1)
        self.resets = 0  #: filter resets so far in this solve
        self._last_rejected_by_filter = False  #: the last rejected trial passed the iterate's test, not the filter
        self._successive_filter_rejections = 0
        self.entries: list[tuple[float, float]] = []
        self.theta_max = self.theta_min = None
        self.soc_step = None  #: the corrected step (δx, δu, δλ, δλ_N) of the last search, if one was accepted

    def theta(self, values, dx0: np.ndarray) -> float:
        """θ = ‖c‖₁ or ‖c‖₂ (``theta_norm``) over the stage rows, the terminal rows and the initial-state
        residual ``x̄₀ ⊖ x₀``."""
        return kernels.infeasibility(values.c, values.cT, dx0, self.theta_norm == "l2")

    def infeasible(self, theta: float) -> bool:
        """Whether θ is above θ_min (or θ_min is not set yet): restoring feasibility is then the way out of a
        rejected step; at a nearly feasible point it is not (IPOPT aborts a restoration called there)."""
        return self.theta_min is None or theta > self.theta_min

    def admissible(self, theta: float, phi: float) -> bool:
        """Whether ``(θ, φ)`` is finite, within θ_max and dominated by no entry (no sufficient-decrease test)."""
        return (math.isfinite(theta) and math.isfinite(phi) and theta <= self.theta_max
                and not any(theta >= t and phi >= p for t, p in self.entries))

    def acceptable(self, theta: float, phi: float, theta0: float, phi0: float, slope_phi: float, alpha: float) -> bool:
        """Whether the trial ``(θ, φ)`` at step ``alpha`` is accepted from ``(θ₀, φ₀)``; records the entry of an
        h-type step. ``slope_phi``: ∇φᵀd of the full step. IPOPT's order: θ_max, then the test against the
        iterate, then the filter (which rejection it was drives the reset heuristic)."""
        if not (math.isfinite(theta) and math.isfinite(phi) and theta <= self.theta_max):
            return False
        switching = slope_phi < 0.0 and alpha * (-slope_phi) ** self.s_phi > self.delta * theta0 ** self.s_theta
        f_type = theta0 <= self.theta_min and switching
        if f_type:  # Armijo on φ, no entry
            ok = phi <= phi0 + self.eta_phi * alpha * slope_phi + 1e-13 * max(1.0, abs(phi0))
        else:
            ok = theta <= (1.0 - self.gamma_theta) * theta0 or phi <= phi0 - self.gamma_phi * theta0
        if not ok:
            self._last_rejected_by_filter = False
            return False
        if not self.admissible(theta, phi):
            self._last_rejected_by_filter = True
            return False
        self._reset_heuristic_at_acceptance()
        if not f_type:
            self.entries.append(((1.0 - self.gamma_theta) * theta0, phi0 - self.gamma_phi * theta0))
        return True

    def _reset_heuristic_at_acceptance(self) -> None:
        """At an accepted trial: the reset heuristic's count of successive iterations whose last rejected trial
        was the filter's, and the reset when it reaches ``reset_trigger``."""
        if self.resets < self.max_resets:
            if self._last_rejected_by_filter:
                self._successive_filter_rejections += 1
                if self._successive_filter_rejections >= self.reset_trigger:
                    self.entries.clear()
                    self._successive_filter_rejections = 0
                    self.resets += 1
            else:
                self._successive_filter_rejections = 0
        self._last_rejected_by_filter = False

    def search(self, trials, d, dx0: np.ndarray, direction: tuple, alpha_min: float, beta: float,
               soc_max: int = 0, correct: Callable | None = None) -> float | None:
        """The accepted step length along ``direction = (xs, δx, us, δu)`` (its point is ``trials.accepted()``), or None.

        ``trials``: `set_direction`, `trial(α)` (the stage values there) and `accepted()`, as IDDP's backends;
        ``d``: the current iterate's derivatives (values, ``ℓ_x``, ``ℓ_u``, ``h_x``); ``correct(c, c_N)``: the step
        of eq. (17) with those constraint values, ``(δx, δu, δλ, δλ_N)`` or None, for the second-order correction."""
        xs, dxs, us, dus = direction
        self.soc_step = None
        theta0, phi0 = self.theta(d, dx0), objective(d)
        if self.theta_max is None:
            self.theta_max = self.theta_max_factor * max(1.0, theta0)
            self.theta_min = self.theta_min_factor * max(1.0, theta0)
        slope_phi = kernels.cost_slope(d.lx, d.lu, d.hx, dxs, dus)
        alpha = 1.0
        while alpha >= alpha_min:
            v = trials.trial(alpha)
            theta = self.theta(v, trials.accepted()[2])
            if self.acceptable(theta, objective(v), theta0, phi0, slope_phi, alpha):
                return alpha
            if alpha == 1.0 and correct is not None and soc_max > 0 and theta >= theta0:
                if self._second_order_correction(trials, d, v, theta, theta0, phi0, slope_phi, xs, us, soc_max,
                                                 correct):
                    return 1.0
                trials.set_direction(xs, dxs, us, dus)
            alpha *= beta
        return None

    def _second_order_correction(self, trials, d, v, theta, theta0, phi0, slope_phi, xs, us, soc_max, correct) -> bool:
        """IPOPT §2.4: up to ``soc_max`` corrected full steps, each from ``c_soc ← c_soc + c(x + d_soc)``."""
        c_soc, cT_soc, theta_prev = d.c + v.c, d.cT + v.cT, theta
        for _ in range(soc_max):
            step = correct(c_soc, cT_soc)
            if step is None:
                return False
            trials.set_direction(xs, step[0], us, step[1])
            w = trials.trial(1.0)
            theta_soc = self.theta(w, trials.accepted()[2])
            if self.acceptable(theta_soc, objective(w), theta0, phi0, slope_phi, 1.0):
                self.soc_step = step
                return True
            if not theta_soc <= self.kappa_soc * theta_prev:
                return False
            c_soc, cT_soc, theta_prev = c_soc + w.c, cT_soc + w.cT, theta_soc
        return False
