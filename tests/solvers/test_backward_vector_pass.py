"""`iddp_kernels.backward_vector_pass`, the backward pass of a second-order correction (new constraint values c,
everything else the step's), against the full pass `backward_pass_kernel` run with those values.

The vector pass reuses the step's stage factors and M_wx and computes k, a, ξ and ξ_N by the same operations in the
same order as the full pass, so the two are equal bit for bit (signs of zeros included); the full pass's K, A, Ξ and
Ξ_N do not depend on c, which the test checks too."""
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
    nw = nu + ndx
    Ls, Mwxs = np.empty((N, nw, nw)), np.empty((N, nw, ndx))
    step = _gains(N, ndx, nu, nc, nT)
    args = [d[k] for k in ("H", "lx", "lu", "c", "Cx", "Cu", "Cy", "hx", "hxx", "cT", "CT", "lams", "lam_k", "lamT",
                           "lamT_k")]
    rho = 1e-3
    assert kernels.backward_pass_factors(*args, mu, rho, *step, Ls, Mwxs)
    # a correction: c + c(x + d), with an entry of c exactly zero
    c2, cT2 = d["c"] + rng.normal(size=d["c"].shape), d["cT"] + rng.normal(size=nT)
    c2[2, 3] = 0.0
    k2, a2, xi2, xiT2 = np.empty((N, nu)), np.empty((N, ndx)), np.empty((N, nc)), np.empty(nT)
    kernels.backward_vector_pass(d["lx"], d["lu"], c2, d["Cx"], d["Cu"], d["Cy"], d["hx"], cT2, d["CT"], d["lams"],
                                 d["lam_k"], d["lamT"], d["lamT_k"], mu, Ls, Mwxs, k2, a2, xi2, xiT2)
    args[3], args[9] = c2, cT2
    full = _gains(N, ndx, nu, nc, nT)
    assert kernels.backward_pass_kernel(*args, mu, rho, *full)
    k, K, a, A, xi, Xi, xiT, XiT = full
    for name, got, want in (("k", k2, k), ("a", a2, a), ("xi", xi2, xi), ("xiT", xiT2, xiT)):
        assert _same(got, want), name
    for name, got, want in (("K", step[1], K), ("A", step[3], A), ("Xi", step[5], Xi), ("XiT", step[7], XiT)):
        assert _same(got, want), name
    assert not _same(k2, step[0])  # the correction's c changed the gains: the comparison above is not vacuous
