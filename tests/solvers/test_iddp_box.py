"""IDDP with hard boxes (solvers/box_rows.py) against the closed-form solution of box-constrained LQ
problems: for the active set IDDP returns, the equality-constrained KKT system with those bounds fixed
(problems/lq.py:solve_lq_kkt) must give the same point, with multipliers of the right sign on the active
rows and the inactive rows strictly inside the box. The QP is strictly convex, so a point passing these
tests is its unique solution: a wrong active set fails the sign or the interior check."""
import numpy as np
import pytest

from problems.lq import lq_ocp, random_lq, solve_lq_kkt
from solvers import iddp

#: as tests/solvers/test_iddp_lq.py: ε* = 1e-10 on ‖∇L‖∞, solution errors ~ ε*/σ_min (σ_min ≳ 1 here)
OPTIONS = {"tol_primal": 1e-11, "tol_dual": 1e-10}
VARIANTS = {"paper": {}, "feasible": {"rollout": "nonlinear", "multiplier_update": "primal",
                                      "mu_dynamics_factor": 1e4, "tol_dual": 1e-8}}


def _solve(ocp, variant):
    xs = np.tile(ocp.x0, (ocp.N + 1, 1))
    return iddp.solve(ocp, xs, np.zeros((ocp.N, ocp.nu)), {**OPTIONS, **VARIANTS[variant], "max_iter": 200})


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("seed", [0, 1])
def test_inactive_box_gives_the_unconstrained_solution(seed, variant):
    data = random_lq(seed=seed)
    xs, us, lam_dyn, _, lamT = solve_lq_kkt(data)
    bound = 2.0 * np.max(np.abs(us))  # strictly inactive at the optimum
    res = _solve(lq_ocp(data, (-bound, bound)), variant)
    assert res.status == "converged"
    np.testing.assert_allclose(res.xs, xs, atol=1e-8)
    np.testing.assert_allclose(res.us, us, atol=1e-8)
    nx, nu = data.A.shape[0], data.B.shape[1]
    np.testing.assert_allclose(res.lams[:, -nu:], 0.0, atol=1e-12)
    np.testing.assert_allclose(res.lams[:, :nx], lam_dyn, atol=1e-7)
    np.testing.assert_allclose(res.lamT, lamT, atol=1e-7)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_active_box_matches_the_kkt_solution_of_its_active_set(seed, variant):
    data = random_lq(seed=seed)
    _, us_free, *_ = solve_lq_kkt(data)
    lo, up = -0.6 * np.max(np.abs(us_free), axis=0), 0.5 * np.max(np.abs(us_free), axis=0)
    ocp = lq_ocp(data, (lo, up))
    res = _solve(ocp, variant)
    assert res.status == "converged"
    nu = data.B.shape[1]
    gap = 1e-7  # |u − bound| below this counts as active (the solve meets the box to tol_primal = 1e-11)
    at_up, at_lo = np.abs(res.us - up) < gap, np.abs(res.us - lo) < gap
    assert at_up.any() and at_lo.any()  # the test exercises both sides
    fixed = [(t, i, float(up[i] if at_up[t, i] else lo[i])) for t in range(data.N) for i in range(nu)
             if at_up[t, i] or at_lo[t, i]]
    xs, us, lam_dyn, _, lamT, lam_fixed = solve_lq_kkt(data, fixed)
    np.testing.assert_allclose(res.xs, xs, atol=1e-8)
    np.testing.assert_allclose(res.us, us, atol=1e-8)
    # dual feasibility: λ ≥ 0 at an upper bound, ≤ 0 at a lower bound, equal to the KKT system's
    lam_box = np.array([res.lams[t, ocp.nc - nu + i] for t, i, _ in fixed])
    np.testing.assert_allclose(lam_box, lam_fixed, atol=1e-7)
    signs = np.array([1.0 if at_up[t, i] else -1.0 for t, i, _ in fixed])
    assert (signs * lam_fixed > 1e-6).all(), "an active bound with a multiplier of the wrong sign or zero"
    # primal feasibility of the others, strictly; their multipliers vanish (complementarity)
    free = ~(at_up | at_lo)
    assert ((us[free] > np.broadcast_to(lo, us.shape)[free] + gap)
            & (us[free] < np.broadcast_to(up, us.shape)[free] - gap)).all()
    np.testing.assert_allclose(res.lams[:, -nu:][free], 0.0, atol=1e-10)
    np.testing.assert_allclose(res.lamT, lamT, atol=1e-7)
    np.testing.assert_allclose(res.lams[:, :data.A.shape[0]], lam_dyn, atol=1e-7)


def test_backends_give_the_same_iterates_with_boxes():
    data = random_lq(seed=3)
    _, us_free, *_ = solve_lq_kkt(data)
    b = 0.5 * np.max(np.abs(us_free))
    ocp = lq_ocp(data, (-b, b))
    xs = np.tile(ocp.x0, (ocp.N + 1, 1))
    runs = [iddp.solve(ocp, xs, np.zeros((ocp.N, ocp.nu)), {**OPTIONS, "backend": be}) for be in ("numpy", "numba")]
    assert runs[0].iterations == runs[1].iterations
    np.testing.assert_allclose(runs[0].us, runs[1].us, atol=1e-10)
