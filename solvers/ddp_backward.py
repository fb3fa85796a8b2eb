"""DDP's backward pass (solvers/ddp.py): the NumPy reference and the numba kernel (same results), and the
reduced gradient of the total cost through the dynamics."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from solvers.ddp_model import Linearization
from solvers.iddp_kernels import cho_solve, cho_solve_inplace, cholesky_inplace


# -- backward pass -------------------------------------------------------------------------
@dataclass
class BackwardPass:
    k: np.ndarray  # (N, nu)   Crocoddyl convention: u⁺ = u − αk − K δx
    K: np.ndarray  # (N, nu, ndx)
    Qu: np.ndarray  # (N, nu)
    Quuk: np.ndarray  # (N, nu)  (Q_uu + ρI) k
    Vx: np.ndarray  # (N + 1, ndx)
    Vxx: np.ndarray  # (N + 1, ndx, ndx)


def _empty_backward(N, ndx, nu) -> BackwardPass:
    return BackwardPass(np.empty((N, nu)), np.empty((N, nu, ndx)), np.empty((N, nu)), np.empty((N, nu)),
                        np.empty((N + 1, ndx)), np.empty((N + 1, ndx, ndx)))


def backward_pass(lin: Linearization, reg: float, use_gaps: bool, reg_vxx: bool = True) -> BackwardPass | None:
    """Riccati sweep (reference NumPy implementation); None when ``Q_uu + ρI`` is not
    positive definite or the value function is not finite."""
    N, ndx, nu = lin.fu.shape
    bp = _empty_backward(N, ndx, nu)
    rx = reg if reg_vxx else 0.0
    Vxx = lin.hxx + rx * np.eye(ndx)
    Vx = lin.hx + (Vxx @ lin.fs[N] if use_gaps else 0.0)
    bp.Vx[N], bp.Vxx[N] = Vx, Vxx
    for t in range(N - 1, -1, -1):
        A, B = lin.fx[t], lin.fu[t]
        VA, VB = Vxx @ A, Vxx @ B
        Qx, Qu = lin.lx[t] + A.T @ Vx, lin.lu[t] + B.T @ Vx
        Qxx, Qxu = lin.Lxx[t] + A.T @ VA, lin.Lxu[t] + A.T @ VB
        Quu = lin.Luu[t] + B.T @ VB + reg * np.eye(nu)
        try:
            L = np.linalg.cholesky(Quu)
        except np.linalg.LinAlgError:
            return None
        sol = cho_solve(L, np.concatenate([Qu[:, None], Qxu.T], axis=1))
        k, K = sol[:, 0], sol[:, 1:]
        Vx = Qx - K.T @ Qu
        Vxx = Qxx - Qxu @ K
        Vxx = 0.5 * (Vxx + Vxx.T) + rx * np.eye(ndx)
        if use_gaps:
            Vx = Vx + Vxx @ lin.fs[t]
        if not (np.all(np.isfinite(Vx)) and np.all(np.isfinite(Vxx))):
            return None
        bp.k[t], bp.K[t], bp.Qu[t], bp.Quuk[t] = k, K, Qu, Quu @ k
        bp.Vx[t], bp.Vxx[t] = Vx, Vxx
    return bp


@njit(cache=True, fastmath=False, inline="always")
def _mat_mul(X, Y, out):
    """out = X Y."""
    for i in range(X.shape[0]):
        for j in range(Y.shape[1]):
            s = 0.0
            for p in range(X.shape[1]):
                s += X[i, p] * Y[p, j]
            out[i, j] = s


@njit(cache=True, fastmath=False, inline="always")
def _add_at_b(C, X, Y, out):
    """out = C + Xᵀ Y."""
    for i in range(X.shape[1]):
        for j in range(Y.shape[1]):
            s = C[i, j]
            for p in range(X.shape[0]):
                s += X[p, i] * Y[p, j]
            out[i, j] = s


@njit(cache=True, fastmath=False, inline="always")
def _add_at_vec(c, X, y, out):
    """out = c + Xᵀ y."""
    for i in range(X.shape[1]):
        s = c[i]
        for p in range(X.shape[0]):
            s += X[p, i] * y[p]
        out[i] = s


@njit(cache=True, fastmath=False)
def _backward_kernel(lx, lu, Lxx, Lxu, Luu, hx, hxx, fx, fu, fs, reg, rx, use_gaps, k, K, Qu_out, Quuk, Vx_out,
                     Vxx_out):
    """`backward_pass` as compiled loops (numba), into preallocated buffers."""
    N, ndx, nu = fu.shape
    Vxx = Vxx_out[N]
    Vx = Vx_out[N]
    for i in range(ndx):
        for j in range(ndx):
            Vxx[i, j] = hxx[i, j]
        Vxx[i, i] += rx
    for i in range(ndx):
        s = hx[i]
        if use_gaps:
            for j in range(ndx):
                s += Vxx[i, j] * fs[N, j]
        Vx[i] = s
    VA = np.empty((ndx, ndx))
    VB = np.empty((ndx, nu))
    Qx = np.empty(ndx)
    Qu = np.empty(nu)
    Qxx = np.empty((ndx, ndx))
    Qxu = np.empty((ndx, nu))
    M = np.empty((nu, nu))
    Mc = np.empty((nu, nu))
    R = np.empty((nu, 1 + ndx))
    for t in range(N - 1, -1, -1):
        A, B = fx[t], fu[t]
        Vxx1, Vx1 = Vxx_out[t + 1], Vx_out[t + 1]
        _mat_mul(Vxx1, A, VA)
        _mat_mul(Vxx1, B, VB)
        _add_at_vec(lx[t], A, Vx1, Qx)  # Q_x = ℓ_x + Aᵀ V_x'
        _add_at_b(Lxx[t], A, VA, Qxx)  # Q_xx = ℓ_xx + Aᵀ V_xx' A
        _add_at_b(Lxu[t], A, VB, Qxu)
        _add_at_vec(lu[t], B, Vx1, Qu)
        _add_at_b(Luu[t], B, VB, M)
        for i in range(nu):
            M[i, i] += reg
        for i in range(nu):  # right-hand sides [Qu | Qux]
            R[i, 0] = Qu[i]
            for j in range(ndx):
                R[i, 1 + j] = Qxu[j, i]
        # (Q_uu + ρI) k: keep the unfactorized matrix for Quuk
        Mc[:, :] = M
        if not cholesky_inplace(M, nu):  # shared with IDDP's kernel
            return False
        cho_solve_inplace(M, R, nu, 1 + ndx)
        for i in range(nu):
            k[t, i] = R[i, 0]
            Qu_out[t, i] = Qu[i]
            for j in range(ndx):
                K[t, i, j] = R[i, 1 + j]
        for i in range(nu):
            s = 0.0
            for j in range(nu):
                s += Mc[i, j] * R[j, 0]
            Quuk[t, i] = s
        Vxx = Vxx_out[t]
        Vx = Vx_out[t]
        for i in range(ndx):
            s = Qx[i]
            for p in range(nu):
                s -= K[t, p, i] * Qu[p]
            Vx[i] = s
            for j in range(ndx):
                s = Qxx[i, j]
                for p in range(nu):
                    s -= Qxu[i, p] * K[t, p, j]
                Vxx[i, j] = s
        for i in range(ndx):
            for j in range(i):
                v = 0.5 * (Vxx[i, j] + Vxx[j, i])
                Vxx[i, j] = v
                Vxx[j, i] = v
            Vxx[i, i] += rx
        if use_gaps:
            for i in range(ndx):
                s = 0.0
                for j in range(ndx):
                    s += Vxx[i, j] * fs[t, j]
                Vx[i] += s
        for i in range(ndx):
            if not np.isfinite(Vx[i]):
                return False
            for j in range(ndx):
                if not np.isfinite(Vxx[i, j]):
                    return False
    return True


def backward_pass_compiled(lin: Linearization, reg: float, use_gaps: bool, reg_vxx: bool = True) -> BackwardPass | None:
    """`backward_pass` through the numba kernel."""
    N, ndx, nu = lin.fu.shape
    bp = _empty_backward(N, ndx, nu)
    ok = _backward_kernel(lin.lx, lin.lu, lin.Lxx, lin.Lxu, lin.Luu, lin.hx, lin.hxx, lin.fx, lin.fu, lin.fs, float(reg),
                           float(reg if reg_vxx else 0.0), bool(use_gaps), bp.k, bp.K, bp.Qu, bp.Quuk, bp.Vx,
                           bp.Vxx)
    return bp if ok else None


@njit(cache=True, fastmath=False)
def _reduced_gradient_kernel(lx, lu, hx, fx, fu, g):
    N, ndx, nu = fu.shape
    p = hx.copy()
    pn = np.empty(ndx)
    for t in range(N - 1, -1, -1):
        _add_at_vec(lu[t], fu[t], p, g[t])
        _add_at_vec(lx[t], fx[t], p, pn)
        p[:] = pn


def reduced_gradient(lin: Linearization) -> np.ndarray:
    """``∇_u`` of the Lagrangian with the adjoint ``p_N = h_x``, ``p_t = ℓ_x + f_xᵀ p_{t+1}``
    (the gradient of the total cost through the dynamics on a feasible trajectory)."""
    g = np.empty_like(lin.lu)
    _reduced_gradient_kernel(lin.lx, lin.lu, lin.hx, lin.fx, lin.fu, g)
    return g
