"""Hard boxes ``lower ≤ b(x, u) ≤ upper`` in IDDP's proximal augmented Lagrangian.

For a constraint set ``C`` the augmented Lagrangian term of a row block is
``μ/2 dist²(b + λᵏ/μ, C) − ‖λᵏ‖²/(2μ)`` and its first-order multiplier is the
projection onto the normal cone, ``λ = μ[(b + λᵏ/μ) − Π_C(b + λᵏ/μ)]`` (Rockafellar's
AL for inequalities; ProxDDP's treatment of constraint sets). Writing

    c̃ = b − Π_C(b + λᵏ/μ)                                   (the shifted residual)

turns the box rows into rows of the equality form the solver already has: the merit
``λᵏᵀc̃ + μ/2‖c̃‖²`` equals the term above (a C¹ function of the step), the multiplier
estimate is ``λᵏ + μc̃``, and the semismooth Newton linearization of ``Π_C`` keeps the
Jacobian of the *active* rows (``b + λᵏ/μ`` outside the box) and zeroes the others, whose
multipliers the step then drives to zero (``δλ = −λ``). The backward pass is eq. (17)
unchanged on those rows. Stopping uses the natural residual ``b − Π_C(b + λ)``, zero
exactly when ``b ∈ C`` and ``λ ∈ N_C(b)`` (feasibility and complementarity).
"""
from __future__ import annotations

import numpy as np


class BoxRows:
    """The last ``n_inequality`` stage rows of an OCP with their per-stage bounds."""

    def __init__(self, ocp):
        self.rows = ocp.inequality_rows
        self.lower, self.upper = np.asarray(ocp.stage_lower, float), np.asarray(ocp.stage_upper, float)

    def shifted(self, b: np.ndarray, lam_k: np.ndarray, mu: float) -> np.ndarray:
        """``c̃ = b − Π(b + λᵏ/μ)``."""
        return b - np.clip(b + lam_k / mu, self.lower, self.upper)

    def natural(self, b: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """``b − Π(b + λ)``: zero iff ``b`` is in the box and ``λ`` in its normal cone there."""
        return b - np.clip(b + lam, self.lower, self.upper)

    def inactive(self, b: np.ndarray, lam_k: np.ndarray, mu: float) -> np.ndarray:
        """Rows whose shifted point ``b + λᵏ/μ`` is inside the box (Π's Jacobian is 0 there)."""
        z = b + lam_k / mu
        return (z >= self.lower) & (z <= self.upper)
