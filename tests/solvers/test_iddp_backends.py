"""The compiled backward pass must not change IDDP's iterates."""
import dataclasses
from fractions import Fraction

import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from problems import acrobot, ur5_waypoints
from problems.lq import lq_ocp, random_lq
from problems.spec import initial_guess, transcribe
from solvers import iddp
from solvers import iddp_kernels as kernels


def test_kernel_matches_reference_on_one_backward_pass():
    """Kernel and NumPy gains on a random LQ stage sequence, to a bound from the conditioning.

    Both backends solve the same system G z = −g (`_proximal_quadratic`) by backward-stable
    eliminations, so each is within 2κ·n·u of exact (normwise, see the accuracy test below);
    every stage matrix is a Schur complement of a principal block of G, whose condition
    number is at most κ(G) (eigenvalue interlacing), so the same bound holds for every gain
    field relative to its largest entry. Here κ ≈ 4e2, n = 64: bound ≈ 6e-12 · max|·|
    (measured ≈ 4e-15)."""
    data = random_lq(seed=3, nx=5, nu=3, N=8, ng=2, nT=3)
    ocp = lq_ocp(data)
    rng = np.random.default_rng(0)
    xs, us = rng.standard_normal((ocp.N + 1, 5)), rng.standard_normal((ocp.N, 3))
    lams, lamT = rng.standard_normal((ocp.N, ocp.nc)), rng.standard_normal(ocp.nT)
    lam_k, lamT_k = lams + rng.standard_normal(lams.shape), lamT + 1.0
    d = ocp.derivatives(xs, us, lams, lamT)
    mu, rho = 7.0, 1e-3
    G, _ = _proximal_quadratic(d, lams, lam_k, lamT, lamT_k, mu, rho)
    eig = np.linalg.eigvalsh(G)
    assert eig[0] > 0
    bound = 2 * (eig[-1] / eig[0]) * len(G) * np.finfo(float).eps / 2
    assert bound < 1e-10  # a well-conditioned instance: the comparison is tight
    ref = iddp.backward_pass(d, lams, lam_k, lamT, lamT_k, mu, rho)
    fast = iddp.backward_pass_compiled(d, lams, lam_k, lamT, lamT_k, mu, rho)
    for name in ("k", "K", "a", "A", "xi", "Xi", "xiT", "XiT"):
        r = getattr(ref, name)
        np.testing.assert_allclose(getattr(fast, name), r, rtol=0, atol=bound * np.abs(r).max(), err_msg=name)
    dx0 = rng.standard_normal(5)
    for r, f in zip(iddp.linear_rollout(ref, dx0), iddp.linear_rollout_compiled(fast, dx0)):
        # the rollout is the substitution half of the same elimination: the same bound
        np.testing.assert_allclose(f, r, rtol=0, atol=bound * np.abs(r).max())


def test_residual_kernels_match_numpy():
    """Kernel sums against NumPy's: they differ only in summation order, so by at most
    2·m·u·Σ|terms| for m terms (the standard bound γ_m Σ|terms| for either order)."""
    data = random_lq(seed=2, nx=4, nu=2, N=6, ng=2, nT=2, path_stages=(2, 4))
    ocp = lq_ocp(data)
    rng = np.random.default_rng(1)
    u = np.finfo(float).eps / 2
    xs, us = rng.standard_normal((ocp.N + 1, 4)), rng.standard_normal((ocp.N, 2))
    lams, lamT = rng.standard_normal((ocp.N, ocp.nc)), rng.standard_normal(ocp.nT)
    d = ocp.derivatives(xs, us, lams, lamT)
    gx, gu = iddp.lagrangian_gradient(d, lams, lamT)
    d_abs = dataclasses.replace(d, **{f: np.abs(getattr(d, f)) for f in ("lx", "lu", "Cx", "Cu", "Cy", "hx", "CT")})
    ax, au = iddp.lagrangian_gradient(d_abs, np.abs(lams), np.abs(lamT))  # Σ|terms| of each entry
    m = 1 + 2 * ocp.nc + ocp.nT
    assert kernels.lagrangian_gradient_inf(d.lx, d.lu, d.Cx, d.Cu, d.Cy, d.hx, d.CT, lams, lamT) == pytest.approx(
        max(np.abs(gx).max(), np.abs(gu).max()), rel=0, abs=2 * m * u * max(ax.max(), au.max()))
    dxs, dus = rng.standard_normal(xs.shape), rng.standard_normal(us.shape)
    terms = lams[:, :, None] * np.concatenate([d.Cx * dxs[:-1, None, :], d.Cu * dus[:, None, :],
                                               d.Cy * dxs[1:, None, :]], axis=2)
    assert kernels.constraint_directional(d.Cx, d.Cu, d.Cy, lams, dxs, dus) == pytest.approx(
        terms.sum(), rel=0, abs=2 * terms.size * u * np.abs(terms).sum())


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
    """The acrobot (Euler, dt = 0.05) solved, then perturbed by 1e-2: a start much better
    conditioned than the hanging start (κ₂(G) ≈ 1.5e11 against 2e13)."""
    spec = acrobot.build()
    ocp = transcribe(spec, SemiImplicitEuler(), 0.05)
    sol = iddp.solve(ocp, *initial_guess(spec, ocp), {"max_iter": 500})
    assert sol.status == "converged"
    rng = np.random.default_rng(0)
    xs = sol.xs + 1e-2 * rng.standard_normal(sol.xs.shape)
    xs[0] = sol.xs[0]
    return ocp, xs, sol.us + 1e-2 * rng.standard_normal(sol.us.shape)


@pytest.mark.parametrize("problem,dt", [("ur5", 0.1), ("ur5", 0.05), ("acrobot_near_solution", 0.05)])
def test_optimized_solver_produces_the_same_iterates(problem, dt, request):
    """The compiled path (numba kernels, fused evaluations) against the NumPy reference,
    15 iterations, to a tolerance from the conditioning of the step's linear system.

    Each iteration's step solves G z = −g (`_proximal_quadratic`); either backend's step
    is within ≈ κ₂(G)·u·‖z‖ of the exact one (the forward bound of
    `test_backward_pass_accuracy_at_ill_conditioned_start` with the measured backward
    error, ≲ 0.1 u, in place of its worst case n u), so the two differ by ≲ 2κu·|z| per
    iteration, and these differences add up over the iterations (near a solution the
    iteration contracts them). Tolerance: iters · 2κ · u · max(|x|, |u|), κ evaluated at
    the start with ρ = rho_min (the smallest ρ the solver reaches, the largest κ).
    UR5: κ ≈ 1.4e6 → tolerance ≈ 3e-7 (measured ≈ 2e-11 on every OpenBLAS kernel).
    The acrobot near its solution is less well conditioned (κ ≈ 1.5e11 → ≈ 3e-2; measured
    ≈ 2e-11): a weak bound, kept because it still fails on any wrong term (O(1)
    differences). The hanging start (κ ≈ 2e13: rounding alone moves the iterates by
    1e-6–1e-5 depending on the BLAS kernel) is left to the exact-reference test."""
    if problem == "acrobot_near_solution":
        ocp, xs, us = request.getfixturevalue("acrobot_near_solution")
    else:
        spec = ur5_waypoints.build(seed=0)
        ocp = transcribe(spec, SemiImplicitEuler(), dt)
        xs, us = initial_guess(spec, ocp)
    iters = 15
    opt = iddp.IDDPOptions()
    lams, lamT = np.zeros((ocp.N, ocp.nc)), np.zeros(ocp.nT)
    G, _ = _proximal_quadratic(ocp.derivatives(xs, us, lams, lamT), lams, lams, lamT, lamT, opt.mu_init, opt.rho_min)
    eig = np.linalg.eigvalsh(G)
    assert eig[0] > 0
    kappa = eig[-1] / eig[0]
    runs = {}
    for backend in ("numpy", "numba"):
        res = iddp.solve(ocp, xs, us, {"backend": backend, "max_iter": iters})
        runs[backend] = res
    a, b = runs["numpy"], runs["numba"]
    assert a.iterations == b.iterations == iters
    atol = iters * 2 * kappa * (np.finfo(float).eps / 2) * max(np.abs(a.xs).max(), np.abs(a.us).max())
    assert atol < 0.1 * max(np.abs(a.xs).max(), np.abs(a.us).max()), atol  # the check is not void
    np.testing.assert_allclose(b.xs, a.xs, rtol=0, atol=atol)
    np.testing.assert_allclose(b.us, a.us, rtol=0, atol=atol)
    # the step lengths are powers of ls_beta: equal unless a difference of the size above flips
    # an Armijo test, which the measured differences (≈ 1e-11) are far from doing
    np.testing.assert_allclose([e["alpha"] for e in b.trace[:-1]], [e["alpha"] for e in a.trace[:-1]], rtol=0)


def _proximal_quadratic(d, lams, lam_k, lamT, lamT_k, mu, rho, exact=False):
    """Hessian G and gradient g of the quadratic model whose minimizer is the IDDP step.

    Over z = (δu_0, δx_1, δu_1, ..., δu_{N-1}, δx_N) with δx_0 = 0, eliminating
    δλ = μ(ĉ + J δ) from eq. (17) leaves  ½ zᵀG z + gᵀz  with, per stage,
    H_t + μ J_tᵀJ_t + ρ I_w (J_t = [C_x C_u C_y], ĉ = c − (λ − λᵏ)/μ), gradient
    ∇ℓ + J_tᵀ(λ + μ ĉ), and the terminal h_xx + μ C_TᵀC_T, h_x + C_Tᵀ(λ_T + μ ĉ_T).
    The backward pass is a block elimination of this system; here it is assembled
    whole, independently of the recursion. ``exact``: entries are Fractions (the data
    are doubles, exactly representable), so the system is the exact one."""
    N, nc, ndx = d.Cx.shape
    nu = d.Cu.shape[2]
    nw, n = nu + ndx, N * (nu + ndx)
    num = Fraction if exact else float
    dtype = object if exact else float
    cast = (lambda a: np.vectorize(Fraction, otypes=[object])(np.asarray(a, float))) if exact else np.asarray
    mu_, rho_ = num(mu), num(rho)
    G, g = np.zeros((n, n), dtype), np.zeros(n, dtype)
    if exact:
        G[:], g[:] = Fraction(0), Fraction(0)
    for t in range(N):
        J = cast(np.concatenate([d.Cx[t], d.Cu[t], d.Cy[t]], axis=1))
        c_hat = cast(d.c[t]) - (cast(lams[t]) - cast(lam_k[t])) / mu_
        grad = np.concatenate([cast(d.lx[t]), cast(d.lu[t]), np.zeros(ndx, dtype)]) + J.T @ (cast(lams[t]) + mu_ * c_hat)
        hess = cast(d.H[t]) + mu_ * (J.T @ J)
        # columns of (δx_t, δu_t, δx_{t+1}) in z; δx_0 = 0 is not a variable
        cols = np.arange(t * nw - ndx, (t + 1) * nw)
        keep = cols >= 0
        cols = cols[keep]
        G[np.ix_(cols, cols)] += hess[np.ix_(keep, keep)]
        g[cols] += grad[keep]
        G[np.arange(t * nw, (t + 1) * nw), np.arange(t * nw, (t + 1) * nw)] += rho_
    CT = cast(d.CT)
    cT_hat = cast(d.cT) - (cast(lamT) - cast(lamT_k)) / mu_
    last = np.arange(n - ndx, n)
    G[np.ix_(last, last)] += cast(d.hxx) + mu_ * (CT.T @ CT)
    g[last] += cast(d.hx) + CT.T @ (cast(lamT) + mu_ * cT_hat)
    return G, g


def _solve_exact(G, b):
    """G z = b in rational arithmetic (G symmetric positive definite: no pivoting needed)."""
    A = [list(row) + [b[i]] for i, row in enumerate(G)]
    n = len(A)
    for i in range(n):
        Ai, piv = A[i], A[i][i]
        nz = [k for k in range(i, n + 1) if Ai[k] != 0]
        for j in range(i + 1, n):
            if A[j][i] != 0:
                f, Aj = A[j][i] / piv, A[j]
                for k in nz:
                    Aj[k] -= f * Ai[k]
    z = [Fraction(0)] * n
    for i in range(n - 1, -1, -1):
        z[i] = (A[i][n] - sum(A[i][k] * z[k] for k in range(i + 1, n) if A[i][k] != 0)) / A[i][i]
    return np.array(z, dtype=object)


def _step_vector(dxs, dus):
    """The rollout's (δu_t, δx_{t+1}) in the ordering of `_proximal_quadratic`."""
    return np.concatenate([dus, dxs[1:]], axis=1).ravel()


@pytest.mark.parametrize("multipliers", ["zero", "random"])
def test_backward_pass_accuracy_at_ill_conditioned_start(multipliers):
    """At the acrobot's hanging start (dt = 0.1) each backend's first IDDP step is checked
    against the exact solution of the same linear system, with bounds from the analysis
    that do not depend on how either backend rounds.

    The step solves G z = −g (`_proximal_quadratic`, n = N(nu + ndx) = 50 unknowns) by a
    block Cholesky elimination (one Cholesky per stage, then the rollout as the
    substitution). Such an elimination is backward stable: the computed ẑ solves a
    system perturbed by ‖ΔG‖ ≤ c u ‖G‖, ‖Δg‖ ≤ c u ‖g‖, with c a low-degree polynomial
    in n (u = eps/2 the unit round-off). We take c = n. Then
    * normwise backward error (Rigal–Gaches) η = ‖Gẑ + g‖ / (‖G‖‖ẑ‖ + ‖g‖) ≤ c u, the
      residual computed exactly; it is independent of the conditioning;
    * relative forward error ‖ẑ − z‖/‖z‖ ≤ 2κη/(1 − κη) ≤ 2κcu/(1 − κcu), κ = κ₂(G)
      (Higham, Accuracy and Stability, Thm 7.2).
    At this start κ ≈ 2e13 (λ_min ≈ 3ρ): the forward bound is ≈ 0.25, loose but it
    still fails on a wrong sign or a missing term (O(1) errors); the backward-error bound
    (≈ 5.5e-15 against ≈ 1e-17 measured on every OpenBLAS kernel and numba target) is
    the sharp one. ``random``: λ ≠ λᵏ ≠ 0, so the multiplier terms of eq. (17) count."""
    spec = acrobot.build()
    ocp = transcribe(spec, SemiImplicitEuler(), 0.1)
    xs, us = initial_guess(spec, ocp)
    N, ndx, nu = ocp.N, ocp.space.ndx, ocp.nu
    zeros, zerosT = np.zeros((N, ocp.nc)), np.zeros(ocp.nT)
    d = ocp.derivatives(xs, us, zeros, zerosT)  # the derivatives of the first iteration (λ = 0)
    if multipliers == "zero":
        lams, lam_k, lamT, lamT_k = zeros, zeros, zerosT, zerosT
    else:
        rng = np.random.default_rng(5)
        lams, lam_k = rng.standard_normal(zeros.shape), rng.standard_normal(zeros.shape)
        lamT, lamT_k = rng.standard_normal(zerosT.shape), rng.standard_normal(zerosT.shape)
    mu, rho = 10.0, 1e-8
    G, g = _proximal_quadratic(d, lams, lam_k, lamT, lamT_k, mu, rho, exact=True)
    z = _solve_exact(G, -g)
    Gf, gf, zf = G.astype(float), g.astype(float), z.astype(float)
    eig = np.linalg.eigvalsh(Gf)
    kappa = eig[-1] / eig[0]
    n, u = len(z), np.finfo(float).eps / 2
    c = n
    assert eig[0] > 0 and kappa > 1e12, kappa  # the premise: this start is ill-conditioned
    assert kappa * c * u < 0.5  # ... yet the forward bound below is informative
    forward_bound = 2 * kappa * c * u / (1 - kappa * c * u)
    dx0 = np.zeros(ndx)
    for name, bp, roll in (("numpy", iddp.backward_pass, iddp.linear_rollout),
                           ("numba", iddp.backward_pass_compiled, iddp.linear_rollout_compiled)):
        dxs, dus, _, _ = roll(bp(d, lams, lam_k, lamT, lamT_k, mu, rho), dx0)
        z_hat = _step_vector(dxs, dus)
        residual = (G @ np.vectorize(Fraction, otypes=[object])(z_hat) + g).astype(float)
        eta = np.linalg.norm(residual) / (np.linalg.norm(Gf, 2) * np.linalg.norm(z_hat) + np.linalg.norm(gf))
        forward = np.linalg.norm(z_hat - zf) / np.linalg.norm(zf)
        assert eta <= c * u, (name, eta, c * u)
        assert forward <= forward_bound, (name, forward, forward_bound)
