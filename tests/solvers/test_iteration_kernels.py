"""Per-iteration sums (`iddp_kernels.linear_rollout_kernel`, the rollout from gain matrices; `merit_slope_kernel`,
`lagrangian_gradient_inf`, the compiled loop's) against one-entry-at-a-time references written here in Python floats
(IEEE doubles, no fused multiply-add).

The kernels run four rows per pass (rollout, slope) or accumulate a stage's gradient one constraint row at a time
(gradient) for speed; every entry is still its own sum of the same terms in the same order, so kernel and reference
agree bit for bit, signs of zeros included. Sizes that are not multiples of four exercise the remainder rows."""
import numpy as np
import pytest

from solvers import iddp_kernels as kernels


def _same(a, b) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


def _sparse(rng, *shape, density=0.3):
    """Normal entries with structural zeros (the implicit dynamics' Jacobians are 15-20 % nonzero), one of them -0."""
    A = rng.normal(size=shape) * (rng.random(shape) < density)
    A.flat[0] = -0.0
    return A


def _data(seed: int, N: int, nc: int, ndx: int, nu: int, nT: int):
    rng = np.random.default_rng(seed)
    return dict(lx=rng.normal(size=(N, ndx)), lu=rng.normal(size=(N, nu)), Cx=_sparse(rng, N, nc, ndx),
                Cu=_sparse(rng, N, nc, nu), Cy=_sparse(rng, N, nc, ndx), hx=rng.normal(size=ndx),
                CT=_sparse(rng, nT, ndx), c=rng.normal(size=(N, nc)), cT=rng.normal(size=nT),
                lams=rng.normal(size=(N, nc)), lamT=rng.normal(size=nT), lam_k=rng.normal(size=(N, nc)),
                lamT_k=rng.normal(size=nT), dxs=rng.normal(size=(N + 1, ndx)), dus=rng.normal(size=(N, nu)),
                dlams=rng.normal(size=(N, nc)), dlamT=rng.normal(size=nT))


SIZES = [(3, 7, 5, 2, 3), (4, 42, 40, 8, 6), (2, 18, 12, 6, 12), (2, 1, 3, 1, 1)]  # N, nc, ndx, nu, nT


@pytest.mark.parametrize("N,nc,ndx,nu,nT", SIZES)
def test_linear_rollout_is_the_entrywise_recursion_bit_for_bit(N, nc, ndx, nu, nT):
    rng = np.random.default_rng(N * nc)
    k, K = rng.normal(size=(N, nu)), _sparse(rng, N, nu, ndx, density=0.8)
    a, A = rng.normal(size=(N, ndx)), _sparse(rng, N, ndx, ndx, density=0.8)
    xi, Xi = rng.normal(size=(N, nc)), _sparse(rng, N, nc, ndx, density=0.8)
    xiT, XiT, dx0 = rng.normal(size=nT), rng.normal(size=(nT, ndx)), rng.normal(size=ndx)
    out = [np.empty((N + 1, ndx)), np.empty((N, nu)), np.empty((N, nc)), np.empty(nT)]
    kernels.linear_rollout_kernel(k, K, a, A, xi, Xi, xiT, XiT, dx0, *out)

    def affine(b, G, x):  # b + G x, one row at a time, q ascending
        rows = []
        for r in range(len(b)):
            s = float(b[r])
            for q in range(len(x)):
                s += float(G[r, q]) * x[q]
            rows.append(s)
        return rows

    dxs, dus, dlams = [list(map(float, dx0))], [], []
    for t in range(N):
        dus.append(affine(k[t], K[t], dxs[t]))
        dlams.append(affine(xi[t], Xi[t], dxs[t]))
        dxs.append(affine(a[t], A[t], dxs[t]))
    dlamT = affine(xiT, XiT, dxs[N])
    for got, want in zip(out, (dxs, dus, dlams, dlamT)):
        assert _same(got, np.array(want))


def _row_step(d, t, i):
    """Row i of C_x δx_t + C_u δu_t + C_y δx_{t+1}: Σ_j (C_x δx + C_y δx'), then Σ_j C_u δu, j ascending."""
    s = 0.0
    for j in range(d["Cx"].shape[2]):
        s += float(d["Cx"][t, i, j]) * float(d["dxs"][t, j]) + float(d["Cy"][t, i, j]) * float(d["dxs"][t + 1, j])
    for j in range(d["Cu"].shape[2]):
        s += float(d["Cu"][t, i, j]) * float(d["dus"][t, j])
    return s


def _reference_slope(d, mu: float, pdal: bool) -> float:
    """`merit_slope_kernel`'s sum, term by term in its order (rows with π = 0 skipped)."""
    N, nc, ndx = d["Cx"].shape
    s, dual = 0.0, 0.0
    for t in range(N):
        for j in range(ndx):
            s += float(d["lx"][t, j]) * float(d["dxs"][t, j])
        for j in range(d["Cu"].shape[2]):
            s += float(d["lu"][t, j]) * float(d["dus"][t, j])
        for i in range(nc):
            ci, lk = float(d["c"][t, i]), float(d["lam_k"][t, i])
            pi = lk + mu * ci
            if pdal:
                r = mu * ci - (float(d["lams"][t, i]) - lk)
                pi += r
                dual += r * float(d["dlams"][t, i])
            if pi != 0.0:
                s += pi * _row_step(d, t, i)
    for j in range(ndx):
        g = float(d["hx"][j])
        for i in range(d["CT"].shape[0]):
            cTi, lkT = float(d["cT"][i]), float(d["lamT_k"][i])
            piT = lkT + mu * cTi
            if pdal:
                piT += mu * cTi - (float(d["lamT"][i]) - lkT)
            g += float(d["CT"][i, j]) * piT
        s += g * float(d["dxs"][N, j])
    if pdal:
        for i in range(d["cT"].shape[0]):
            dual += (mu * float(d["cT"][i]) - (float(d["lamT"][i]) - float(d["lamT_k"][i]))) * float(d["dlamT"][i])
    return s - dual / mu


@pytest.mark.parametrize("N,nc,ndx,nu,nT", SIZES)
@pytest.mark.parametrize("pdal", [True, False])
def test_merit_slope_is_the_termwise_sum_bit_for_bit(N, nc, ndx, nu, nT, pdal):
    d = _data(nc + ndx, N, nc, ndx, nu, nT)
    mu = 0.37
    d["lam_k"][0, 0], d["c"][0, 0] = 0.0, 0.0  # π = 0 on that row without PDAL: skipped
    got = kernels.merit_slope_kernel(d["lx"], d["lu"], d["Cx"], d["Cu"], d["Cy"], d["hx"], d["CT"], d["c"], d["cT"],
                                     d["lam_k"], d["lamT_k"], mu, d["dxs"], d["dus"], pdal, d["lams"], d["lamT"],
                                     d["dlams"], d["dlamT"])
    assert _same(got, _reference_slope(d, mu, pdal))


def _reference_gradient_inf(d) -> float:
    """‖∇L‖∞ entry by entry: ℓ_u + Σᵢ C_uλ; (0 + Σᵢ C_y(t)λ_t) + ℓ_x(t+1) + Σᵢ C_x(t+1)λ_{t+1} (h_x + C_Nᵀλ_N last)."""
    N, nc, ndx = d["Cx"].shape
    entries = []
    for t in range(N):
        for j in range(d["Cu"].shape[2]):
            s = float(d["lu"][t, j])
            for i in range(nc):
                s += float(d["Cu"][t, i, j]) * float(d["lams"][t, i])
            entries.append(s)
        for j in range(ndx):
            s = 0.0
            for i in range(nc):
                s += float(d["Cy"][t, i, j]) * float(d["lams"][t, i])
            if t + 1 < N:
                s += float(d["lx"][t + 1, j])
                for i in range(nc):
                    s += float(d["Cx"][t + 1, i, j]) * float(d["lams"][t + 1, i])
            else:
                s += float(d["hx"][j])
                for i in range(d["CT"].shape[0]):
                    s += float(d["CT"][i, j]) * float(d["lamT"][i])
            entries.append(s)
    return float("nan") if any(e != e for e in entries) else max(abs(e) for e in entries)


@pytest.mark.parametrize("N,nc,ndx,nu,nT", SIZES)
def test_lagrangian_gradient_norm_is_the_entrywise_sums(N, nc, ndx, nu, nT):
    d = _data(3 * nc + nu, N, nc, ndx, nu, nT)
    args = lambda: (d["lx"], d["lu"], d["Cx"], d["Cu"], d["Cy"], d["hx"], d["CT"], d["lams"], d["lamT"])  # noqa: E731
    assert _same(kernels.lagrangian_gradient_inf(*args()), _reference_gradient_inf(d))
    # a non-finite multiplier on a row whose Jacobian entries are zero still makes the norm NaN (0 · inf)
    d["Cu"][N - 1, nc - 1, :] = 0.0
    d["lams"][N - 1, nc - 1] = np.inf
    assert np.isnan(_reference_gradient_inf(d)) and np.isnan(kernels.lagrangian_gradient_inf(*args()))
