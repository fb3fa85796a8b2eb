"""IDDP against the closed-form solution of equality-constrained LQ problems."""
import numpy as np
import pytest

from problems.lq import lq_ocp, random_lq, solve_lq_kkt
from solvers import iddp
from solvers.bcl import BCLState, bcl_initial, bcl_update


def _zero_guess(ocp):
    xs = np.tile(ocp.x0, (ocp.N + 1, 1))
    return xs, np.zeros((ocp.N, ocp.nu))


#: the paper's algorithm, and the feasible-rollout variant (solvers/iddp.py): both must reach the same KKT point
#: ε*: the feasible variant scales the dynamics rows by √factor = 100, which raises the round-off floor of
#: ‖∇L‖∞ by about that factor (measured ~1e-10 on seed 2, at the paper variant's 1e-10 tolerance, and
#: BLAS-kernel dependent); 1e-8 keeps a 100x margin above it. The solution checks below stay at 1e-8:
#: the KKT point's error is ε*/σ_min of the reduced Hessian (σ_min ≳ 1 for these problems).
#: Iterations: an LQ problem is solved by one exact step per inner problem, so the count is that of the BCL
#: outer updates; the feasible variant's primal multiplier estimate makes η_k decide more of them (measured
#: 9-18 across BLAS kernels), hence a looser cap than the paper variant's.
VARIANTS = {
    "paper": ({"tol_dual": 1e-10}, 15),
    "feasible": ({"rollout": "nonlinear", "multiplier_update": "primal", "mu_dynamics_factor": 1e4,
                  "tol_dual": 1e-8}, 30),
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_iddp_reaches_the_kkt_solution(seed, variant):
    data = random_lq(seed=seed)
    ocp = lq_ocp(data)
    res = iddp.solve(ocp, *_zero_guess(ocp), {"tol_primal": 1e-11, **VARIANTS[variant][0]})
    xs, us, lam_dyn, lam_path, lamT = solve_lq_kkt(data)
    assert res.status == "converged"
    assert res.iterations <= VARIANTS[variant][1]
    np.testing.assert_allclose(res.xs, xs, atol=1e-8)
    np.testing.assert_allclose(res.us, us, atol=1e-8)
    nx = data.A.shape[0]
    # stage multipliers: dynamics rows first, then the path rows where active
    np.testing.assert_allclose(res.lams[:, :nx], lam_dyn, atol=1e-8)
    np.testing.assert_allclose(res.lams[data.path_stages, nx:], lam_path, atol=1e-8)
    inactive = [t for t in range(data.N) if t not in data.path_stages]
    np.testing.assert_allclose(res.lams[inactive, nx:], 0.0, atol=1e-12)
    np.testing.assert_allclose(res.lamT, lamT, atol=1e-8)


def test_relaxed_dynamics_primal_residual_falls_to_tolerance():
    """From a guess far from dynamic feasibility the primal residual decreases to η*."""
    data = random_lq(seed=4, N=15)
    ocp = lq_ocp(data)
    rng = np.random.default_rng(0)
    xs = rng.standard_normal((ocp.N + 1, ocp.space.nx)) * 5
    xs[0] = ocp.x0
    us = rng.standard_normal((ocp.N, ocp.nu)) * 5
    assert np.max(np.abs(ocp.values(xs, us).c)) > 1.0  # the guess violates the dynamics
    res = iddp.solve(ocp, xs, us, {"tol_primal": 1e-10, "tol_dual": 1e-9})
    assert res.status == "converged"
    primal = [e["primal_residual"] for e in res.trace]
    assert primal[0] > 1.0 and primal[-1] <= 1e-10
    xs_ref, us_ref, *_ = solve_lq_kkt(data)
    np.testing.assert_allclose(res.xs, xs_ref, atol=1e-8)


def test_rank_deficient_constraints_do_not_break_the_solver():
    """Duplicated terminal rows make the constraint Jacobian rank-deficient: the −1/μ block keeps 𝒦_μ invertible."""
    data = random_lq(seed=5, rank_deficient=True)
    ocp = lq_ocp(data)
    res = iddp.solve(ocp, *_zero_guess(ocp), {"tol_primal": 1e-10, "tol_dual": 1e-9})
    assert res.status == "converged"
    xs, us, *_ = solve_lq_kkt(data)
    np.testing.assert_allclose(res.xs, xs, atol=1e-7)
    np.testing.assert_allclose(res.us, us, atol=1e-7)
    # the duplicated rows share one multiplier between them (minimum-norm split)
    np.testing.assert_allclose(res.lamT[0], res.lamT[-1], atol=1e-6)


def test_bcl_schedule():
    kw = dict(eta0=1.0, omega0=1.0, alpha=0.1, beta=0.9, mu_factor=10.0, mu_max=1e8, tol_primal=1e-8, tol_dual=1e-6)
    s = bcl_initial(10.0, 1.0, 1.0, 0.1, 1e-8, 1e-6)
    assert s == BCLState(10.0, 10 ** -0.1, 0.1)
    # constraints small enough: multipliers accepted, μ kept, tolerances tightened
    s2, accept = bcl_update(s, 1e-3, **kw)
    assert accept and s2.mu == 10.0
    assert s2.eta == pytest.approx(s.eta / 10 ** 0.9) and s2.omega == pytest.approx(0.01)
    # constraints too large: μ up, tolerances reset from μ
    s3, accept = bcl_update(s, 1.0, **kw)
    assert not accept and s3.mu == 100.0
    assert s3.eta == pytest.approx(100 ** -0.1) and s3.omega == pytest.approx(0.01)
    # floors and caps
    s4, _ = bcl_update(BCLState(1e8, 1e-8, 1e-6), 1.0, **kw)
    assert s4.mu == 1e8 and s4.omega >= 1e-6
    s5, _ = bcl_update(BCLState(1e4, 1e-8, 1e-6), 0.0, **kw)
    assert s5.eta == 1e-8 and s5.omega == 1e-6
