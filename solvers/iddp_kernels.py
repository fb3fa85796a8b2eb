"""Compiled (numba) kernels of IDDP's iteration.

Same mathematics as the reference NumPy implementation in `solvers/iddp.py`
(`backward_pass`, `linear_rollout`, `merit`, `merit_slope`, the residual norms):
eq. (17) condensed by eliminating δλ, one Cholesky factorization per stage and the
value recursion from the forward-substituted right-hand sides (`backward_pass_factors`);
the step of eq. (13) from those stage factors, one back substitution of a vector per
stage (`factor_rollout_kernel`), the gain matrices of eq. (11) only where they are
wanted (`gains_from_factors`, `feedback_gains`); then the merit of eq. (23), its slope
and the stopping residuals of eq. (21) without temporary arrays. Written as plain loops
into preallocated buffers so a stage costs no Python call and no allocation.
Tests check the iterates of both paths agree to within the round-off bounds of the
stage solves.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, fastmath=False)
def cholesky_inplace(M, n):
    """Lower Cholesky factor in the lower triangle of M; False when M is not positive definite.

    Column j's entries below the diagonal are computed eight (then four) rows at a time: each entry is still its
    own ``M[i, j] − Σ_p M[i, p] M[j, p]`` in ascending p, divided by the diagonal (the same value bit for bit as
    one row at a time), but the running sums are independent, so they overlap instead of waiting on one
    another's additions (four rows: about 1.5x faster on 48 x 48; eight: 5 % more on 48 and 60)."""
    for j in range(n):
        s = M[j, j]
        for p in range(j):
            s -= M[j, p] * M[j, p]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        M[j, j] = d
        i = j + 1
        while i + 7 < n:
            s0, s1, s2, s3 = M[i, j], M[i + 1, j], M[i + 2, j], M[i + 3, j]
            s4, s5, s6, s7 = M[i + 4, j], M[i + 5, j], M[i + 6, j], M[i + 7, j]
            for p in range(j):
                m = M[j, p]
                s0 -= M[i, p] * m
                s1 -= M[i + 1, p] * m
                s2 -= M[i + 2, p] * m
                s3 -= M[i + 3, p] * m
                s4 -= M[i + 4, p] * m
                s5 -= M[i + 5, p] * m
                s6 -= M[i + 6, p] * m
                s7 -= M[i + 7, p] * m
            M[i, j] = s0 / d
            M[i + 1, j] = s1 / d
            M[i + 2, j] = s2 / d
            M[i + 3, j] = s3 / d
            M[i + 4, j] = s4 / d
            M[i + 5, j] = s5 / d
            M[i + 6, j] = s6 / d
            M[i + 7, j] = s7 / d
            i += 8
        while i + 3 < n:
            s0, s1, s2, s3 = M[i, j], M[i + 1, j], M[i + 2, j], M[i + 3, j]
            for p in range(j):
                m = M[j, p]
                s0 -= M[i, p] * m
                s1 -= M[i + 1, p] * m
                s2 -= M[i + 2, p] * m
                s3 -= M[i + 3, p] * m
            M[i, j] = s0 / d
            M[i + 1, j] = s1 / d
            M[i + 2, j] = s2 / d
            M[i + 3, j] = s3 / d
            i += 4
        while i < n:
            s = M[i, j]
            for p in range(j):
                s -= M[i, p] * M[j, p]
            M[i, j] = s / d
            i += 1
    return True


#: the system size from which `cho_solve_rows` subtracts four rows per pass (measured: faster on Solo's 48 and 60,
#: slower on the UR5's 18)
BLOCKED_SOLVE = 32


@njit(cache=True, fastmath=False)
def add_rows(D, i, S, ps, fs, k, m, s0):
    """``D[i, :m] += Σⱼ fs[j] S[ps[j], s0:s0 + m]`` for j = 0, …, k − 1, in that order for every entry.

    Eight (then four) source rows per pass over the destination row: each entry receives the same products in
    the same order as with one row per pass (the same value bit for bit), but is loaded and stored an eighth as
    often (a backward pass on Solo: 4-6 % faster than with four).
    The row loops of the backward pass are written with it."""
    j = 0
    while j + 7 < k:
        p0, p1, p2, p3 = ps[j], ps[j + 1], ps[j + 2], ps[j + 3]
        p4, p5, p6, p7 = ps[j + 4], ps[j + 5], ps[j + 6], ps[j + 7]
        f0, f1, f2, f3 = fs[j], fs[j + 1], fs[j + 2], fs[j + 3]
        f4, f5, f6, f7 = fs[j + 4], fs[j + 5], fs[j + 6], fs[j + 7]
        for col in range(m):
            d = D[i, col]
            d += f0 * S[p0, s0 + col]
            d += f1 * S[p1, s0 + col]
            d += f2 * S[p2, s0 + col]
            d += f3 * S[p3, s0 + col]
            d += f4 * S[p4, s0 + col]
            d += f5 * S[p5, s0 + col]
            d += f6 * S[p6, s0 + col]
            d += f7 * S[p7, s0 + col]
            D[i, col] = d
        j += 8
    while j + 3 < k:
        p0, p1, p2, p3 = ps[j], ps[j + 1], ps[j + 2], ps[j + 3]
        f0, f1, f2, f3 = fs[j], fs[j + 1], fs[j + 2], fs[j + 3]
        for col in range(m):
            d = D[i, col]
            d += f0 * S[p0, s0 + col]
            d += f1 * S[p1, s0 + col]
            d += f2 * S[p2, s0 + col]
            d += f3 * S[p3, s0 + col]
            D[i, col] = d
        j += 4
    while j < k:
        p0, f0 = ps[j], fs[j]
        for col in range(m):
            D[i, col] += f0 * S[p0, s0 + col]
        j += 1


@njit(cache=True, fastmath=False)
def _forward_rowwise(L, B, n, m):
    """L X = B in place, one row of B subtracted per pass (structural zeros of L skipped)."""
    for i in range(n):
        for p in range(i):
            f = L[i, p]
            if f != 0.0:
                for col in range(m):
                    B[i, col] -= f * B[p, col]
        d = 1.0 / L[i, i]
        for col in range(m):
            B[i, col] *= d


@njit(cache=True, fastmath=False)
def _back_rowwise(L, B, n, m):
    """Lᵀ X = B in place, one row of B subtracted per pass (structural zeros of L skipped)."""
    for i in range(n - 1, -1, -1):
        for p in range(i + 1, n):
            f = L[p, i]
            if f != 0.0:
                for col in range(m):
                    B[i, col] -= f * B[p, col]
        d = 1.0 / L[i, i]
        for col in range(m):
            B[i, col] *= d


@njit(cache=True, fastmath=False)
def cho_solve_inplace(L, B, n, m):
    """Solve (L Lᵀ) X = B in place for the m columns of B (row operations: contiguous; structural zeros of L
    skipped); `cho_solve_rows`, with its workspace allocated here when it needs one."""
    if n < BLOCKED_SOLVE:
        _forward_rowwise(L, B, n, m)
        _back_rowwise(L, B, n, m)
    else:
        cho_solve_rows(L, B, n, m, np.empty(n, np.int64), np.empty(n))


@njit(cache=True, fastmath=False)
def cho_solve_rows(L, B, n, m, ps, fs):
    """`cho_solve_inplace` with its workspace (``ps``, ``fs``: n entries each) given: `forward_solve_rows`, then
    `back_solve_rows`. Each column of B is solved by the same operations whatever m, so a column solved alone
    equals the same column solved among others, bit for bit."""
    forward_solve_rows(L, B, n, m, ps, fs)
    back_solve_rows(L, B, n, m, ps, fs)


@njit(cache=True, fastmath=False)
def forward_solve_rows(L, B, n, m, ps, fs):
    """L X = B in place for the m columns of B. From `BLOCKED_SOLVE` rows on, eight (then four) rows of B are
    subtracted per pass (`add_rows`; ``b − l x`` computed as ``b + (−l) x``, the same value: negation is exact);
    below, where gathering the nonzeros costs more than it saves, one at a time. Both give the same values bit for
    bit."""
    if n < BLOCKED_SOLVE:
        _forward_rowwise(L, B, n, m)
        return
    for i in range(n):
        _eliminate_row(L, B, i, 0, i, False, m, ps, fs)


@njit(cache=True, fastmath=False)
def back_solve_rows(L, B, n, m, ps, fs):
    """Lᵀ X = B in place for the m columns of B, as `forward_solve_rows`."""
    if n < BLOCKED_SOLVE:
        _back_rowwise(L, B, n, m)
        return
    for i in range(n - 1, -1, -1):
        _eliminate_row(L, B, i, i + 1, n, True, m, ps, fs)


@njit(cache=True, fastmath=False)
def _eliminate_row(L, B, i, lo, hi, transposed, m, ps, fs):
    """One substitution step of `cho_solve_rows`: ``B[i] ← (B[i] − Σ_p l_p B[p]) / L[i, i]`` over p in [lo, hi),
    ``l_p = L[i, p]`` (forward) or ``L[p, i]`` (back, ``transposed``), zeros skipped, p ascending."""
    k = 0
    for p in range(lo, hi):
        f = L[p, i] if transposed else L[i, p]
        if f != 0.0:
            ps[k] = p
            fs[k] = -f
            k += 1
    add_rows(B, i, B, ps, fs, k, m, 0)
    d = 1.0 / L[i, i]
    for col in range(m):
        B[i, col] *= d


def cho_solve(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(L Lᵀ)⁻¹ b`` from a lower Cholesky factor (SciPy triangular solves; the NumPy reference paths)."""
    from scipy.linalg import solve_triangular

    y = solve_triangular(L, b, lower=True, check_finite=False)
    return solve_triangular(L.T, y, lower=False, check_finite=False)


@njit(cache=True, fastmath=False)
def _terminal_gradient(hx, cT, CT, lamT, lamT_k, mu, xiT, Vx):
    """The terminal node's multiplier step ξ_N = μ ĉ_N and gradient V_x = h_x + C_Nᵀ(λ_N + ξ_N)."""
    for i in range(CT.shape[0]):
        xiT[i] = mu * (cT[i] - (lamT[i] - lamT_k[i]) / mu)
    for j in range(CT.shape[1]):
        s = hx[j]
        for i in range(CT.shape[0]):
            s += CT[i, j] * (lamT[i] + xiT[i])
        Vx[j] = s


@njit(cache=True, fastmath=False, inline="always")
def _constraint_row(t, i, Cu, Cy, Cw, nzw, nw_of):
    """Row i of stage t's C_w = [C_u C_y] into ``Cw[i]`` and its nonzero columns, ascending, into
    ``nzw[i, :nw_of[i]]`` (listed and counted without a branch); returns their number."""
    nu, ndx = Cu.shape[2], Cy.shape[2]
    for j in range(nu):
        Cw[i, j] = Cu[t, i, j]
    for j in range(ndx):
        Cw[i, nu + j] = Cy[t, i, j]
    nz = 0
    for j in range(nu + ndx):
        nzw[i, nz] = j
        nz += Cw[i, j] != 0.0
    nw_of[i] = nz
    return nz


@njit(cache=True, fastmath=False)
def _stage_rows(t, lx, c, Cx, Cu, Cy, lams, lam_k, mu, chat, Cw, rows, xrows, Qx, nzw, nw_of):
    """Stage t's ĉ = c − (λ − λᵏ)/μ, C_w = [C_u C_y], Q_x = ℓ_x + C_xᵀλ, its rows with a nonzero (u, y) part
    (``rows``) and x part (``xrows``), and each row's nonzero columns of C_w, ascending, ``nzw[i, :nw_of[i]]``:
    ``(len(rows), len(xrows))``. The loops over a row's p that skipped C_w's zeros with a test per entry run over
    that list instead: the same terms in the same order, without a hard-to-predict branch per entry (C_w is 2-15 %
    nonzero; 6-9 % of a backward pass on Solo)."""
    nc, ndx = Cx.shape[1], Cx.shape[2]
    nr = 0
    nxr = 0
    for i in range(nc):
        chat[i] = c[t, i] - (lams[t, i] - lam_k[t, i]) / mu
        if _constraint_row(t, i, Cu, Cy, Cw, nzw, nw_of):
            rows[nr] = i
            nr += 1
        nzx = 0
        for j in range(ndx):
            nzx += Cx[t, i, j] != 0.0
        if nzx:
            xrows[nxr] = i
            nxr += 1
    # Q_x row by row: each entry's sum keeps its order (ascending rows), the inner loop runs over contiguous j
    for j in range(ndx):
        Qx[j] = lx[t, j]
    for r in range(nxr):
        i = xrows[r]
        li = lams[t, i]
        for j in range(ndx):
            Qx[j] += Cx[t, i, j] * li
    return nr, nxr


@njit(cache=True, fastmath=False)
def _stage_rhs(t, lu, Vx, lams, mu, chat, Cw, rows, nr, nzw, nw_of, R):
    """``R[:, 0] = [ℓ_u; V_x] + Σᵢ C_wᵢᵀ(λᵢ + μ ĉᵢ)`` over the rows with a (u, y) part: the right-hand side of stage t's
    condensed system (eq. 17), ``Vx`` the next stage's value gradient."""
    nu, nw = lu.shape[1], R.shape[0]
    for p in range(nw):
        R[p, 0] = lu[t, p] if p < nu else Vx[p - nu]
    for r in range(nr):
        i = rows[r]
        wi = lams[t, i] + mu * chat[i]
        for b in range(nw_of[i]):
            p = nzw[i, b]
            R[p, 0] += Cw[i, p] * wi


@njit(cache=True, fastmath=False)
def _stage_value_gradient(t, y0, Y, chat, Cx, Qx, xrows, nxr, mu, Vx):
    """Stage t's value gradient ``V_x = Q_x + μ C_xᵀĉ − Y_xᵀ y₀`` into ``Vx``: ``y0[:, 0] = L⁻¹ m_w`` (the forward
    solve of the right-hand side), ``Y[:, 1:] = L⁻¹ M_wx`` (M_wxᵀ M⁻¹ m_w = Y_xᵀ y₀, with M = L Lᵀ)."""
    ndx = Cx.shape[2]
    for j in range(ndx):
        Vx[j] = Qx[j]
    for r in range(nxr):
        i = xrows[r]
        f = mu * chat[i]
        for j in range(ndx):
            Vx[j] += f * Cx[t, i, j]
    for p in range(Y.shape[0]):
        f = y0[p, 0]
        for j in range(ndx):
            Vx[j] -= Y[p, 1 + j] * f


@njit(cache=True, fastmath=False)
def backward_vector_pass(lx, lu, c, Cx, Cu, Cy, hx, cT, CT, lams, lam_k, lamT, lamT_k, mu, Ls, Ys, y0s, xiT):
    """A second-order correction's backward pass: constraint values ``(c, cT)``, everything else the last
    `backward_pass_factors` call's (same H, C, λ, λᵏ, μ, ρ), whose stage factors ``Ls`` and ``Ys[:, :, 1:]`` = L⁻¹ M_wx
    do not depend on c and are reused. Writes ``y0s[t, :, 0]`` = L⁻¹ m_w (the part of ``Ys[t, :, 0]`` c changes)
    and ξ_N: the right-hand side, its forward solve and the value gradient are the full pass's operations in its
    order (`_stage_rhs`, `forward_solve_rows`, `_stage_value_gradient`), so every entry is the full pass's value
    bit for bit; `factor_rollout_kernel` on ``(Ls, Ys, y0s)`` is then the correction's step."""
    N, nc, ndx = Cx.shape
    nw = Cu.shape[2] + ndx
    Vx = np.empty(ndx)
    _terminal_gradient(hx, cT, CT, lamT, lamT_k, mu, xiT, Vx)
    Cw = np.empty((nc, nw))
    chat = np.empty(nc)
    Qx = np.empty(ndx)
    rows = np.empty(nc, np.int64)
    xrows = np.empty(nc, np.int64)
    nzw = np.empty((nc, nw), np.int64)
    nw_of = np.empty(nc, np.int64)
    ps, fs = np.empty(nw, np.int64), np.empty(nw)
    for t in range(N - 1, -1, -1):
        R = y0s[t]
        nr, nxr = _stage_rows(t, lx, c, Cx, Cu, Cy, lams, lam_k, mu, chat, Cw, rows, xrows, Qx, nzw, nw_of)
        _stage_rhs(t, lu, Vx, lams, mu, chat, Cw, rows, nr, nzw, nw_of, R)
        forward_solve_rows(Ls[t], R, nw, 1, ps, fs)
        _stage_value_gradient(t, R, Ys[t], chat, Cx, Qx, xrows, nxr, mu, Vx)


def factor_buffers(N: int, nu: int, ndx: int, alloc=np.empty, sets: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The stage factors `backward_pass_factors` writes: L (lower triangle of ``(N, nw, nw)``) and
    ``Y = L⁻¹ [m_w | M_wx]`` (``(N, nw, 1 + ndx)``), nw = nu + ndx; with ``sets`` > 0, that many of each, stacked."""
    nw = nu + ndx
    lead = (sets,) if sets else ()
    return alloc(lead + (N, nw, nw)), alloc(lead + (N, nw, 1 + ndx))


@njit(cache=True, fastmath=False)
def backward_pass_factors(H, lx, lu, c, Cx, Cu, Cy, hx, hxx, cT, CT, lams, lam_k, lamT, lamT_k, mu, rho,
                          xiT, XiT, Ls, Ys):
    """Eq. (17) condensed, stage by stage from N − 1 down, without its gains: the matrix
    M = Q_ww + μ C_wᵀC_w + ρI (its Cholesky factor L in the lower triangle of ``Ls[t]``), ``Ys[t] = L⁻¹ [m_w | M_wx]``
    by forward substitution, and the value function from those alone (``V_xx = Q_xx + μ C_xᵀC_x − Y_xᵀY_x``, ``V_x``
    by `_stage_value_gradient`), with the terminal ξ_N, Ξ_N; False at the first stage that fails the inertia test (M
    not positive definite). No back substitution: the step is `factor_rollout_kernel`'s (one vector per stage), the
    gains matrices `gains_from_factors`' when wanted; a pass costs about a fifth less, one that fails (on Solo, 4 of
    9 fail at mid-horizon) spends nothing on gains."""
    N, nc, ndx = Cx.shape
    nu = Cu.shape[2]
    nw = nu + ndx
    nT = CT.shape[0]
    Vx = np.empty(ndx)
    Vxx = np.empty((ndx, ndx))  # lower triangle only: M reads no more
    # terminal node: V_N after maximising over δλ_N
    _terminal_gradient(hx, cT, CT, lamT, lamT_k, mu, xiT, Vx)
    for i in range(nT):
        for j in range(ndx):
            XiT[i, j] = mu * CT[i, j]
    for j in range(ndx):
        for l in range(j + 1):
            s = hxx[j, l]
            for i in range(nT):
                s += mu * CT[i, j] * CT[i, l]
            Vxx[j, l] = s
    Cw = np.empty((nc, nw))
    chat = np.empty(nc)
    Qx = np.empty(ndx)
    nzw = np.empty((nc, nw), np.int64)
    nw_of = np.empty(nc, np.int64)
    rows = np.empty(nc, np.int64)  # constraint rows with a nonzero (u, y) part at this stage
    xrows = np.empty(nc, np.int64)  # rows with a nonzero x part
    ps = np.empty(nw, np.int64)  # the workspace of the row solves and of V_xx's rows
    fs = np.empty(nw)
    for t in range(N - 1, -1, -1):
        Ht = H[t]
        M = Ls[t]
        Y = Ys[t]  # [m_w | M_wx], then L⁻¹ of it
        nr, nxr = _stage_rows(t, lx, c, Cx, Cu, Cy, lams, lam_k, mu, chat, Cw, rows, xrows, Qx, nzw, nw_of)
        # condensed matrix, as rank-one updates over the active rows (inactive path rows are all-zero; structural
        # zeros of C_w, e.g. F_y = −I, are skipped), and right-hand sides; Y[:, 0] reads V_x of stage t + 1
        for p in range(nw):
            for q in range(p + 1):
                M[p, q] = Ht[ndx + p, ndx + q]
            for q in range(ndx):
                Y[p, 1 + q] = Ht[ndx + p, q]
        for p in range(ndx):
            for q in range(p + 1):
                M[nu + p, nu + q] += Vxx[p, q]
        for r in range(nr):
            i = rows[r]
            for b in range(nw_of[i]):
                p = nzw[i, b]
                f = mu * Cw[i, p]
                for q in range(p + 1):
                    M[p, q] += f * Cw[i, q]
                for q in range(ndx):
                    Y[p, 1 + q] += f * Cx[t, i, q]
        _stage_rhs(t, lu, Vx, lams, mu, chat, Cw, rows, nr, nzw, nw_of, Y)
        for p in range(nw):
            M[p, p] += rho
        if not cholesky_inplace(M, nw):
            return False
        forward_solve_rows(M, Y, nw, 1 + ndx, ps, fs)
        # value function of stage t: V_x from y₀ = Y[:, 0], V_xx = Q_xx + μ C_xᵀC_x − Y_xᵀY_x (lower triangle)
        _stage_value_gradient(t, Y, Y, chat, Cx, Qx, xrows, nxr, mu, Vx)
        for j in range(ndx):
            for l in range(j + 1):
                Vxx[j, l] = Ht[j, l]
        for r in range(nxr):
            i = xrows[r]
            for j in range(ndx):
                cij = Cx[t, i, j]
                if cij != 0.0:
                    g = mu * cij
                    for l in range(j + 1):
                        Vxx[j, l] += g * Cx[t, i, l]
        for j in range(ndx):
            # row j of Y_xᵀY_x, p ascending, eight rows of Y per pass (`add_rows`); zero entries of Y_x skipped
            nzp = 0
            for p in range(nw):
                f = Y[p, 1 + j]
                ps[nzp] = p
                fs[nzp] = -f
                nzp += f != 0.0
            add_rows(Vxx, j, Y, ps, fs, nzp, j + 1, 1)
    return True


@njit(cache=True, fastmath=False)
def _back_substituted(Ls, Ys, t, R, ps, fs):
    """``R = −L⁻ᵀ Ys[t]`` = −M⁻¹ [m_w | M_wx] = [k_w | K_w] of stage t (eq. 11), from its factors."""
    nw = R.shape[0]
    m = R.shape[1]
    for p in range(nw):
        for q in range(m):
            R[p, q] = Ys[t, p, q]
    back_solve_rows(Ls[t], R, nw, m, ps, fs)
    for p in range(nw):
        for q in range(m):
            R[p, q] = -R[p, q]


@njit(cache=True, fastmath=False)
def gains_from_factors(c, Cx, Cu, Cy, lams, lam_k, mu, Ls, Ys, k, K, a, A, xi, Xi):
    """The gains of eq. (11) from `backward_pass_factors`' stage factors: k, K, a, A from [k_w | K_w] =
    −L⁻ᵀ Ys[t] (`_back_substituted`), ξ = μ(ĉ + C_w k_w), Ξ = μ(C_x + C_w K_w)."""
    N, nc, ndx = Cx.shape
    nu = Cu.shape[2]
    nw = nu + ndx
    R = np.empty((nw, 1 + ndx))
    Cw = np.empty((nc, nw))
    nzw = np.empty((nc, nw), np.int64)
    nw_of = np.empty(nc, np.int64)
    ps, fs = np.empty(nw, np.int64), np.empty(nw)
    for t in range(N):
        _back_substituted(Ls, Ys, t, R, ps, fs)
        for p in range(nu):
            k[t, p] = R[p, 0]
            for q in range(ndx):
                K[t, p, q] = R[p, 1 + q]
        for p in range(ndx):
            a[t, p] = R[nu + p, 0]
            for q in range(ndx):
                A[t, p, q] = R[nu + p, 1 + q]
        for i in range(nc):
            _constraint_row(t, i, Cu, Cy, Cw, nzw, nw_of)
            s = c[t, i] - (lams[t, i] - lam_k[t, i]) / mu
            for b in range(nw_of[i]):
                p = nzw[i, b]
                s += Cw[i, p] * R[p, 0]
            xi[t, i] = mu * s
            for q in range(ndx):
                Xi[t, i, q] = Cx[t, i, q]
            for b in range(nw_of[i]):
                p = nzw[i, b]
                cip = Cw[i, p]
                for q in range(ndx):
                    Xi[t, i, q] += cip * R[p, 1 + q]
            for q in range(ndx):
                Xi[t, i, q] *= mu


@njit(cache=True, fastmath=False)
def feedback_gains(Ls, Ys, K):
    """K of eq. (11) alone from the stage factors: `gains_from_factors`' K, bit for bit (the same
    `_back_substituted`)."""
    N, nw = Ls.shape[0], Ls.shape[1]
    nu, ndx = K.shape[1], K.shape[2]
    R = np.empty((nw, 1 + ndx))
    ps, fs = np.empty(nw, np.int64), np.empty(nw)
    for t in range(N):
        _back_substituted(Ls, Ys, t, R, ps, fs)
        for p in range(nu):
            for q in range(ndx):
                K[t, p, q] = R[p, 1 + q]


@njit(cache=True, fastmath=False)
def factor_rollout_kernel(Ls, Ys, Y0, c, lams, lam_k, mu, Cx, Cu, Cy, xiT, XiT, dx0, dxs, dus, dlams, dlamT):
    """The linear rollout (eq. 13) from the stage factors, without gain matrices: from δx₀ = ``dx0``,
    ``δw_t = −L⁻ᵀ(y₀ + Y_x δx_t)`` (= k_w + K_w δx_t: δu_t and δx_{t+1}) and
    ``δλ_t = μ(ĉ + C_x δx_t + C_u δu_t + C_y δx_{t+1})`` (= ξ + Ξ δx_t), ``δλ_N = ξ_N + Ξ_N δx_N``; y₀ is
    ``Y0[t, :, 0]`` (``Ys`` itself, or a correction's `backward_vector_pass`), Y_x = ``Ys[t, :, 1:]``. The back
    substitution of one vector runs by rows of L (contiguous): x_i = r_i / L_ii, then r_p −= L_ip x_i for p < i."""
    N, nc, ndx = Cx.shape
    nu = Cu.shape[2]
    nw = nu + ndx
    r = np.empty(nw)
    steps = np.empty(nc)
    for j in range(ndx):
        dxs[0, j] = dx0[j]
    y0, Yx = Y0[:, :, 0], Ys[:, :, 1:]
    for t in range(N):
        L = Ls[t]
        _affine_rows(y0, Yx, t, dxs[t], r, nw)  # r = y₀ + Y_x δx_t
        for i in range(nw - 1, -1, -1):
            x = r[i] / L[i, i]
            r[i] = x
            for q in range(i):
                r[q] -= L[i, q] * x
        for q in range(nu):
            dus[t, q] = -r[q]
        for q in range(ndx):
            dxs[t + 1, q] = -r[nu + q]
        _row_steps(Cx, Cu, Cy, t, dxs, dus, steps)
        for i in range(nc):
            dlams[t, i] = mu * ((c[t, i] - (lams[t, i] - lam_k[t, i]) / mu) + steps[i])
    for i in range(xiT.shape[0]):
        s = xiT[i]
        for j in range(ndx):
            s += XiT[i, j] * dxs[N, j]
        dlamT[i] = s


@njit(cache=True, fastmath=False)
def _affine_rows(b, G, t, x, out, n):
    """``out[t, r] = b[t, r] + Σ_q G[t, r, q] x[q]`` for r < n, q ascending. Four rows per pass: each row's sum is
    its own chain of additions in the one-row order (the same value bit for bit), and the four chains overlap
    instead of each waiting on its previous addition."""
    m = x.shape[0]
    r = 0
    while r + 3 < n:
        s0, s1, s2, s3 = b[t, r], b[t, r + 1], b[t, r + 2], b[t, r + 3]
        for q in range(m):
            xq = x[q]
            s0 += G[t, r, q] * xq
            s1 += G[t, r + 1, q] * xq
            s2 += G[t, r + 2, q] * xq
            s3 += G[t, r + 3, q] * xq
        out[r], out[r + 1], out[r + 2], out[r + 3] = s0, s1, s2, s3
        r += 4
    while r < n:
        s = b[t, r]
        for q in range(m):
            s += G[t, r, q] * x[q]
        out[r] = s
        r += 1


@njit(cache=True, fastmath=False)
def linear_rollout_kernel(k, K, a, A, xi, Xi, xiT, XiT, dx0, dxs, dus, dlams, dlamT):
    """Eq. (13) into preallocated arrays."""
    N, nu = k.shape
    ndx = a.shape[1]
    nc = xi.shape[1]
    for j in range(ndx):
        dxs[0, j] = dx0[j]
    for t in range(N):
        _affine_rows(k, K, t, dxs[t], dus[t], nu)
        _affine_rows(xi, Xi, t, dxs[t], dlams[t], nc)
        _affine_rows(a, A, t, dxs[t], dxs[t + 1], ndx)
    for i in range(xiT.shape[0]):
        s = xiT[i]
        for q in range(ndx):
            s += XiT[i, q] * dxs[N, q]
        dlamT[i] = s


@njit(cache=True, fastmath=False)
def constraint_directional(Cx, Cu, Cy, w, dxs, dus):
    """Σ_t w_tᵀ (C_x δx_t + C_u δu_t + C_y δx_{t+1}): the constraint part of a merit slope."""
    N, nc = Cx.shape[0], Cx.shape[1]
    total = 0.0
    for t in range(N):
        for i in range(nc):
            wi = w[t, i]
            if wi == 0.0:
                continue
            total += wi * _row_step(Cx, Cu, Cy, t, i, dxs, dus)
    return total


@njit(cache=True, fastmath=False, inline="always")
def _row_step(Cx, Cu, Cy, t, i, dxs, dus):
    """Row i of C_x δx_t + C_u δu_t + C_y δx_{t+1}."""
    s = 0.0
    for j in range(Cx.shape[2]):
        s += Cx[t, i, j] * dxs[t, j] + Cy[t, i, j] * dxs[t + 1, j]
    for j in range(Cu.shape[2]):
        s += Cu[t, i, j] * dus[t, j]
    return s


@njit(cache=True, fastmath=False)
def _row_steps(Cx, Cu, Cy, t, dxs, dus, out):
    """`_row_step` of every row i into ``out[i]``, four rows per pass: each row's sum keeps its own chain of
    additions in `_row_step`'s order (the same value bit for bit); the four chains overlap."""
    nc, ndx, nu = Cx.shape[1], Cx.shape[2], Cu.shape[2]
    i = 0
    while i + 3 < nc:
        s0, s1, s2, s3 = 0.0, 0.0, 0.0, 0.0
        for j in range(ndx):
            x0, x1 = dxs[t, j], dxs[t + 1, j]
            s0 += Cx[t, i, j] * x0 + Cy[t, i, j] * x1
            s1 += Cx[t, i + 1, j] * x0 + Cy[t, i + 1, j] * x1
            s2 += Cx[t, i + 2, j] * x0 + Cy[t, i + 2, j] * x1
            s3 += Cx[t, i + 3, j] * x0 + Cy[t, i + 3, j] * x1
        for j in range(nu):
            v = dus[t, j]
            s0 += Cu[t, i, j] * v
            s1 += Cu[t, i + 1, j] * v
            s2 += Cu[t, i + 2, j] * v
            s3 += Cu[t, i + 3, j] * v
        out[i], out[i + 1], out[i + 2], out[i + 3] = s0, s1, s2, s3
        i += 4
    while i < nc:
        out[i] = _row_step(Cx, Cu, Cy, t, i, dxs, dus)
        i += 1


@njit(cache=True, fastmath=False)
def lagrangian_gradient_inf(lx, lu, Cx, Cu, Cy, hx, CT, lams, lamT):
    """‖∇_{x_1..x_N, u} L‖∞ without forming the gradient arrays (NaN if an entry is not finite).

    Each entry is its sum in a fixed order: ℓ_u + Σᵢ C_u[i]λᵢ, and (0 + Σᵢ C_y(t)[i]λ_t,i) + ℓ_x(t+1) +
    Σᵢ C_x(t+1)[i]λ_{t+1},i (or h_x + C_Nᵀλ_N at the end), i ascending; a stage's entries are accumulated together,
    one constraint row at a time over contiguous columns (the same sums, vectorized)."""
    N, nc, ndx = Cx.shape
    nu = Cu.shape[2]
    gu = np.empty(nu)
    gx = np.empty(ndx)
    worst = 0.0
    for t in range(N):
        for j in range(nu):
            gu[j] = lu[t, j]
        for j in range(ndx):  # ∇_{x_{t+1}} L = C_y(t)ᵀλ_t + [C_x(t+1)ᵀλ_{t+1} + ℓ_x(t+1) | terminal]
            gx[j] = 0.0
        for i in range(nc):
            li = lams[t, i]
            for j in range(nu):
                gu[j] += Cu[t, i, j] * li
            for j in range(ndx):
                gx[j] += Cy[t, i, j] * li
        if t + 1 < N:
            for j in range(ndx):
                gx[j] += lx[t + 1, j]
            for i in range(nc):
                li = lams[t + 1, i]
                for j in range(ndx):
                    gx[j] += Cx[t + 1, i, j] * li
        else:
            for j in range(ndx):
                gx[j] += hx[j]
            for i in range(CT.shape[0]):
                li = lamT[i]
                for j in range(ndx):
                    gx[j] += CT[i, j] * li
        for j in range(nu):
            worst = _inf_update(worst, gu[j])
        for j in range(ndx):
            worst = _inf_update(worst, gx[j])
    return worst


@njit(cache=True, fastmath=False, inline="always")
def _inf_update(worst, s):
    """max(worst, |s|), NaN-absorbing: once a NaN is seen the norm stays NaN."""
    a = abs(s)
    if worst != worst or a != a:  # NaN
        return np.nan
    return a if a > worst else worst


@njit(cache=True, fastmath=False)
def primal_inf(c, cT, dx0):
    """‖(c, c_N, x̄₀ ⊖ x₀)‖∞: the primal residual of eq. (21)."""
    worst = 0.0
    for t in range(c.shape[0]):
        for i in range(c.shape[1]):
            worst = _inf_update(worst, c[t, i])
    for i in range(cT.shape[0]):
        worst = _inf_update(worst, cT[i])
    for i in range(dx0.shape[0]):
        worst = _inf_update(worst, dx0[i])
    return worst


@njit(cache=True, fastmath=False)
def prox_inf(c, cT, lams, lam_k, lamT, lamT_k, mu):
    """‖c − (λ − λᵏ)/μ‖∞: the proximal residual of the BCL inner problem (eq. 19)."""
    worst = 0.0
    for t in range(c.shape[0]):
        for i in range(c.shape[1]):
            worst = _inf_update(worst, c[t, i] - (lams[t, i] - lam_k[t, i]) / mu)
    for i in range(cT.shape[0]):
        worst = _inf_update(worst, cT[i] - (lamT[i] - lamT_k[i]) / mu)
    return worst


@njit(cache=True, fastmath=False)
def merit_value(costs, h, c, cT, lam_k, lamT_k, mu, pdal, lams, lamT, dlams, dlamT, alpha):
    """Eq. (23): ``f + λᵏᵀc + μ/2‖c‖²``; with ``pdal`` the primal–dual term
    ``1/(2μ)‖μc − (λ − λᵏ)‖²`` at ``λ = lams + alpha·dlams`` (``alpha = 0``: at ``lams``)."""
    f = h
    for t in range(costs.shape[0]):
        f += costs[t]
    lin, sq, dual = 0.0, 0.0, 0.0
    for t in range(c.shape[0]):
        for i in range(c.shape[1]):
            ci = c[t, i]
            lin += lam_k[t, i] * ci
            sq += ci * ci
            if pdal:
                lt = lams[t, i] + alpha * dlams[t, i] if alpha != 0.0 else lams[t, i]
                r = mu * ci - (lt - lam_k[t, i])
                dual += r * r
    for i in range(cT.shape[0]):
        ci = cT[i]
        lin += lamT_k[i] * ci
        sq += ci * ci
        if pdal:
            lt = lamT[i] + alpha * dlamT[i] if alpha != 0.0 else lamT[i]
            r = mu * ci - (lt - lamT_k[i])
            dual += r * r
    val = f + lin + 0.5 * mu * sq
    if pdal:
        val += 0.5 / mu * dual
    return val


@njit(cache=True, fastmath=False)
def merit_slope_kernel(lx, lu, Cx, Cu, Cy, hx, CT, c, cT, lam_k, lamT_k, mu, dxs, dus, pdal, lams, lamT, dlams,
                       dlamT):
    """Directional derivative of `merit_value` along (δx, δu[, δλ]) at α = 0.

    ``∇f·δ + πᵀ(C_x δx_t + C_u δu_t + C_y δx_{t+1})`` with ``π = λᵏ + μc`` (PDAL:
    ``+ r``, ``r = μc − (λ − λᵏ)``, and the dual part ``−rᵀδλ/μ``)."""
    N, nc, ndx = Cx.shape
    nu = Cu.shape[2]
    s, dual = 0.0, 0.0
    steps = np.empty(nc)  # the rows of C_x δx_t + C_u δu_t + C_y δx_{t+1}
    for t in range(N):
        for j in range(ndx):
            s += lx[t, j] * dxs[t, j]
        for j in range(nu):
            s += lu[t, j] * dus[t, j]
        _row_steps(Cx, Cu, Cy, t, dxs, dus, steps)
        for i in range(nc):
            pi = lam_k[t, i] + mu * c[t, i]
            if pdal:
                r = mu * c[t, i] - (lams[t, i] - lam_k[t, i])
                pi += r
                dual += r * dlams[t, i]
            if pi == 0.0:
                continue
            s += pi * steps[i]
    for j in range(ndx):
        g = hx[j]
        for i in range(CT.shape[0]):
            piT = lamT_k[i] + mu * cT[i]
            if pdal:
                piT += mu * cT[i] - (lamT[i] - lamT_k[i])
            g += CT[i, j] * piT
        s += g * dxs[N, j]
    if pdal:
        for i in range(cT.shape[0]):
            dual += (mu * cT[i] - (lamT[i] - lamT_k[i])) * dlamT[i]
    return s - dual / mu


# ---- the filter line search's and restoration's measures (solvers/filter_line_search.py,
# solvers/feasibility_restoration.py). Sequential sums in a fixed order: the Python loop and the compiled
# one (solvers/iddp_filter_loop.py) call these same kernels, so their decisions agree bit for bit, and they
# do not depend on the BLAS kernels of the CPU (``np.vdot`` and pairwise ``np.sum`` do).

@njit(cache=True, fastmath=False)
def sum_of_squares(x):
    """Σ xᵢ² of a vector, in index order."""
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * x[i]
    return s


@njit(cache=True, fastmath=False)
def squared_infeasibility(c, cT, dx0):
    """‖c‖² + ‖c_N‖² + ‖x̄₀ ⊖ x₀‖² over the stage rows, the terminal rows and the initial-state residual."""
    s = 0.0
    for t in range(c.shape[0]):
        for i in range(c.shape[1]):
            s += c[t, i] * c[t, i]
    return s + sum_of_squares(cT) + sum_of_squares(dx0)


@njit(cache=True, fastmath=False)
def l1_infeasibility(c, cT, dx0):
    """‖c‖₁ + ‖c_N‖₁ + ‖x̄₀ ⊖ x₀‖₁."""
    s = 0.0
    for t in range(c.shape[0]):
        for i in range(c.shape[1]):
            s += abs(c[t, i])
    sT = 0.0
    for i in range(cT.shape[0]):
        sT += abs(cT[i])
    s0 = 0.0
    for i in range(dx0.shape[0]):
        s0 += abs(dx0[i])
    return s + sT + s0


@njit(cache=True, fastmath=False)
def infeasibility(c, cT, dx0, l2):
    """The filter's θ: ‖·‖₂ (``l2``) or ‖·‖₁ of (c, c_N, x̄₀ ⊖ x₀)."""
    if l2:
        return np.sqrt(squared_infeasibility(c, cT, dx0))
    return l1_infeasibility(c, cT, dx0)


@njit(cache=True, fastmath=False)
def total_cost(costs, h):
    """φ = Σ_t ℓ_t + h, the stage costs in order, then the terminal cost."""
    s = 0.0
    for t in range(costs.shape[0]):
        s += costs[t]
    return s + h


@njit(cache=True, fastmath=False)
def cost_slope(lx, lu, hx, dxs, dus):
    """∇φᵀd = Σ_t (ℓ_xᵀδx_t + ℓ_uᵀδu_t) + h_xᵀδx_N: the objective's directional derivative (the filter's)."""
    N, ndx = lx.shape
    s = 0.0
    for t in range(N):
        for j in range(ndx):
            s += lx[t, j] * dxs[t, j]
        for j in range(lu.shape[1]):
            s += lu[t, j] * dus[t, j]
    sT = 0.0
    for j in range(ndx):
        sT += hx[j] * dxs[N, j]
    return s + sT


@njit(cache=True, fastmath=False)
def largest_multiplier(lams, lamT):
    """‖(λ, λ_N)‖∞, NaN when a multiplier is NaN (``max`` of an empty set: 0)."""
    return primal_inf(lams, lamT, np.zeros(0))
