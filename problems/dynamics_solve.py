"""Solving the transcribed dynamics ``F(x_t, u_t, y) = 0`` for the next state ``y``.

This is what a solver needs for a *nonlinear* (feasibility-restoring) rollout: the
dynamics rows of the OCP's stage constraint (rows ``[:n_dynamics]``, square in ``y``
for every integrator of the suite) and their tangent Jacobian ``∂F/∂δy`` at
``y ⊕ δy``. It reads only the OCP, so a solver that uses it never sees the
integrator: an explicit scheme (``F = φ(x, u) ⊖ y``) converges in one Newton step,
an implicit one (variational, contact) in a few.
"""
from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

from problems.buffered import BufferedFunction
from problems.ocp import OCP


class PolicyRollout:
    """All stages of a feedback-policy rollout through ``F = target`` in one (compiled) call.

    For ``t = 0 … N−1``::

        u_t     = ū_t + α k_t + K_t δx_t
        x_{t+1} : F(x_t, u_t, x_{t+1}; p_t) = (1 − α) F̄_t     (Newton from x̄_{t+1} ⊕ (α a_t + A_t δx_t))
        δx_{t+1} = x_{t+1} ⊖ x̄_{t+1}

    The Newton iterations are a fixed number of full steps (no damping, no early exit: a
    compiled graph has no data-dependent loop); the caller reads the final ``‖F − target‖₂``
    of every stage and rejects the rollout when one exceeds its tolerance, exactly where
    a per-stage damped Newton would report a failed stage. When ``F_y`` does not depend on ``y``
    (``F = φ(x, u) − y``: an explicit scheme on a vector space) one step is exact and is the
    only one taken.
    """

    def __init__(self, ocp: OCP, newton_steps: int = 6):
        sp, nd, nu, N = ocp.space, ocp.n_dynamics, ocp.nu, ocp.N
        if nd != sp.ndx:
            raise ValueError(f"the dynamics rows ({nd}) are not square in the next state (ndx = {sp.ndx})")
        if not (isinstance(newton_steps, int) and newton_steps >= 1):
            raise ValueError(f"newton_steps must be an integer >= 1, got {newton_steps!r}")
        ndx, nx, n_p = sp.ndx, sp.nx, ocp.stage_params.shape[1]
        # one Newton step on F(x, u, y) − target in tangent coordinates at y
        x, y, u = ca.SX.sym("x", nx), ca.SX.sym("y", nx), ca.SX.sym("u", nu)
        p, tgt, dy = ca.SX.sym("p", n_p), ca.SX.sym("target", nd), ca.SX.sym("dy", ndx)
        F = ocp.stage_constraint(x, u, sp.integrate_sym(y, dy), p)[:nd] - tgt
        F0, Fy0 = ca.substitute([F, ca.jacobian(F, dy)], [dy], [ca.DM.zeros(ndx)])
        newton = ca.Function("dynamics_newton", [x, u, y, p, tgt], [F0, ca.densify(Fy0)])
        if not ca.depends_on(ca.densify(Fy0), y):
            newton_steps = 1  # F affine in y (an explicit scheme on a vector space): one step is exact
        integrate = ca.Function("integrate", [x, dy], [sp.integrate_sym(x, dy)])
        difference = ca.Function("difference", [x, y], [sp.difference_sym(x, y)])
        # one stage of the rollout, then N of them chained (the first two inputs carried over)
        X, DX = ca.MX.sym("x", nx), ca.MX.sym("dx", ndx)
        alpha, ub, k = ca.MX.sym("alpha"), ca.MX.sym("ubar", nu), ca.MX.sym("k", nu)
        K, a, A = ca.MX.sym("K", nu * ndx), ca.MX.sym("a", ndx), ca.MX.sym("A", ndx * ndx)
        xb, gap, P = ca.MX.sym("xbar_next", nx), ca.MX.sym("gap", nd), ca.MX.sym("p", n_p)
        # K_t, A_t arrive row-major (C order): column-major reshape then transpose
        U = ub + alpha * k + ca.mtimes(ca.reshape(K, ndx, nu).T, DX)
        Y = integrate(xb, alpha * a + ca.mtimes(ca.reshape(A, ndx, ndx).T, DX))
        target = (1 - alpha) * gap
        for _ in range(newton_steps):
            Fk, Jk = newton(X, U, Y, P, target)
            Y = integrate(Y, ca.solve(Jk, -Fk, "qr"))  # dense QR: F_y is square and, off singular points, invertible
        Fk, _ = newton(X, U, Y, P, target)
        # ‖F‖₂ (≥ ‖F‖∞), not ‖F‖∞: CasADi's ∞-norm is an fmax reduction, which drops NaN
        stage = ca.Function("policy_rollout_stage", [X, DX, alpha, ub, k, K, a, A, xb, gap, P],
                            [Y, difference(xb, Y), U, ca.norm_2(Fk)])
        self.fn = ocp.maybe_compiled(stage.mapaccum("policy_rollout", N, 2))
        self.buf = BufferedFunction(self.fn, None, persistent=True)
        self.N, self.newton_steps = N, newton_steps
        self._alpha = np.empty(N)

    def __call__(self, x0, dx0, alpha: float, us, k, K, a, A, xs_next, gaps, params):
        """``(x_1..x_N, δx_1..δx_N, u_0..u_{N−1}, ‖F − target‖₂ per stage)``, stage-major views
        of persistent buffers (overwritten by the next call). A failed evaluation reports an
        infinite residual on every stage."""
        b, N = self.buf, self.N
        self._alpha[:] = alpha
        for i, v in enumerate((x0, dx0, self._alpha, us, k, K.reshape(N, -1), a, A.reshape(N, -1), xs_next,
                               gaps, params)):
            b.set_input(i, v)
        ys, dys, uu, res = b.run()
        if b.buf.ret() != 0:  # the evaluation stopped (a singular F_y in the QR solve): every stage failed
            res[:] = np.inf
        return ys, dys, uu, res.reshape(-1)


def policy_rollout(ocp: OCP) -> PolicyRollout:
    """The OCP's (compiled) `PolicyRollout` (built once per OCP, kept in ``ocp.evaluators``)."""
    if "policy_rollout" not in ocp.evaluators:
        ocp.evaluators["policy_rollout"] = PolicyRollout(ocp)
    return ocp.evaluators["policy_rollout"]


def newton_solve(FJ: Callable, args: tuple, y: np.ndarray, space, tol: float, max_iter: int):
    """Damped Newton on ``F(*args, y) = 0`` for ``y`` on the state manifold: ``F_y δy = −F`` in least
    squares (``lstsq``: a rank-deficient ``F_y``, e.g. Solo-8's redundant foot rows, still gives the
    minimum-norm step), ``y ← y ⊕ αδy`` with backtracking on ``‖F‖₂``. ``FJ(*args, y) -> (F, F_y)`` (a
    ``casadi.Function`` or a callable returning arrays; the arrays may be overwritten by its next call).
    Returns ``(y, iterations, ‖F‖∞)``."""
    r, J = (np.asarray(a) for a in FJ(*args, y))
    r = r.ravel()
    res = float(np.max(np.abs(r)))
    it = 0
    while res > tol and it < max_iter and np.isfinite(res):
        it += 1
        dy = np.linalg.lstsq(J, -r, rcond=None)[0]
        n0, alpha = float(r @ r), 1.0
        while True:
            yt = space.integrate(y, alpha * dy)
            rt, Jt = (np.asarray(a) for a in FJ(*args, yt))
            rt = rt.ravel()
            if (np.all(np.isfinite(rt)) and float(rt @ rt) <= (1 - 1e-4 * alpha) * n0) or alpha < 1e-4:
                break
            alpha *= 0.5
        y, r, J = yt, rt, Jt
        res = float(np.max(np.abs(r)))
    return y, it, res


def constant_velocity_guess(space, x: np.ndarray, dt: float) -> np.ndarray:
    """Initial Newton guess for the next state: ``q ⊕ dt v``, same ``v`` and extra entries."""
    dx = np.zeros(space.ndx)
    dx[:space.nv] = dt * x[space.nq:space.nq + space.nv]
    return space.integrate(x, dx)


class StageNewton:
    """Solves stage ``t``'s dynamics rows ``F(x, u, y; p_t) = 0`` of the OCP for ``y`` (`newton_solve`):
    a shooting solver's forward step for an implicit integrator, from the OCP alone."""

    def __init__(self, ocp: OCP, tol: float = 1e-10, max_iter: int = 50):
        sp, nd = ocp.space, ocp.n_dynamics
        self.ocp, self.space, self.tol, self.max_iter = ocp, sp, float(tol), int(max_iter)
        x, y, u = ca.SX.sym("x", sp.nx), ca.SX.sym("y", sp.nx), ca.SX.sym("u", ocp.nu)
        p, dy = ca.SX.sym("p", ocp.stage_params.shape[1]), ca.SX.sym("dy", sp.ndx)
        F = ocp.stage_constraint(x, u, sp.integrate_sym(y, dy), p)[:nd]
        Jy = ca.substitute(ca.jacobian(F, dy), dy, ca.DM.zeros(sp.ndx))
        F0 = ca.substitute(F, dy, ca.DM.zeros(sp.ndx))
        # compiled with the OCP, evaluated on bound NumPy memory: a shooting solver calls it per stage,
        # Newton step and trial, where converting arrays to and from DM cost more than the evaluation
        FJ_fn = ca.Function("stage_F_and_Fy", [x, u, p, y], [ca.densify(F0), ca.densify(Jy)])
        #: ``(x, u, p, y) -> (F, F_y)`` (F_y dense, column-major), and its shared library when compiled (None
        #: otherwise): what a compiled rollout calls (solvers/ddp_newton_rollout.py)
        self.function = ocp.maybe_compiled(FJ_fn)
        self.library = ocp.libraries.get(FJ_fn.name()) if ocp.compile else None
        fj = BufferedFunction(self.function, None, persistent=True)

        def FJ(*args):
            r, JyT = fj.call_all(*args)  # (1, nd) and F_yᵀ (ndx, nd): outputs come back transposed
            return r.reshape(-1), JyT.T

        self._FJ = FJ

    def predict(self, x: np.ndarray) -> np.ndarray:
        return constant_velocity_guess(self.space, x, self.ocp.dt)

    def step(self, t: int, x: np.ndarray, u: np.ndarray, y0: np.ndarray | None = None):
        """``(y, converged, iterations, ‖F‖∞)`` of stage ``t`` from ``x``, ``u`` (guess ``y0`` or `predict`)."""
        x, u = np.asarray(x, float), np.asarray(u, float)
        y = self.predict(x) if y0 is None else np.asarray(y0, float).copy()
        y, it, res = newton_solve(self._FJ, (x, u, self.ocp.stage_params[t]), y, self.space, self.tol, self.max_iter)
        return y, bool(res <= self.tol), it, res
