"""IDDP's rules for the proximal weight ρ after an accepted step: the trust-region rule (`solver.rho_update=
unit_ratio`, `solvers/iddp.py:full_step_ratio`, `rho_from_ratio`), where ρ follows the ratio of the actual to the
predicted merit decrease of the full step, and Crocoddyl's step-length rule (`rho_update=step_length`,
`rho_from_step_length`); on a problem whose quadratic model is exact both are the paper's rule."""
import math

import numpy as np
import pytest

from problems.lq import lq_ocp, random_lq
from solvers import iddp


def test_ratio_of_an_exact_quadratic_is_at_least_one():
    # m(α) = v0 + gα + hα²/2 with the step the minimizer of the ρ-regularized model: g = −(h + ρ)
    v0, h, rho = 3.0, 2.0, 0.5
    g = -(h + rho)
    unit = v0 + g + h / 2
    r = iddp.full_step_ratio(v0, unit, g)
    assert r == pytest.approx(1 + rho / (h + rho), rel=1e-15)  # (−g − h/2) / (−g/2)


def test_ratio_is_negative_when_the_full_step_raises_the_merit_and_minus_inf_without_a_trial():
    assert iddp.full_step_ratio(1.0, 5.0, -0.1) == pytest.approx(-80.0, rel=1e-15)
    assert iddp.full_step_ratio(1.0, math.inf, -0.1) == -math.inf


def test_round_off_slopes_are_not_tested():
    assert iddp.full_step_ratio(2.0, 2.0 + 1e-20, -1e-14) == 1.0  # predicted decrease below 1e-13 |v0|
    assert iddp.full_step_ratio(2.0, 2.0, 1e-16) == 1.0          # a round-off positive slope


def test_rho_rule_zones():
    opt = iddp.IDDPOptions(rho_update="unit_ratio", rho_ratio_low=0.1, rho_ratio_high=0.5, rho_min=1e-9,
                           rho_max=1e6)
    short = 0.25  # a step the line search shortened: the ratio decides
    assert iddp.rho_from_ratio(1e-3, -5.0, short, opt) == pytest.approx(1e-2)   # model overrated the step: damp
    assert iddp.rho_from_ratio(1e-3, 0.3, short, opt) == 1e-3                   # in between: unchanged
    assert iddp.rho_from_ratio(1e-3, 0.9, short, opt) == pytest.approx(1e-4)    # good model: relax
    assert iddp.rho_from_ratio(1e-9, 0.9, short, opt) == 1e-9                   # floors
    assert iddp.rho_from_ratio(1e6, -1.0, short, opt) == 1e6
    # a full step lowers ρ whatever its ratio (the paper's rule)
    assert iddp.rho_from_ratio(1e-3, 0.3, 1.0, opt) == pytest.approx(1e-4)
    assert iddp.rho_from_ratio(1e-3, 0.05, 1.0, opt) == pytest.approx(1e-4)


def test_step_length_rule_zones():
    opt = iddp.IDDPOptions(rho_update="step_length", rho_alpha_low=0.01, rho_alpha_high=0.5, rho_increase=8.0,
                           rho_decrease=0.25, rho_min=1e-9, rho_max=1e6)
    assert iddp.rho_from_step_length(1e-3, 0.01, opt) == 8e-3        # cut to α ≤ low: damp
    assert iddp.rho_from_step_length(1e-3, 2.0 ** -10, opt) == 8e-3
    assert iddp.rho_from_step_length(1e-3, 0.25, opt) == 1e-3        # in between: unchanged
    assert iddp.rho_from_step_length(1e-3, 0.5, opt) == 2.5e-4       # α ≥ high: relax
    assert iddp.rho_from_step_length(1e-3, 1.0, opt) == 2.5e-4
    assert iddp.rho_from_step_length(2e-9, 1.0, opt) == 1e-9         # floors
    assert iddp.rho_from_step_length(5e5, 1e-3, opt) == 1e6


@pytest.mark.parametrize("rule", ["unit_ratio", "step_length"])
@pytest.mark.parametrize("variant", [{}, {"rollout": "nonlinear", "multiplier_update": "primal",
                                          "mu_dynamics_factor": 1e4, "tol_dual": 1e-8}])
def test_on_lq_problems_the_rule_is_the_papers(variant, rule):
    """An LQ problem's model is exact: every full step passes the Armijo test, and a full step lowers ρ as
    the paper's rule does, so the option leaves the iterates unchanged, bit for bit (the ratio itself is
    checked against closed forms above)."""
    ocp = lq_ocp(random_lq(seed=1))
    xs0, us0 = np.tile(ocp.x0, (ocp.N + 1, 1)), np.zeros((ocp.N, ocp.nu))
    a = iddp.solve(ocp, xs0, us0, {"tol_primal": 1e-11, **variant})
    b = iddp.solve(ocp, xs0, us0, {"tol_primal": 1e-11, **variant, "rho_update": rule})
    assert a.status == b.status == "converged"
    assert [e["rho"] for e in a.trace] == [e["rho"] for e in b.trace]
    np.testing.assert_array_equal(a.xs, b.xs)


@pytest.mark.parametrize("key, value", [("rho_update", "ratio"), ("rho_ratio_low", 0.0),
                                        ("rho_ratio_high", 1.0), ("rho_alpha_low", 0.0), ("rho_alpha_low", 1.0),
                                        ("rho_alpha_high", 0.005)])
def test_bad_values_are_refused_naming_the_key(key, value):
    with pytest.raises(ValueError, match=f"solver.{key}"):
        iddp.IDDPOptions(**{key: value}).validate()
