"""The compiled IDDP path's fused evaluators and residual kernels against their definitions.

`problems/fused.py` evaluates the same one-stage functions as `OCP.derivatives` /
`OCP.values` in one call; the kernels in `solvers/iddp_kernels.py` replace NumPy
expressions of `solvers/iddp.py`. Each is checked against the straightforward form,
and the merit slope against a finite difference of the merit along the step.
"""
import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from integrators.variational import ConstrainedVariationalIntegrator
from problems import solo8_bowing, ur5_waypoints
from problems.fused import fused_derivatives, trial_evaluator
from problems.spec import initial_guess, transcribe
from solvers import iddp
from solvers import iddp_kernels as kernels

FIELDS = ("costs", "c", "cT", "lx", "lu", "Cx", "Cu", "Cy", "H", "hx", "hxx", "CT")


@pytest.fixture(scope="module", params=["ur5_euler", "solo8_constrained_variational"])
def iterate(request):
    """An OCP, a perturbed iterate (on the manifold), multipliers and a step."""
    rng = np.random.default_rng(4)
    if request.param == "ur5_euler":
        spec, integ, dt = ur5_waypoints.build(seed=1), SemiImplicitEuler(), 0.1
    else:  # free flyer: quaternion ⊕ / ⊖, contact rows
        spec, integ, dt = solo8_bowing.build(T=0.2), ConstrainedVariationalIntegrator(), 0.05
    ocp = transcribe(spec, integ, dt)
    xs, us = initial_guess(spec, ocp)
    ndx = ocp.space.ndx
    xs = ocp.space.integrate(xs, 0.05 * rng.standard_normal((ocp.N + 1, ndx)))
    us = us + 0.1 * rng.standard_normal(us.shape)
    lams, lamT = rng.standard_normal((ocp.N, ocp.nc)), rng.standard_normal(ocp.nT)
    dxs, dus = 0.1 * rng.standard_normal((ocp.N + 1, ndx)), 0.1 * rng.standard_normal(us.shape)
    return ocp, xs, us, lams, lamT, dxs, dus


def test_fused_derivatives_equal_the_general_evaluation(iterate):
    ocp, xs, us, lams, lamT, *_ = iterate
    for exact in (True, False):
        ref = ocp.derivatives(xs, us, lams, lamT, exact)
        got = fused_derivatives(ocp, exact)(xs, us, lams, lamT)
        for name in FIELDS:
            # the same CasADi expressions (no BLAS: no OpenBLAS kernel choice), grouped into one call:
            # at most a reordering of short sums, a few u = 1.1e-16 relative; 1e-14 ≈ 90 u
            np.testing.assert_allclose(getattr(got, name), getattr(ref, name), rtol=1e-14, atol=1e-14, err_msg=name)
        assert got.terminal_cost == pytest.approx(ref.terminal_cost, rel=1e-14)


def test_trial_point_equals_integrate_then_values(iterate):
    ocp, xs, us, _, _, dxs, dus = iterate
    trial = trial_evaluator(ocp)
    trial.set_direction(xs, dxs, us, dus)
    for alpha in (1.0, 0.25, 1e-3):
        v = trial(alpha)
        xt, ut = ocp.space.integrate(xs, alpha * dxs), us + alpha * dus
        ref = ocp.values(xt, ut)
        np.testing.assert_allclose(v.c, ref.c, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(v.cT, ref.cT, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(v.costs, ref.costs, rtol=1e-14, atol=1e-14)
        assert v.terminal_cost == pytest.approx(ref.terminal_cost, rel=1e-14)
        x_acc, u_acc, dx0 = trial.point()
        np.testing.assert_allclose(x_acc, xt, rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(u_acc, ut, rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(dx0, ocp.space.difference(xt[0], ocp.x0), atol=1e-14)


@pytest.mark.parametrize("merit", ["al", "pdal"])
def test_compiled_merit_and_slope_match_reference_and_finite_differences(iterate, merit):
    ocp, xs, us, lams, lamT, dxs, dus = iterate
    rng = np.random.default_rng(5)
    opt = iddp.IDDPOptions(merit=merit)
    ref, fast = iddp.ReferenceBackend(ocp, opt), iddp.CompiledBackend(ocp, opt)
    lam_k, lamT_k = lams + rng.standard_normal(lams.shape), lamT + 0.5
    dlams, dlamT = rng.standard_normal(lams.shape), rng.standard_normal(lamT.shape)
    duals = (lams, lamT, dlams, dlamT) if merit == "pdal" else None
    mu = 30.0
    d = ocp.derivatives(xs, us, lams, lamT)
    v0 = ref.merit(d, lam_k, lamT_k, mu, duals)
    assert fast.merit(d, lam_k, lamT_k, mu, duals) == pytest.approx(v0, rel=1e-13)
    slope = ref.slope(d, dxs, dus, lam_k, lamT_k, mu, duals)
    assert fast.slope(d, dxs, dus, lam_k, lamT_k, mu, duals) == pytest.approx(slope, rel=1e-12)
    # the slope is the derivative of the merit along the trial path α ↦ (xs ⊕ αδx, us + αδu, λ + αδλ)
    fast.set_direction(xs, dxs, us, dus)
    # central difference of the merit: truncation h²/6·|m‴| ≈ 2e-13·|m‴|, rounding ≈ u·|v0|/h ≈ 1e-10·|v0|
    h = 1e-6
    plus = fast.merit(fast.trial(h), lam_k, lamT_k, mu, duals, h)
    minus = fast.merit(fast.trial(-h), lam_k, lamT_k, mu, duals, -h)
    assert (plus - minus) / (2 * h) == pytest.approx(slope, rel=1e-6, abs=1e-6 * abs(v0))
    # and on the reference path
    ref.set_direction(xs, dxs, us, dus)
    assert ref.merit(ref.trial(h), lam_k, lamT_k, mu, duals, h) == pytest.approx(plus, rel=1e-13)


def test_residual_kernels_match_numpy_and_propagate_nan(iterate):
    ocp, xs, us, lams, lamT, *_ = iterate
    d = ocp.derivatives(xs, us, lams, lamT)
    rng = np.random.default_rng(6)
    lam_k, lamT_k = lams + rng.standard_normal(lams.shape), lamT - 0.3
    dx0 = rng.standard_normal(ocp.space.ndx)
    ref, fast = iddp.ReferenceBackend(ocp, iddp.IDDPOptions()), iddp.CompiledBackend(ocp, iddp.IDDPOptions())
    r_primal, r_dual = ref.kkt_residuals(d, dx0, lams, lamT)
    f_primal, f_dual = fast.kkt_residuals(d, dx0, lams, lamT)
    assert f_primal == r_primal
    assert f_dual == pytest.approx(r_dual, rel=1e-13)
    assert fast.prox_residual(d, lams, lam_k, lamT, lamT_k, 7.0) == ref.prox_residual(d, lams, lam_k, lamT, lamT_k, 7.0)
    c = d.c.copy()
    c[-1, -1] = np.nan  # a NaN anywhere must reach the divergence test, even after larger entries
    assert np.isnan(kernels.primal_inf(c, d.cT, dx0))
    lx = d.lx.copy()
    lx[1, 0] = np.nan
    assert np.isnan(kernels.lagrangian_gradient_inf(lx, d.lu, d.Cx, d.Cu, d.Cy, d.hx, d.CT, lams, lamT))
    assert kernels.primal_inf(c[:, :0], d.cT, np.array([np.inf])) == np.inf
