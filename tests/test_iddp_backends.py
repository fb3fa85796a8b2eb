"""The compiled backward pass must not change IDDP's iterates."""
import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from problems import acrobot, ur5_waypoints
from problems.lq import lq_ocp, random_lq
from problems.spec import initial_guess, transcribe
from solvers import iddp
from solvers import iddp_kernels as kernels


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
    assert kernels.lagrangian_gradient_inf(d.lx, d.lu, d.Cx, d.Cu, d.Cy, d.hx, d.CT, lams, lamT) == pytest.approx(
        max(np.abs(gx).max(), np.abs(gu).max()), rel=1e-14)
    dxs, dus = rng.standard_normal(xs.shape), rng.standard_normal(us.shape)
    ref = np.sum(lams * (np.einsum("tcx,tx->tc", d.Cx, dxs[:-1]) + np.einsum("tcu,tu->tc", d.Cu, dus)
                         + np.einsum("tcx,tx->tc", d.Cy, dxs[1:])))
    assert kernels.constraint_directional(d.Cx, d.Cu, d.Cy, lams, dxs, dus) == pytest.approx(ref, rel=1e-13)


def test_inertia_failure_is_reported_by_both():
    data = random_lq(seed=1)
    ocp = lq_ocp(data)
    xs, us = np.zeros((ocp.N + 1, 4)), np.zeros((ocp.N, 2))
    d = ocp.derivatives(xs, us, np.zeros((ocp.N, ocp.nc)), np.zeros(ocp.nT))
    d.H[4] = -100.0 * np.eye(d.H.shape[1])  # make one stage strongly indefinite
    z = (np.zeros((ocp.N, ocp.nc)), np.zeros((ocp.N, ocp.nc)), np.zeros(ocp.nT), np.zeros(ocp.nT), 10.0, 1e-8)
    assert iddp.backward_pass(d, *z) is None
    assert iddp.backward_pass_compiled(d, *z) is None


@pytest.fixture(scope="module")
def acrobot_near_solution():
    """The acrobot (Euler, dt = 0.05) solved, then perturbed by 1e-2: a start whose
    stage systems are well conditioned, unlike the hanging start."""
    spec = acrobot.build()
    ocp = transcribe(spec, SemiImplicitEuler(), 0.05)
    sol = iddp.solve(ocp, *initial_guess(spec, ocp), {"max_iter": 500})
    assert sol.status == "converged"
    rng = np.random.default_rng(0)
    xs = sol.xs + 1e-2 * rng.standard_normal(sol.xs.shape)
    xs[0] = sol.xs[0]
    return ocp, xs, sol.us + 1e-2 * rng.standard_normal(sol.us.shape)


@pytest.mark.parametrize("problem,dt,atol,iters", [("ur5", 0.1, 1e-10, 15), ("ur5", 0.05, 1e-10, 15),
                                                   ("acrobot_near_solution", 0.05, 1e-10, 15),
                                                   ("acrobot", 0.1, 1e-5, 5)])
def test_optimized_solver_produces_the_same_iterates(problem, dt, atol, iters, request):
    """The compiled path (numba kernels, fused evaluations) against the NumPy reference.

    UR5 and the acrobot near its solution: identical to 1e-10 over 15 iterations. The
    acrobot's hanging start makes the first stage systems ill-conditioned
    (cond(Q_ww + μC_wᵀC_w + ρI) ≈ 3e11, |δx| ≈ 300): rounding alone then moves the
    iterates by ~1e-6, for either path (`test_backward_pass_accuracy_at_ill_conditioned_start`)."""
    if problem == "acrobot_near_solution":
        ocp, xs, us = request.getfixturevalue("acrobot_near_solution")
    else:
        spec = ur5_waypoints.build(seed=0) if problem == "ur5" else acrobot.build()
        ocp = transcribe(spec, SemiImplicitEuler(), dt)
        xs, us = initial_guess(spec, ocp)
    runs = {}
    for backend in ("numpy", "numba"):
        res = iddp.solve(ocp, xs, us, {"backend": backend, "max_iter": iters})
        runs[backend] = res
    a, b = runs["numpy"], runs["numba"]
    assert a.iterations == b.iterations == iters
    np.testing.assert_allclose(b.xs, a.xs, atol=atol)
    np.testing.assert_allclose(b.us, a.us, atol=atol)
    np.testing.assert_allclose([e["alpha"] for e in b.trace[:-1]], [e["alpha"] for e in a.trace[:-1]])


def _solve_extended(A, B):
    """Gaussian elimination with partial pivoting in np.longdouble (the accuracy reference)."""
    A, B = A.copy(), B.copy()
    n = A.shape[0]
    for i in range(n):
        p = i + int(np.argmax(np.abs(A[i:, i])))
        A[[i, p]], B[[i, p]] = A[[p, i]], B[[p, i]]
        for j in range(i + 1, n):
            f = A[j, i] / A[i, i]
            A[j, i:] -= f * A[i, i:]
            B[j] -= f * B[i]
    X = np.zeros_like(B)
    for i in range(n - 1, -1, -1):
        X[i] = (B[i] - A[i, i + 1:] @ X[i + 1:]) / A[i, i]
    return X


@pytest.mark.skipif(np.finfo(np.longdouble).eps > 1e-18, reason="needs an extended-precision long double")
def test_backward_pass_accuracy_at_ill_conditioned_start():
    """At the acrobot's hanging start the first IDDP step, recomputed in extended precision,
    is matched by the compiled path at least as well as by the NumPy/LAPACK path (within 3×)."""
    spec = acrobot.build()
    ocp = transcribe(spec, SemiImplicitEuler(), 0.1)
    xs, us = initial_guess(spec, ocp)
    N, ndx, nu = ocp.N, ocp.space.ndx, ocp.nu
    lams, lamT = np.zeros((N, ocp.nc)), np.zeros(ocp.nT)
    mu, rho = 10.0, 1e-8
    d = ocp.derivatives(xs, us, lams, lamT)
    g = lambda a: np.asarray(a, np.longdouble)  # noqa: E731
    # the recursion of `iddp.backward_pass` at λ = λᵏ = 0, in long double
    Vx, Vxx = g(d.hx) + mu * g(d.CT).T @ g(d.cT), g(d.hxx) + mu * g(d.CT).T @ g(d.CT)
    gains, conds = [None] * N, []
    for t in range(N - 1, -1, -1):
        H, Cx, c = g(d.H[t]), g(d.Cx[t]), g(d.c[t])
        Cw = g(np.concatenate([d.Cu[t], d.Cy[t]], axis=1))
        Qww = H[ndx:, ndx:].copy()
        Qww[nu:, nu:] += Vxx
        Mww = Qww + mu * Cw.T @ Cw + rho * np.eye(nu + ndx, dtype=np.longdouble)
        Mwx = H[ndx:, :ndx] + mu * Cw.T @ Cx
        mw = np.concatenate([g(d.lu[t]), Vx]) + mu * Cw.T @ c
        conds.append(np.linalg.cond(Mww.astype(float)))
        sol = -_solve_extended(Mww, np.concatenate([mw[:, None], Mwx], axis=1))
        gains[t] = sol
        Vx = g(d.lx[t]) + mu * Cx.T @ c + Mwx.T @ sol[:, 0]
        Vxx = H[:ndx, :ndx] + mu * Cx.T @ Cx + Mwx.T @ sol[:, 1:]
        Vxx = 0.5 * (Vxx + Vxx.T)
    dx, ref = np.zeros(ndx, np.longdouble), []
    for t in range(N):
        dx = gains[t][nu:, 0] + gains[t][nu:, 1:] @ dx
        ref.append(dx.astype(float))
    ref = np.array(ref)
    assert max(conds) > 1e10  # the premise: this start is ill-conditioned
    dx0 = np.zeros(ndx)
    err = {}
    for name, bp, roll in (("numpy", iddp.backward_pass, iddp.linear_rollout),
                           ("numba", iddp.backward_pass_compiled, iddp.linear_rollout_compiled)):
        step = roll(bp(d, lams, lams, lamT, lamT, mu, rho), dx0)[0][1:]
        err[name] = np.abs(step - ref).max() / np.abs(ref).max()
    assert err["numba"] <= 1e-5 and err["numpy"] <= 1e-5, err
    assert err["numba"] <= 3 * err["numpy"], err
