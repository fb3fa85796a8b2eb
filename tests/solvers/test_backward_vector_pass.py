"""`iddp_kernels.backward_vector_pass`, the backward pass of a second-order correction (new constraint values c,
everything else the step's), against the full pass `backward_pass_factors` run with those values; and
`factor_rollout_kernel`, the rollout from the stage factors, against the rollout from the gain matrices.

The vector pass reuses the step's stage factors L and Y_x = L⁻¹ M_wx and computes y₀ = L⁻¹ m_w and ξ_N by the same
operations in the same order as the full pass, so the two are equal bit for bit (signs of zeros included); the full
pass's L, Y_x and Ξ_N do not depend on c, which the test checks too."""
import numpy as np
import pytest

from solvers import iddp_kernels as kernels


def _stage_data(rng, N, ndx, nu, nc, nT):
    """A random OCP linearization with the zero patterns the kernels branch on: constraint rows with no (u, y)
    part or no x part, zero columns, and positive definite cost Hessians."""
    nz = 2 * ndx + nu
    G = rng.normal(size=(N, nz, nz))
    H = G @ G.transpose(0, 2, 1) / nz + np.eye(nz)
    H[:, :ndx, ndx + nu:] = H[:, ndx + nu:, :ndx] = 0.0  # no x–y coupling in the cost, as in a stage cost
    Cx, Cu, Cy = (rng.normal(size=(N, nc, m)) * (rng.random((N, nc, m)) < 0.4) for m in (ndx, nu, ndx))
    Cu[:, 0] = Cy[:, 0] = 0.0  # a row with an x part only
    Cx[:, 1] = 0.0  # a row with no x part
    Cx[:, :, 0] = 0.0  # an x direction no row sees
    gT = rng.normal(size=(ndx, ndx))
    d = dict(H=H, lx=rng.normal(size=(N, ndx)), lu=rng.normal(size=(N, nu)), c=rng.normal(size=(N, nc)),
             Cx=Cx, Cu=Cu, Cy=Cy, hx=rng.normal(size=ndx), hxx=gT @ gT.T / ndx + np.eye(ndx),
             cT=rng.normal(size=nT), CT=rng.normal(size=(nT, ndx)), lams=rng.normal(size=(N, nc)),
             lam_k=rng.normal(size=(N, nc)), lamT=rng.normal(size=nT), lamT_k=rng.normal(size=nT))
    return d


def _gains(N, ndx, nu, nc, nT):
    e = np.empty
    return [e((N, nu)), e((N, nu, ndx)), e((N, ndx)), e((N, ndx, ndx)), e((N, nc)), e((N, nc, ndx)), e(nT),
            e((nT, ndx))]


def _same(a, b):
    return np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("mu", [10.0, 1e8])
def test_vector_pass_gives_the_full_pass_values(seed, mu):
    rng = np.random.default_rng(seed)
    N, ndx, nu, nc, nT = 7, 6, 3, 8, 4
    d = _stage_data(rng, N, ndx, nu, nc, nT)
    args = [d[k] for k in ("H", "lx", "lu", "c", "Cx", "Cu", "Cy", "hx", "hxx", "cT", "CT", "lams", "lam_k", "lamT",
                           "lamT_k")]
    rho = 1e-3
    Ls, Ys = kernels.factor_buffers(N, nu, ndx)
    xiT, XiT = np.empty(nT), np.empty((nT, ndx))
    assert kernels.backward_pass_factors(*args, mu, rho, xiT, XiT, Ls, Ys)
    # a correction: c + c(x + d), with an entry of c exactly zero
    c2, cT2 = d["c"] + rng.normal(size=d["c"].shape), d["cT"] + rng.normal(size=nT)
    c2[2, 3] = 0.0
    y0s, xiT2 = np.empty((N, nu + ndx, 1)), np.empty(nT)
    kernels.backward_vector_pass(d["lx"], d["lu"], c2, d["Cx"], d["Cu"], d["Cy"], d["hx"], cT2, d["CT"], d["lams"],
                                 d["lam_k"], d["lamT"], d["lamT_k"], mu, Ls, Ys, y0s, xiT2)
    args[3], args[9] = c2, cT2
    Ls2, Ys2 = kernels.factor_buffers(N, nu, ndx)
    xiT3, XiT3 = np.empty(nT), np.empty((nT, ndx))
    assert kernels.backward_pass_factors(*args, mu, rho, xiT3, XiT3, Ls2, Ys2)
    assert _same(y0s[:, :, 0], Ys2[:, :, 0]) and _same(xiT2, xiT3)
    low = np.tril(np.ones((nu + ndx, nu + ndx), bool))
    assert _same(Ls2[:, low], Ls[:, low]) and _same(Ys2[:, :, 1:], Ys[:, :, 1:]) and _same(XiT3, XiT)
    assert not _same(y0s[:, :, 0], Ys[:, :, 0])  # the correction's c changed y₀: the comparison above is not vacuous


@pytest.mark.parametrize("seed", range(4))
def test_factor_rollout_is_the_gain_rollout(seed):
    """δu_t = k + K δx_t, δx_{t+1} = a + A δx_t, δλ_t = ξ + Ξ δx_t from the gains of `gains_from_factors`, and
    −L⁻ᵀ(y₀ + Y_x δx_t), μ(ĉ + C δ) from the factors: the same numbers in another order, so they agree to the
    round-off of the stage solves, a few ε·κ(M_t) per stage, compounded over the N stages."""
    rng = np.random.default_rng(seed)
    N, ndx, nu, nc, nT = 7, 6, 3, 8, 4
    d = _stage_data(rng, N, ndx, nu, nc, nT)
    args = [d[k] for k in ("H", "lx", "lu", "c", "Cx", "Cu", "Cy", "hx", "hxx", "cT", "CT", "lams", "lam_k", "lamT",
                           "lamT_k")]
    mu, rho = 10.0, 1e-3
    Ls, Ys = kernels.factor_buffers(N, nu, ndx)
    xiT, XiT = np.empty(nT), np.empty((nT, ndx))
    assert kernels.backward_pass_factors(*args, mu, rho, xiT, XiT, Ls, Ys)
    g = _gains(N, ndx, nu, nc, nT)
    kernels.gains_from_factors(d["c"], d["Cx"], d["Cu"], d["Cy"], d["lams"], d["lam_k"], mu, Ls, Ys, *g[:6])
    g[6], g[7] = xiT, XiT
    K = np.empty((N, nu, ndx))
    kernels.feedback_gains(Ls, Ys, K)
    assert _same(K, g[1])  # the reported K is the gains' K
    dx0 = rng.normal(size=ndx)
    out = [np.empty((N + 1, ndx)), np.empty((N, nu)), np.empty((N, nc)), np.empty(nT)]
    ref = [np.empty_like(o) for o in out]
    kernels.linear_rollout_kernel(*g, dx0, *ref)
    kernels.factor_rollout_kernel(Ls, Ys, Ys, d["c"], d["lams"], d["lam_k"], mu, d["Cx"], d["Cu"], d["Cy"], xiT, XiT,
                                  dx0, *out)
    low = np.tril(np.ones((nu + ndx, nu + ndx), bool))
    kappa = max(np.linalg.cond(np.where(low, L, 0.0)) ** 2 for L in Ls)
    for name, got, want in zip(("dxs", "dus", "dlams", "dlamT"), out, ref):
        tol = 10 * N * (nu + ndx) * kappa * np.finfo(float).eps * np.abs(want).max()
        assert tol < 1e-6 * np.abs(want).max()  # the bound is not void
        np.testing.assert_allclose(got, want, rtol=0, atol=tol, err_msg=name)
