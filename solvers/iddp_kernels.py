"""Compiled (numba) backward pass and linear rollout of IDDP.

Same mathematics as the reference NumPy implementation in `solvers/iddp.py`
(`backward_pass`, `linear_rollout`): eq. (17) condensed by eliminating δλ, one
Cholesky factorization per stage, gains of eq. (11), value recursion. Written
as plain loops into preallocated buffers so a stage costs no Python call and no
allocation. A test checks the iterates of both paths agree to 1e-10.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, fastmath=False)
def _cholesky_inplace(M, n):
    """Lower Cholesky factor in the lower triangle of M; False when M is not positive definite."""
    for j in range(n):
        s = M[j, j]
        for p in range(j):
            s -= M[j, p] * M[j, p]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        M[j, j] = d
        for i in range(j + 1, n):
            s = M[i, j]
            for p in range(j):
                s -= M[i, p] * M[j, p]
            M[i, j] = s / d
    return True


@njit(cache=True, fastmath=False)
def _cho_solve_inplace(L, B, n, m):
    """Solve (L Lᵀ) X = B in place for the m columns of B."""
    for col in range(m):
        for i in range(n):
            s = B[i, col]
            for p in range(i):
                s -= L[i, p] * B[p, col]
            B[i, col] = s / L[i, i]
        for i in range(n - 1, -1, -1):
            s = B[i, col]
            for p in range(i + 1, n):
                s -= L[p, i] * B[p, col]
            B[i, col] = s / L[i, i]


@njit(cache=True, fastmath=False)
def backward_pass_kernel(H, lx, lu, c, Cx, Cu, Cy, hx, hxx, cT, CT, lams, lam_k, lamT, lamT_k, mu, rho,
                         k, K, a, A, xi, Xi, xiT, XiT):
    """Fill the gain arrays; return False when a stage fails the inertia test."""
    N, nc, ndx = Cx.shape
    nu = Cu.shape[2]
    nw = nu + ndx
    nT = CT.shape[0]
    Vx = np.empty(ndx)
    Vxx = np.empty((ndx, ndx))
    # terminal node: V_N after maximising over δλ_N
    for i in range(nT):
        xiT[i] = mu * (cT[i] - (lamT[i] - lamT_k[i]) / mu)
        for j in range(ndx):
            XiT[i, j] = mu * CT[i, j]
    for j in range(ndx):
        s = hx[j]
        for i in range(nT):
            s += CT[i, j] * (lamT[i] + xiT[i])
        Vx[j] = s
        for l in range(ndx):
            s = hxx[j, l]
            for i in range(nT):
                s += mu * CT[i, j] * CT[i, l]
            Vxx[j, l] = s
    Cw = np.empty((nc, nw))
    chat = np.empty(nc)
    M = np.empty((nw, nw))
    R = np.empty((nw, 1 + ndx))  # [mw | Mwx], overwritten by the solution
    Mwx = np.empty((nw, ndx))
    Qx = np.empty(ndx)
    for t in range(N - 1, -1, -1):
        Ht = H[t]
        for i in range(nc):
            chat[i] = c[t, i] - (lams[t, i] - lam_k[t, i]) / mu
            for j in range(nu):
                Cw[i, j] = Cu[t, i, j]
            for j in range(ndx):
                Cw[i, nu + j] = Cy[t, i, j]
        for j in range(ndx):
            s = lx[t, j]
            for i in range(nc):
                s += Cx[t, i, j] * lams[t, i]
            Qx[j] = s
        # condensed matrix and right-hand sides
        for p in range(nw):
            for q in range(p + 1):
                s = Ht[ndx + p, ndx + q]
                if p >= nu and q >= nu:
                    s += Vxx[p - nu, q - nu]
                for i in range(nc):
                    s += mu * Cw[i, p] * Cw[i, q]
                M[p, q] = s
            M[p, p] += rho
            for q in range(ndx):
                s = Ht[ndx + p, q]
                for i in range(nc):
                    s += mu * Cw[i, p] * Cx[t, i, q]
                Mwx[p, q] = s
                R[p, 1 + q] = s
            s = lu[t, p] if p < nu else Vx[p - nu]
            for i in range(nc):
                s += Cw[i, p] * (lams[t, i] + mu * chat[i])
            R[p, 0] = s
        if not _cholesky_inplace(M, nw):
            return False
        _cho_solve_inplace(M, R, nw, 1 + ndx)
        for p in range(nw):
            for q in range(1 + ndx):
                R[p, q] = -R[p, q]
        for p in range(nu):
            k[t, p] = R[p, 0]
            for q in range(ndx):
                K[t, p, q] = R[p, 1 + q]
        for p in range(ndx):
            a[t, p] = R[nu + p, 0]
            for q in range(ndx):
                A[t, p, q] = R[nu + p, 1 + q]
        for i in range(nc):
            s = chat[i]
            for p in range(nw):
                s += Cw[i, p] * R[p, 0]
            xi[t, i] = mu * s
            for q in range(ndx):
                s = Cx[t, i, q]
                for p in range(nw):
                    s += Cw[i, p] * R[p, 1 + q]
                Xi[t, i, q] = mu * s
        # value function of stage t
        for j in range(ndx):
            s = Qx[j]
            for i in range(nc):
                s += mu * Cx[t, i, j] * chat[i]
            for p in range(nw):
                s += Mwx[p, j] * R[p, 0]
            Vx[j] = s
        for j in range(ndx):
            for l in range(ndx):
                s = Ht[j, l]
                for i in range(nc):
                    s += mu * Cx[t, i, j] * Cx[t, i, l]
                for p in range(nw):
                    s += Mwx[p, j] * R[p, 1 + l]
                Vxx[j, l] = s
        for j in range(ndx):  # symmetrize, as the reference does
            for l in range(j):
                v = 0.5 * (Vxx[j, l] + Vxx[l, j])
                Vxx[j, l] = v
                Vxx[l, j] = v
    return True


@njit(cache=True, fastmath=False)
def linear_rollout_kernel(k, K, a, A, xi, Xi, xiT, XiT, dx0, dxs, dus, dlams, dlamT):
    """Eq. (13) into preallocated arrays."""
    N, nu = k.shape
    ndx = a.shape[1]
    nc = xi.shape[1]
    for j in range(ndx):
        dxs[0, j] = dx0[j]
    for t in range(N):
        for p in range(nu):
            s = k[t, p]
            for q in range(ndx):
                s += K[t, p, q] * dxs[t, q]
            dus[t, p] = s
        for i in range(nc):
            s = xi[t, i]
            for q in range(ndx):
                s += Xi[t, i, q] * dxs[t, q]
            dlams[t, i] = s
        for p in range(ndx):
            s = a[t, p]
            for q in range(ndx):
                s += A[t, p, q] * dxs[t, q]
            dxs[t + 1, p] = s
    for i in range(xiT.shape[0]):
        s = xiT[i]
        for q in range(ndx):
            s += XiT[i, q] * dxs[N, q]
        dlamT[i] = s
