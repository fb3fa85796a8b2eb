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

    def inside(self, z: np.ndarray) -> np.ndarray:
        """Entries of ``z`` in the box (a NaN is in no piece)."""
        return (z >= self.lower) & (z <= self.upper)

    def outside(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pieces of ``z`` beyond the box: ``(above upper, below lower)``."""
        return z > self.upper, z < self.lower

    def _minus_projection(self, b: np.ndarray, s: np.ndarray) -> np.ndarray:
        """``b − Π(b + s)``, with ``−s`` exactly on the rows where ``b + s`` is inside the box: there the
        difference ``b − (b + s)`` loses ``s`` below the ulp of ``b`` (at μ = 10⁸ a multiplier 1e-8 of an
        inactive row gives s = λᵏ/μ = 1e-16 < ulp(3.1): c̃ = 0, so the step never moves λ, measured)."""
        z = b + s
        return np.where(self.inside(z), -s, b - np.clip(z, self.lower, self.upper))

    def shifted(self, b: np.ndarray, lam_k: np.ndarray, mu: float) -> np.ndarray:
        """``c̃ = b − Π(b + λᵏ/μ)``."""
        return self._minus_projection(b, lam_k / mu)

    def natural(self, b: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """``b − Π(b + λ)``: zero iff ``b`` is in the box and ``λ`` in its normal cone there."""
        return self._minus_projection(b, lam)

    def inactive(self, b: np.ndarray, lam_k: np.ndarray, mu: float) -> np.ndarray:
        """Rows whose shifted point ``b + λᵏ/μ`` is inside the box (Π's Jacobian is 0 there)."""
        return self.inside(b + lam_k / mu)

    def linearize(self, d, b: np.ndarray, lam_k: np.ndarray, mu: float) -> None:
        """The box rows of the derivatives ``d`` (in place) as eq. (17) takes them: the shifted residual
        ``c̃`` and the semismooth Jacobian of Π at ``b + λᵏ/μ`` (the active rows' Jacobians, zero rows for
        the others). ``b``: the box rows' values; ``lam_k``: their proximal centre."""
        sl = self.rows
        d.c[:, sl] = self.shifted(b, lam_k, mu)
        off = self.inactive(b, lam_k, mu)
        for C in (d.Cx, d.Cu, d.Cy):
            C[:, sl][off] = 0.0


class PredictedPieces:
    """The box rows' piece of the model chosen at the *predicted* point (``box_model: predicted``).

    The proximal AL term of the boxes, ``μ/2 dist²(z + Bδ, C)`` with ``z = b + λᵏ/μ`` and ``B`` the box
    rows' Jacobian, is piecewise quadratic in the step ``δ``: on each row, the piece "above ``upper``",
    "below ``lower``" or "inside". The semismooth linearization of `BoxRows` takes the pieces at ``δ = 0``;
    a step that moves an inactive row out of the box is then unconstrained in that row, and the merit
    along it rises by ``μ/2·(violation)²`` (measured on the limited UR5 task: ×10⁵ at α = 1, so α crawls
    at 1e-4). Here the pieces are those of ``z + Bδ`` at the step just computed, and the backward pass
    is run again on them, until the pieces repeat (a primal–dual active-set iteration on the model,
    Hintermüller–Ito–Kunisch 2002). A fixed point minimizes the convex piecewise model, so it descends
    the merit, whose slope at ``δ = 0`` is still taken on the ``δ = 0`` pieces.
    """

    def __init__(self, boxes: BoxRows, d, b: np.ndarray, lam_k: np.ndarray, mu: float):
        """``d``: the stage derivatives with the box rows' full Jacobians (before the inactive ones are
        zeroed); ``b``: the box rows' values; ``lam_k``: their proximal centre."""
        sl = boxes.rows
        self.boxes, self.b = boxes, b
        self.z = b + lam_k / mu
        self.z_in = -lam_k / mu  # b − z on an inside piece, exactly (`BoxRows._minus_projection`)
        self.Bx, self.Bu, self.By = d.Cx[:, sl].copy(), d.Cu[:, sl].copy(), d.Cy[:, sl].copy()
        self.pieces0 = boxes.outside(self.z)  # the pieces at δ = 0 (those of `BoxRows.linearize`)

    def predicted(self, dxs: np.ndarray, dus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pieces of ``z + Bδ`` along the linear rollout ``(δx, δu)`` (eq. 13)."""
        dz = (np.einsum("tcx,tx->tc", self.Bx, dxs[:-1]) + np.einsum("tcu,tu->tc", self.Bu, dus)
              + np.einsum("tcx,tx->tc", self.By, dxs[1:]))
        return self.boxes.outside(self.z + dz)

    @staticmethod
    def same(p, q) -> bool:
        return all(np.array_equal(a, b) for a, b in zip(p, q))

    def write(self, model, pieces) -> None:
        """The box rows of ``model`` (a copy of the derivatives) for ``pieces``: on an outside piece the
        row ``b − bound`` with its Jacobian, inside ``b − z = −λᵏ/μ`` with a zero Jacobian."""
        up, lo = pieces
        sl = self.boxes.rows
        model.c[:, sl] = np.where(up, self.b - self.boxes.upper, np.where(lo, self.b - self.boxes.lower, self.z_in))
        on = (up | lo)[:, :, None]
        model.Cx[:, sl] = np.where(on, self.Bx, 0.0)
        model.Cu[:, sl] = np.where(on, self.Bu, 0.0)
        model.Cy[:, sl] = np.where(on, self.By, 0.0)
