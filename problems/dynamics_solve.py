"""Solving the transcribed dynamics ``F(x_t, u_t, y) = 0`` for the next state ``y``.

This is what a solver needs for a *nonlinear* (feasibility-restoring) rollout: the
dynamics rows of the OCP's stage constraint (rows ``[:n_dynamics]``, square in ``y``
for every integrator of the suite) and their tangent Jacobian ``∂F/∂δy`` at
``y ⊕ δy``. It reads only the OCP, so a solver that uses it never sees the
integrator: an explicit scheme (``F = φ(x, u) ⊖ y``) converges in one Newton step,
an implicit one (variational, contact) in a few.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from problems.ocp import OCP, BufferedFunction


@dataclass
class NewtonSettings:
    tol: float = 1e-11  #: stop when ‖F‖∞ ≤ tol
    max_iter: int = 20  #: Newton iterations per stage


class StageDynamicsSolver:
    """Newton's method on ``F(x, u, y; p_t) = 0`` in tangent coordinates, ``y ← y ⊕ δy``.

    One compiled (when the OCP is) call per Newton iteration returns ``F`` and ``F_y``.
    The step solves ``F_y δy = −F`` (least squares when ``F_y`` is singular), damped until
    ‖F‖₂ decreases. Where ``F = 0`` has no exact solution (Solo-8's over-determined contact
    rows) it stalls and reports failure.
    """

    def __init__(self, ocp: OCP, settings: NewtonSettings | None = None):
        self.ocp, self.settings = ocp, settings or NewtonSettings()
        sp, nd = ocp.space, ocp.n_dynamics
        if nd != sp.ndx:
            raise ValueError(f"the dynamics rows ({nd}) are not square in the next state (ndx = {sp.ndx})")
        x, y, u = ca.SX.sym("x", sp.nx), ca.SX.sym("y", sp.nx), ca.SX.sym("u", ocp.nu)
        p, dy = ca.SX.sym("p", ocp.stage_params.shape[1]), ca.SX.sym("dy", sp.ndx)
        F = ocp.stage_constraint(x, u, sp.integrate_sym(y, dy), p)[:nd]
        Fy = ca.jacobian(F, dy)
        outs = ca.substitute([F, Fy], [dy], [ca.DM.zeros(sp.ndx)])
        fn = ca.Function("dynamics_newton", [x, u, y, p], [ca.densify(outs[0]), ca.densify(outs[1])])
        self.fn = ocp.maybe_compiled(fn)
        self.buf = BufferedFunction(self.fn, None, persistent=True)
        self._F, self._Jt = self.buf.outs  # F as (1, nd); F_y column-major, i.e. its transpose (ndx, nd)
        self.space = sp

    def residual(self, x, u, y, t: int) -> tuple[np.ndarray, np.ndarray]:
        """``(F, F_y)`` at stage ``t`` (views of persistent buffers)."""
        b = self.buf
        b.set_input(0, x)
        b.set_input(1, u)
        b.set_input(2, y)
        b.set_input(3, self.ocp.stage_params[t])
        b.run()
        return self._F.reshape(-1), self._Jt.T

    def _shifted(self, x, u, y, t, target):
        F, J = self.residual(x, u, y, t)
        return (F if target is None else F - target), J

    def solve(self, x, u, y0, t: int, target: np.ndarray | None = None) -> tuple[np.ndarray, bool, float]:
        """``y`` with ``F(x, u, y) = target`` (default 0) from the guess ``y0``: ``(y, converged, ‖F − target‖∞)``."""
        s, sp = self.settings, self.space
        y = np.array(y0, float)
        F, J = self._shifted(x, u, y, t, target)
        res = float(np.max(np.abs(F)))
        for _ in range(s.max_iter):
            if not np.isfinite(res) or res <= s.tol:
                break
            try:
                dy = np.linalg.solve(J, -F)
            except np.linalg.LinAlgError:
                dy = np.linalg.lstsq(J, -F, rcond=None)[0]
            # damped: halve the step until ‖F‖₂ decreases (a full step can leave the basin of the root)
            with np.errstate(over="ignore"):
                n0, step = float(F @ F), 1.0
            while True:
                yt = sp.integrate(y, step * dy)
                F, J = self._shifted(x, u, yt, t, target)
                with np.errstate(over="ignore"):
                    decreased = bool(np.all(np.isfinite(F)) and float(F @ F) < n0)
                if decreased or step < 1e-3:
                    break
                step *= 0.5
            y, res = yt, float(np.max(np.abs(F)))
        return y, bool(res <= s.tol), res
