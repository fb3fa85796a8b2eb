"""DDP's forward passes (solvers/ddp.py): through the explicit step map in one CasADi call, or a Newton
solve of the OCP's dynamics rows per stage for an implicit scheme."""
from __future__ import annotations

from typing import Callable

import casadi as ca
import numpy as np

from problems.buffered import BufferedFunction
from problems.dynamics_solve import StageNewton
from solvers import ddp_newton_rollout
from solvers.ddp_model import Linearization


# -- nonlinear rollouts ----------------------------------------------------------------------
class ExplicitRollout:
    """Forward pass through ``φ(x, u)``: the whole horizon in one CasADi ``mapaccum`` call.

    Per stage: ``x⁺_t = x_acc ⊕ g_t``, ``u⁺_t = u_t − αk_t − K_t (x⁺_t ⊖ x_t)``,
    ``x_acc ← φ(x⁺_t, u⁺_t)``; ``g_t = (α − 1) f̄_t`` for an FDDP step that keeps gaps, else 0.
    """

    def __init__(self, step: ca.Function, space, N: int, compile_fn: Callable | None = None):
        nx, ndx, nu = space.nx, space.ndx, int(step.size1_in(1))
        self.space, self.N, self.dims = space, N, (nx, ndx, nu)
        xa, x, u = ca.SX.sym("xa", nx), ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        g, ak, kv = ca.SX.sym("g", ndx), ca.SX.sym("ak", nu), ca.SX.sym("K", nu * ndx)
        xt = space.integrate_sym(xa, g)
        ut = u - ak - ca.mtimes(ca.reshape(kv, nu, ndx), space.difference_sym(x, xt))
        stage = ca.Function("ddp_stage", [xa, x, u, g, ak, kv], [step(xt, ut), xt, ut])
        if compile_fn is not None:
            stage = compile_fn(stage)
        roll = stage.mapaccum("ddp_rollout", N)
        ins = [ca.MX.sym("x0", nx), ca.MX.sym("X", nx, N), ca.MX.sym("U", nu, N), ca.MX.sym("G", ndx, N),
               ca.MX.sym("AK", nu, N), ca.MX.sym("KV", nu * ndx, N)]
        XN, XT, UT = roll(*ins)
        self.fn = BufferedFunction(ca.Function("ddp_rollout_flat", ins, [ca.vertcat(XN, XT, UT)]), N)

    def __call__(self, x0, xs, us, gaps, ak, K, lin=None):
        nx = self.dims[0]
        out = self.fn(x0, xs[:-1], us, gaps[:-1], ak, np.transpose(K, (0, 2, 1)))
        xs_try = np.empty_like(xs)
        xs_try[:-1] = out[:, nx:2 * nx]
        last = out[-1, :nx]
        xs_try[-1] = self.space.integrate(last, gaps[-1]) if np.any(gaps[-1]) else last
        return xs_try, out[:, 2 * nx:].copy(), 0


class NewtonRollout:
    """Forward pass of an implicit scheme: Newton–Raphson on ``F(x⁺_t, u⁺_t, y) = 0`` per stage
    (`problems.dynamics_solve.StageNewton`, on the OCP's dynamics rows). Warm start: the linear prediction of the current
    linearization, ``x_{t+1} ⊕ (f̄_{t+1} + f_x δx_t + f_u δu_t)``; if Newton fails from there,
    once more from the stepper's constant-velocity prediction. Returns None on failure."""

    def __init__(self, stepper, space, N: int):
        self.stepper, self.space, self.N = stepper, space, N

    def __call__(self, x0, xs, us, gaps, ak, K, lin: Linearization | None = None):
        sp = self.space
        N = self.N
        xs_try, us_try = np.empty_like(xs), np.empty_like(us)
        xa = np.asarray(x0, float)
        for t in range(N + 1):
            xt = sp.integrate(xa, gaps[t]) if np.any(gaps[t]) else xa
            xs_try[t] = xt
            if t == N:
                break
            dx = sp.difference(xs[t], xt)
            ut = us[t] - ak[t] - K[t] @ dx
            us_try[t] = ut
            y0 = xs[t + 1] if lin is None else sp.integrate(xs[t + 1], lin.fs[t + 1] + lin.fx[t] @ dx
                                                              + lin.fu[t] @ (ut - us[t]))
            y, converged, _, _ = self.stepper.step(t, xt, ut, y0=y0)
            if not converged:
                y, converged, _, _ = self.stepper.step(t, xt, ut)
            if not converged:
                return None, None, 1
            xa = y
        return xs_try, us_try, 0


def make_rollout(dynamics, space, N: int, compile_fn: Callable | None = None, compiled_newton: bool = False):
    """``dynamics``: a CasADi ``φ(x, u)`` (explicit) or a `StageNewton` (implicit);
    ``compile_fn`` compiles the explicit stage function (C code generation); ``compiled_newton``: an implicit
    scheme's rollout runs as one numba call (`solvers/ddp_newton_rollout.py`, same trial points) when it can."""
    if isinstance(dynamics, ca.Function):
        return ExplicitRollout(dynamics, space, N, compile_fn)
    if isinstance(dynamics, StageNewton):
        if compiled_newton and ddp_newton_rollout.unsupported(dynamics) is None:
            return ddp_newton_rollout.compiled_newton_rollout(dynamics)
        return NewtonRollout(dynamics, space, N)
    raise TypeError(f"dynamics must be a casadi.Function phi(x, u) or a StageNewton, got {type(dynamics).__name__}")
