"""The line-search filter's rules (IPOPT, Wächter & Biegler 2006, §2.3) and `solver=iddp_filter` on problems
with a known answer."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from problems.lq import lq_ocp, random_lq, solve_lq_kkt
from solvers import iddp
from solvers.filter_line_search import FilterLineSearch


def _filter(theta0=1.0, theta_norm="l1"):
    f = FilterLineSearch(theta_norm)
    f.theta_max = f.theta_max_factor * max(1.0, theta0)
    f.theta_min = f.theta_min_factor * max(1.0, theta0)
    return f


def test_h_type_steps_need_a_margin_and_enter_the_filter():
    f = _filter()
    # neither θ nor φ decreases by the margins: rejected
    assert not f.acceptable(1.0 - 1e-6, 5.0, 1.0, 5.0, slope_phi=1.0, alpha=1.0)
    # θ decreases by more than γ_θ·θ₀: accepted, and the entry ((1 − γ_θ)θ₀, φ₀ − γ_φθ₀) is recorded
    assert f.acceptable(0.5, 7.0, 1.0, 5.0, slope_phi=1.0, alpha=1.0)
    assert f.entries == [((1 - f.gamma_theta) * 1.0, 5.0 - f.gamma_phi * 1.0)]
    # φ decreases enough at a larger θ: accepted too (the filter is a two-criterion test)
    assert f.acceptable(1.0, 4.0, 1.0, 5.0, slope_phi=1.0, alpha=1.0)
    # a later point dominated by an entry is rejected even if it improves on its own iterate
    assert not f.acceptable(0.999995, 5.0, 2.0, 6.0, slope_phi=1.0, alpha=1.0)


def test_f_type_steps_near_feasibility_need_armijo_and_leave_the_filter_alone():
    f = _filter()
    theta0, phi0, slope = 1e-6, 3.0, -1.0  # θ₀ ≤ θ_min and the switching condition holds
    assert theta0 <= f.theta_min and 1.0 * (-slope) ** f.s_phi > f.delta * theta0 ** f.s_theta
    # a point with much smaller θ but without the Armijo decrease of φ: rejected (no h-type acceptance here)
    assert not f.acceptable(0.0, phi0, theta0, phi0, slope, alpha=1.0)
    assert f.acceptable(2e-6, phi0 + f.eta_phi * slope * 1.01, theta0, phi0, slope, alpha=1.0)
    assert f.entries == []


def test_non_finite_and_too_infeasible_points_are_rejected():
    f = _filter()
    assert not f.acceptable(math.nan, 0.0, 1.0, 5.0, -1.0, 1.0)
    assert not f.acceptable(0.5, math.inf, 1.0, 5.0, -1.0, 1.0)
    assert not f.acceptable(2 * f.theta_max, -1e9, 1.0, 5.0, -1.0, 1.0)


def test_theta_is_the_chosen_norm_of_every_residual():
    """θ over the stage rows, the terminal rows and the initial-state residual: ‖·‖₁ or ‖·‖₂ of all of them."""
    values = SimpleNamespace(c=np.array([[3.0, 0.0], [0.0, -4.0]]), cT=np.array([12.0]))
    dx0 = np.array([0.0, 84.0])
    assert FilterLineSearch("l1").theta(values, dx0) == 3.0 + 4.0 + 12.0 + 84.0
    assert FilterLineSearch("l2").theta(values, dx0) == 85.0  # √(9 + 16 + 144 + 7056)


def test_theta_norm_and_theta_max_options_are_checked():
    with pytest.raises(ValueError, match="solver.filter_theta_norm"):
        FilterLineSearch("linf")
    with pytest.raises(ValueError, match="solver.filter_theta_max_factor"):
        FilterLineSearch("l2", 1.0)
    with pytest.raises(ValueError, match="solver.filter_theta_norm"):
        iddp.IDDPOptions(line_search="filter", filter_theta_norm="L2").validate()
    with pytest.raises(ValueError, match="solver.filter_theta_max_factor"):
        iddp.IDDPOptions(line_search="filter", filter_theta_max_factor=0.5).validate()


def test_theta_max_bounds_the_accepted_infeasibility():
    """No trial point above θ_max = factor · max(1, θ₀) is accepted, however much φ falls."""
    f = FilterLineSearch("l2", theta_max_factor=100.0)
    f.theta_max, f.theta_min = f.theta_max_factor * 2.0, f.theta_min_factor * 2.0  # θ₀ = 2
    assert not f.acceptable(201.0, -1e9, 2.0, 5.0, slope_phi=-1.0, alpha=1.0)
    assert f.acceptable(199.0, 4.0, 2.0, 5.0, slope_phi=-1.0, alpha=1.0)  # below θ_max, φ decreases enough


def test_filter_reset_heuristic_empties_a_blocking_filter():
    """IPOPT's reset: after ``reset_trigger`` successive iterations whose last rejected trial passed the test
    against the iterate but not the filter, the filter is emptied, at most ``max_resets`` times; a last
    rejection by the iterate's own test restarts the count."""
    f = FilterLineSearch("l2", max_resets=1, reset_trigger=2)
    f.theta_max, f.theta_min = 1e4, 1e-4
    blocker = (0.5, 1.0)  # dominates every point with θ ≥ 0.5 and φ ≥ 1

    def iteration(rejected_by_filter: bool) -> None:
        """From (θ₀, φ₀) = (1, 5): a first trial rejected by the filter or by the iterate's test, then one accepted."""
        if blocker not in f.entries:  # (re)placed before each iteration, as an old entry that keeps blocking
            f.entries.insert(0, blocker)
        if rejected_by_filter:
            assert not f.acceptable(0.6, 3.0, 1.0, 5.0, slope_phi=1.0, alpha=1.0)  # θ and φ decrease; dominated
        else:
            assert not f.acceptable(1.0, 5.0, 1.0, 5.0, slope_phi=1.0, alpha=1.0)  # no decrease: the iterate's test
        assert f.acceptable(0.4, 3.0, 1.0, 5.0, slope_phi=1.0, alpha=0.5)

    iteration(True)
    assert blocker in f.entries and f.resets == 0
    iteration(False)  # the count restarts
    iteration(True)
    assert blocker in f.entries and f.resets == 0
    iteration(True)  # second successive one: reset, then the accepted step's own entry
    assert f.resets == 1 and f.entries == [((1 - f.gamma_theta) * 1.0, 5.0 - f.gamma_phi * 1.0)]
    iteration(True)
    iteration(True)  # max_resets = 1 reached: the filter keeps its entries
    assert f.resets == 1 and blocker in f.entries
    with pytest.raises(ValueError, match="solver.filter_max_resets"):
        FilterLineSearch("l1", max_resets=-1)
    with pytest.raises(ValueError, match="solver.filter_reset_trigger"):
        iddp.IDDPOptions(line_search="filter", filter_reset_trigger=0).validate()


@pytest.mark.parametrize("theta_norm", ["l1", "l2"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_iddp_filter_reaches_the_lq_kkt_solution(seed, theta_norm):
    """An equality-constrained LQ problem: the step of eq. (17) with λᵏ = λ and 1/μ = 1e-6 leaves a residual of
    order |δλ|/μ, which the next steps remove by the factor ~κ/μ each; the filter accepts full steps."""
    data = random_lq(seed=seed)
    ocp = lq_ocp(data)
    xs0, us0 = np.tile(ocp.x0, (ocp.N + 1, 1)), np.zeros((ocp.N, ocp.nu))
    opt = iddp.IDDPOptions(line_search="filter", proximal_center="every_step", mu_init=1e6, tol_primal=1e-11,
                           tol_dual=1e-10, filter_theta_norm=theta_norm)
    res = iddp.solve(ocp, xs0, us0, opt)
    xs, us, *_ = solve_lq_kkt(data)
    assert res.status == "converged" and res.iterations <= 5
    assert all(e["alpha"] == 1.0 for e in res.trace[:-1])
    np.testing.assert_allclose(res.xs, xs, atol=1e-8)
    np.testing.assert_allclose(res.us, us, atol=1e-8)


def test_filter_options_are_checked():
    with pytest.raises(ValueError, match="solver.line_search"):
        iddp.IDDPOptions(line_search="wolfe").validate()
    with pytest.raises(ValueError, match="rollout=linear"):
        iddp.IDDPOptions(line_search="filter", rollout="nonlinear").validate()
    with pytest.raises(ValueError, match="solver.proximal_center"):
        iddp.IDDPOptions(proximal_center="never").validate()
