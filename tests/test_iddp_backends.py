"""The compiled backward pass must not change IDDP's iterates."""
import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from problems import acrobot, ur5_waypoints
from problems.lq import lq_ocp, random_lq
from problems.spec import initial_guess, transcribe
from solvers import iddp


def test_kernel_matches_reference_on_one_backward_pass():
    data = random_lq(seed=3, nx=5, nu=3, N=8, ng=2, nT=3)
    ocp = lq_ocp(data)
    rng = np.random.default_rng(0)
    xs, us = rng.standard_normal((ocp.N + 1, 5)), rng.standard_normal((ocp.N, 3))
    lams, lamT = rng.standard_normal((ocp.N, ocp.nc)), rng.standard_normal(ocp.nT)
    lam_k, lamT_k = lams + rng.standard_normal(lams.shape), lamT + 1.0
    d = ocp.derivatives(xs, us, lams, lamT)
    ref = iddp.backward_pass(d, lams, lam_k, lamT, lamT_k, 7.0, 1e-3)
    fast = iddp.backward_pass_compiled(d, lams, lam_k, lamT, lamT_k, 7.0, 1e-3)
    for name in ("k", "K", "a", "A", "xi", "Xi", "xiT", "XiT"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=1e-12, atol=1e-12, err_msg=name)
    dx0 = rng.standard_normal(5)
    for r, f in zip(iddp.linear_rollout(ref, dx0), iddp.linear_rollout_compiled(fast, dx0)):
        np.testing.assert_allclose(f, r, rtol=1e-12, atol=1e-12)


def test_residual_kernels_match_numpy():
    data = random_lq(seed=2, nx=4, nu=2, N=6, ng=2, nT=2, path_stages=(2, 4))
    ocp = lq_ocp(data)
    rng = np.random.default_rng(1)
    xs, us = rng.standard_normal((ocp.N + 1, 4)), rng.standard_normal((ocp.N, 2))
    lams, lamT = rng.standard_normal((ocp.N, ocp.nc)), rng.standard_normal(ocp.nT)
    d = ocp.derivatives(xs, us, lams, lamT)
    gx, gu = iddp.lagrangian_gradient(d, lams, lamT)
    assert iddp.lagrangian_gradient_inf(d.lx, d.lu, d.Cx, d.Cu, d.Cy, d.hx, d.CT, lams, lamT) == pytest.approx(
        max(np.abs(gx).max(), np.abs(gu).max()), rel=1e-14)
    dxs, dus = rng.standard_normal(xs.shape), rng.standard_normal(us.shape)
    ref = np.sum(lams * (np.einsum("tcx,tx->tc", d.Cx, dxs[:-1]) + np.einsum("tcu,tu->tc", d.Cu, dus)
                         + np.einsum("tcx,tx->tc", d.Cy, dxs[1:])))
    assert iddp.constraint_directional(d.Cx, d.Cu, d.Cy, lams, dxs, dus) == pytest.approx(ref, rel=1e-13)


def test_inertia_failure_is_reported_by_both():
    data = random_lq(seed=1)
    ocp = lq_ocp(data)
    xs, us = np.zeros((ocp.N + 1, 4)), np.zeros((ocp.N, 2))
    d = ocp.derivatives(xs, us, np.zeros((ocp.N, ocp.nc)), np.zeros(ocp.nT))
    d.H[4] = -100.0 * np.eye(d.H.shape[1])  # make one stage strongly indefinite
    z = (np.zeros((ocp.N, ocp.nc)), np.zeros((ocp.N, ocp.nc)), np.zeros(ocp.nT), np.zeros(ocp.nT), 10.0, 1e-8)
    assert iddp.backward_pass(d, *z) is None
    assert iddp.backward_pass_compiled(d, *z) is None


@pytest.mark.parametrize("problem,dt,atol,iters", [("ur5", 0.1, 1e-10, 15), ("ur5", 0.05, 1e-10, 15),
                                                   ("acrobot", 0.1, 1e-5, 5)])
def test_optimized_solver_produces_the_same_iterates(problem, dt, atol, iters):
    """UR5: identical to 1e-10. Acrobot: the hanging start makes the first stage systems
    ill-conditioned (cond(Q_ww + ρI) ≈ 1e7, |δx| ≈ 300): the two summation orders then
    differ by ~1e-6 in the states after 5 iterations, which is the conditioning, not a different iterate."""
    spec = ur5_waypoints.build(seed=0) if problem == "ur5" else acrobot.build()
    ocp = transcribe(spec, SemiImplicitEuler(), dt)
    xs, us = initial_guess(spec, ocp)
    runs = {}
    for backend in ("numpy", "numba"):
        res = iddp.solve(ocp, xs, us, {"backend": backend, "max_iter": iters})
        runs[backend] = res
    a, b = runs["numpy"], runs["numba"]
    assert a.iterations == b.iterations
    np.testing.assert_allclose(b.xs, a.xs, atol=atol)
    np.testing.assert_allclose(b.us, a.us, atol=atol)
    np.testing.assert_allclose([e["alpha"] for e in b.trace[:-1]], [e["alpha"] for e in a.trace[:-1]])
