"""DDP's Newton rollout of an implicit scheme in one compiled call (`solvers/ddp_rollout.py:NewtonRollout`).

The Python rollout solves ``F(x⁺_t, u⁺_t, y) = 0`` stage by stage with
`problems/dynamics_solve.py:newton_solve`. Each Newton iteration there is a handful of small
NumPy calls (a CasADi evaluation, ``lstsq``, the backtracking on ‖F‖₂) whose Python overhead
is larger than the arithmetic: about 0.25 ms per stage on the UR5, which makes the penalty
DDP with the variational integrator the slowest row of `make tables`. Here the same forward pass
runs inside one numba function:
* the compiled CasADi functions (``F`` with ``F_y``, ``⊕``, ``⊖``) are called through their addresses;
* the products, dot products and the least-squares solve are NumPy's own BLAS and LAPACK calls
  (`solvers/numpy_blas.py`), with the arguments NumPy passes.

Every operation, and its order, is the one the Python rollout performs. The trial points are that
rollout's bit for bit (`tests/solvers/test_ddp_newton_rollout.py`), so a DDP solve takes the same
iterates with either rollout (solver.backend: numba or numpy).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from problems.dynamics_solve import StageNewton
from solvers import numpy_blas
from solvers.iddp_loop import CFunctions, _call
from solvers.ddp_model import Linearization


def compiled_newton_rollout(stepper: StageNewton) -> "CompiledNewtonRollout":
    """The stepper's `CompiledNewtonRollout` (built once per OCP, tolerance and iteration cap, kept in
    ``ocp.evaluators``: libraries, addresses, buffers)."""
    key = ("compiled_newton_rollout", stepper.tol, stepper.max_iter)
    if key not in stepper.ocp.evaluators:
        stepper.ocp.evaluators[key] = CompiledNewtonRollout(stepper)
    return stepper.ocp.evaluators[key]


def unsupported(stepper: StageNewton) -> str | None:
    """Why this stepper's rollout runs in Python (None: it can run compiled)."""
    ocp = stepper.ocp
    if stepper.library is None:
        return "compile: false (no C function to call)"
    if ocp.n_dynamics != ocp.space.ndx:
        return f"the dynamics rows ({ocp.n_dynamics}) are not square in the next state (ndx = {ocp.space.ndx})"
    return numpy_blas.available()


class CompiledNewtonRollout:
    """`NewtonRollout`'s forward pass as one numba call (same signature, same trial points)."""

    def __init__(self, stepper: StageNewton):
        why = unsupported(stepper)
        if why is not None:
            raise ValueError(f"the compiled Newton rollout cannot run: {why}")
        ocp, space, N = stepper.ocp, stepper.space, stepper.ocp.N
        self._c = CFunctions(space, ocp.cache_dir, {"fj": stepper.function}, {"fj": stepper.library},
                             ("fj", "integrate", "difference"))
        self.blas = numpy_blas.addresses()
        nx, ndx, nu = space.nx, space.ndx, ocp.nu
        self.params = np.ascontiguousarray(ocp.stage_params, float)
        work, iwork = numpy_blas.gelsd_workspace(ndx, ndx)
        e = np.empty
        # the least-squares scratch: column-major F_y, right-hand side, σ, work arrays, integers, rcond
        self.lsq = (e(ndx * ndx), e(ndx), e(ndx), work, iwork, e(8, np.int64), e(1))
        # F, F_y (column-major) at y and at a trial point; y, trial point, Newton step, α·δy and scratch vectors
        self.newton = (e(ndx), e(ndx * ndx), e(nx), e(nx), e(ndx), e(ndx), e(ndx))
        # x_acc, δx_t, K δx_t, δu_t, the linear prediction, two products
        self.stage = (e(nx), e(ndx), e(nu), e(nu), e(ndx), e(ndx), e(ndx))
        self.reals = np.array([stepper.tol, ocp.dt])
        self.ints = np.array([stepper.max_iter, space.nq, space.nv], np.int64)
        self._empty = (np.zeros((N + 1, ndx)), np.zeros((N, ndx, ndx)), np.zeros((N, ndx, nu)))

    def __call__(self, x0, xs, us, gaps, ak, K, lin: Linearization | None = None):
        xs_try, us_try = np.empty_like(xs), np.empty_like(us)
        fs, fx, fu = self._empty if lin is None else (lin.fs, lin.fx, lin.fu)
        arrays = [np.ascontiguousarray(a, float) for a in (x0, xs, us, gaps, ak, K, fs, fx, fu)]
        failed = rollout(*self._c.addresses, *self.blas, *self._c.buffers, self.params, *arrays,
                         lin is not None, xs_try, us_try, *self.lsq, *self.newton, *self.stage, self.reals,
                         self.ints)
        return (None, None, 1) if failed else (xs_try, us_try, 0)


# ----------------------------------------------------------------------------------------------------------------
# numba: every line mirrors `problems/dynamics_solve.py:newton_solve` or `NewtonRollout.__call__`, in NumPy's order

@njit(cache=True)
def _eval_fj(f_fj, argp, resp, iw, w, x, u, p, y, r, Jc):
    argp[0], argp[1], argp[2], argp[3] = x.ctypes.data, u.ctypes.data, p.ctypes.data, y.ctypes.data
    resp[0], resp[1] = r.ctypes.data, Jc.ctypes.data
    _call(f_fj, argp, resp, iw, w)  # the Python rollout does not read the return code either


@njit(cache=True)
def _binary(fn, argp, resp, iw, w, a, b, out):
    """``out = fn(a, b)``: the CasADi ``⊕`` or ``⊖``."""
    argp[0], argp[1], resp[0] = a.ctypes.data, b.ctypes.data, out.ctypes.data
    _call(fn, argp, resp, iw, w)


@njit(cache=True)
def _max_abs(r):
    """``float(np.max(np.abs(r)))``: NaN when an entry is NaN, as NumPy's max."""
    m = 0.0
    for i in range(r.shape[0]):
        a = abs(r[i])
        if math.isnan(a):
            return math.nan
        if a > m:
            m = a
    return m


@njit(cache=True)
def newton_solve(f_fj, f_int, dot, gelsd, argp, resp, iw, w, x, u, p, y, tol, max_iter, lsq, newton):
    """`problems/dynamics_solve.py:newton_solve` on ``y`` in place: damped Newton, least-squares steps,
    backtracking on ‖F‖₂. Returns ``‖F‖∞`` at the final ``y``."""
    r, Jc, _, yt, dy, adx, neg = newton
    a, bb, s, work, iwork, ints, rcond = lsq
    n = r.shape[0]
    _eval_fj(f_fj, argp, resp, iw, w, x, u, p, y, r, Jc)
    res = _max_abs(r)
    it = 0
    while res > tol and it < max_iter and math.isfinite(res):
        it += 1
        for i in range(n):
            neg[i] = -r[i]
        numpy_blas.lstsq(gelsd, Jc, n, dy.shape[0], neg, dy, a, bb, s, work, iwork, ints, rcond)
        n0, alpha = numpy_blas.dot(dot, r, r), 1.0
        while True:
            for j in range(dy.shape[0]):
                adx[j] = alpha * dy[j]
            _binary(f_int, argp, resp, iw, w, y, adx, yt)
            _eval_fj(f_fj, argp, resp, iw, w, x, u, p, yt, r, Jc)
            finite = True
            for i in range(n):
                if not math.isfinite(r[i]):
                    finite = False
                    break
            if (finite and numpy_blas.dot(dot, r, r) <= (1 - 1e-4 * alpha) * n0) or alpha < 1e-4:
                break
            alpha *= 0.5
        y[:] = yt
        res = _max_abs(r)
    return res


@njit(cache=True)
def rollout(f_fj, f_int, f_diff, gemv, dot, gelsd, argp, resp, iw, w, P, x0, xs, us, gaps, ak, K, fs, fx, fu,
            has_lin, xs_try, us_try, a, bb, s, work, iwork, ints, rcond, r, Jc, y, yt, dy, adx, neg,
            xa, dx, Kdx, du, pred, tmp, tmp2, reals, flags) -> bool:
    """`NewtonRollout.__call__`: writes ``xs_try``, ``us_try``; True when a stage's Newton solve failed (from the
    linear prediction and then from the constant-velocity guess)."""
    lsq = (a, bb, s, work, iwork, ints, rcond)
    newton = (r, Jc, y, yt, dy, adx, neg)
    tol, dt = reals[0], reals[1]
    max_iter, nq, nv = flags[0], flags[1], flags[2]
    N, ndx = us.shape[0], fs.shape[1]
    xa[:] = x0
    for t in range(N + 1):
        nonzero = False
        for j in range(ndx):
            if gaps[t, j] != 0.0:
                nonzero = True
                break
        if nonzero:
            _binary(f_int, argp, resp, iw, w, xa, gaps[t], xs_try[t])
        else:
            xs_try[t] = xa
        if t == N:
            break
        xt = xs_try[t]
        _binary(f_diff, argp, resp, iw, w, xs[t], xt, dx)
        numpy_blas.gemv(gemv, K[t], dx, Kdx)
        for i in range(us.shape[1]):
            us_try[t, i] = us[t, i] - ak[t, i] - Kdx[i]
        ut = us_try[t]
        if has_lin:  # x_{t+1} ⊕ (f̄_{t+1} + f_x δx + f_u δu)
            for i in range(us.shape[1]):
                du[i] = ut[i] - us[t, i]
            numpy_blas.gemv(gemv, fx[t], dx, tmp)
            numpy_blas.gemv(gemv, fu[t], du, tmp2)
            for j in range(ndx):
                pred[j] = fs[t + 1, j] + tmp[j] + tmp2[j]
            _binary(f_int, argp, resp, iw, w, xs[t + 1], pred, y)
        else:
            y[:] = xs[t + 1]
        res = newton_solve(f_fj, f_int, dot, gelsd, argp, resp, iw, w, xt, ut, P[t], y, tol, max_iter, lsq, newton)
        if not res <= tol:  # once more from the constant-velocity guess q ⊕ dt·v
            for j in range(ndx):
                tmp[j] = 0.0
            for j in range(nv):
                tmp[j] = dt * xt[nq + j]
            _binary(f_int, argp, resp, iw, w, xt, tmp, y)
            res = newton_solve(f_fj, f_int, dot, gelsd, argp, resp, iw, w, xt, ut, P[t], y, tol, max_iter, lsq,
                               newton)
            if not res <= tol:
                return True
        xa[:] = y
    return False
