"""IPOPT's derivative callbacks from the stage functions (`solvers.nlp_derivatives`) against CasADi's
own algorithmic differentiation of the same NLP graph (`build_nlp`), the exact reference.

Both evaluate the same expressions in floating point and differ only in the order of operations, so
they agree to a few hundred ulp of the largest entry (measured: 3e-16 relative at N = 100); the
tolerance, 1e-12 relative, leaves three orders of magnitude, and still fails on any wrong sign, row,
column, scale or missing block (those are O(1) relative errors).
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from integrators.variational import VariationalIntegrator
from problems import ur5_waypoints
from problems.spec import initial_guess, transcribe
from solvers.nlp import Fatrop, Ipopt, NLPRun, build_nlp
from solvers.nlp_derivatives import StageDerivativeCallbacks

RTOL = 1e-12
LIMITED = dict(velocity_weight=0.0, T=1.0, waypoint_times=(0.3, 0.7), limits=("effort", "velocity", "position"))
CASES = {
    "euler": (SemiImplicitEuler(), {}, False),
    "variational": (VariationalIntegrator(), {}, False),
    "variational_lifted": (VariationalIntegrator(), {}, True),  # FATROP's layout (gap rows x_{k+1} − w_k)
    "euler_limited": (SemiImplicitEuler(), LIMITED, False),  # box rows, lbg < ubg
}


def _close(a, b) -> bool:
    a, b = np.asarray(ca.densify(a)), np.asarray(ca.densify(b))
    return float(np.max(np.abs(a - b))) <= RTOL * max(1.0, float(np.max(np.abs(b))))


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    integrator, kw, lift = CASES[request.param]
    spec = ur5_waypoints.build(seed=3, **kw)
    ocp = transcribe(spec, integrator, 0.1)
    nlp = build_nlp(ocp, lift=lift)
    rng = np.random.default_rng(0)
    xs0, us0 = initial_guess(spec, ocp)
    w = nlp.pack(xs0, us0) + 0.05 * rng.standard_normal(nlp.w.numel())  # off the guess: every term nonzero
    lam = rng.standard_normal(nlp.g.numel())
    return ocp, nlp, StageDerivativeCallbacks(ocp, nlp), w, lam


def test_gradient_of_the_objective(case):
    ocp, nlp, cb, w, _ = case
    ref = ca.Function("ref", [nlp.w], [nlp.f, ca.gradient(nlp.f, nlp.w)])(w)
    got = cb.grad_f(w, [])
    assert _close(got[0], ref[0]) and _close(got[1], ref[1])


def test_constraints_and_their_jacobian(case):
    ocp, nlp, cb, w, _ = case
    ref_g, ref_J = ca.Function("ref", [nlp.w], [nlp.g, ca.jacobian(nlp.g, nlp.w)])(w)
    g, J = cb.jac_g(w, [])
    assert J.shape == ref_J.shape
    assert _close(g, ref_g) and _close(J, ref_J)  # dense comparison: an entry outside the pattern counts too


@pytest.mark.parametrize("sigma", [1.0, 0.0, 2.5])  # 0: IPOPT's restoration phase
def test_hessian_of_the_lagrangian(case, sigma):
    ocp, nlp, cb, w, lam = case
    lagrangian = sigma * nlp.f + ca.dot(ca.DM(lam), nlp.g)
    ref = ca.Function("ref", [nlp.w], [ca.triu(ca.hessian(lagrangian, nlp.w)[0])])(w)
    got = cb.hess_lag(w, [], sigma, lam)
    assert got.sparsity().is_triu()
    assert _close(got, ref)


def test_ipopt_same_solution_either_way():
    """Same IPOPT on the same NLP, derivatives from CasADi's AD or from the stage functions: the
    solutions agree to the solver's tolerance (the iterates differ by round-off only)."""
    spec = ur5_waypoints.build(seed=1)
    ocp = transcribe(spec, SemiImplicitEuler(), 0.1)
    xs0, us0 = initial_guess(spec, ocp)
    res = {d: NLPRun(ocp, xs0, us0, "ipopt", derivatives=d) for d in ("casadi", "stage")}
    for job in res.values():
        job.run()
    a, b = (job.result() for job in res.values())
    assert a.status == b.status == "converged"
    # IPOPT's tol = 1e-8 on the scaled KKT error; the trajectories are O(1) and well conditioned here
    assert np.max(np.abs(a.xs - b.xs)) <= 1e-6 and np.max(np.abs(a.us - b.us)) <= 1e-6


def test_derivatives_option_is_checked():
    with pytest.raises(ValueError, match="solver.derivatives"):
        Ipopt(derivatives="finite_differences")
    spec = ur5_waypoints.build(seed=0)
    solver = Fatrop(derivatives="stage")
    with pytest.raises(ValueError, match="solver.derivatives.*fatrop"):
        solver.prepare(solver.problem(spec, SemiImplicitEuler(), 0.1))
