"""The NLP's functions from the stage functions (`solvers.nlp_derivatives`: IPOPT's callbacks, FATROP's
library) against CasADi's own algorithmic differentiation of the same NLP graph (`build_nlp`), the
exact reference.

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
from problems import acrobot, ur5_waypoints
from problems.spec import initial_guess, transcribe
from solvers.nlp import Fatrop, Ipopt, NLPRun, build_nlp
from solvers.nlp_derivatives import NLPFunctions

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
    return ocp, nlp, NLPFunctions(ocp, nlp), w, lam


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


@pytest.mark.parametrize("sigma", [1.0, 0.0])
def test_fatrop_signatures(case, sigma):
    """FATROP asks for ∇f alone and for (∇_x L, the whole ∇²L)."""
    ocp, nlp, cb, w, lam = case
    lagrangian = sigma * nlp.f + ca.dot(ca.DM(lam), nlp.g)
    H, grad = ca.hessian(lagrangian, nlp.w)
    ref_gl, ref_H = ca.Function("ref", [nlp.w], [grad, H])(w)
    grad_f, hess_l = cb.functions("fatrop")[3:6:2]
    gl, Hf = hess_l(w, [], sigma, lam)
    assert _close(gl, ref_gl) and _close(Hf, ref_H)
    assert _close(grad_f(w, []), cb.grad_f(w, [])[1])


def test_parametric_functions_equal_the_constant_ones(case):
    """With the stage parameters, terminal parameters and x̄₀ as the input p, every function gives the
    same numbers at p = parameters() (the library of a task structure serves every seed)."""
    ocp, nlp, cb, w, lam = case
    par = NLPFunctions(ocp, nlp, parametric=True)
    p = par.parameters()
    assert p.size == ocp.stage_params.size + len(ocp.terminal_params) + ocp.x0.size
    for a, b in zip(cb.functions("ipopt"), par.functions("ipopt")):
        args = [w, []] if a.n_in() == 2 else [w, [], 0.5, lam]
        got = b(*([w, p] if b.n_in() == 2 else [w, p, 0.5, lam]))
        ref = a(*args)
        ref, got = (ref if isinstance(ref, (list, tuple)) else [ref]), (got if isinstance(got, (list, tuple)) else [got])
        for r, g in zip(ref[:3], got[:3]):  # nlp_grad's ∇_p output is NaN by design
            assert _close(g, r), a.name()


@pytest.mark.parametrize("plugin", ["ipopt", "fatrop"])
@pytest.mark.parametrize("integrator", [SemiImplicitEuler(), VariationalIntegrator()], ids=["euler", "variational"])
def test_library_solves_as_casadi(plugin, integrator, tmp_path):
    """The compiled library (acrobot: a small build) and CasADi's own derivatives: same solution."""
    spec = acrobot.build()
    ocp = transcribe(spec, integrator, 0.05, compile=True, cache_dir=str(tmp_path))
    xs0, us0 = initial_guess(spec, ocp)
    lift = plugin == "fatrop" and ocp.explicit_step is None
    jobs = [NLPRun(ocp, xs0, us0, plugin, lift=lift, derivatives=d, cache_dir=str(tmp_path)) for d in ("casadi", "library")]
    for job in jobs:
        job.run()
    a, b = (job.result() for job in jobs)
    assert a.status == b.status == "converged", (a.message, b.message)
    assert np.max(np.abs(a.xs - b.xs)) <= 1e-6 and np.max(np.abs(a.us - b.us)) <= 1e-5
    assert sorted(p.name.rsplit("_", 1)[0] for p in tmp_path.glob("nlp_*.so")) == [f"nlp_{plugin}"]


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
    solver = Fatrop(derivatives="stage", compile=False)
    with pytest.raises(ValueError, match="solver.derivatives.*fatrop"):
        solver.prepare(solver.problem(spec, SemiImplicitEuler(), 0.1))
    with pytest.raises(ValueError, match="solver.compile=true"):
        Ipopt(derivatives="library", compile=False).prepare(solver.problem(spec, SemiImplicitEuler(), 0.1))


def test_library_identity():
    """One library per task structure, horizon, layout and plug-in; seeds share it (parametric)."""
    def fns(seed, dt, lift=False, parametric=True):
        ocp = transcribe(ur5_waypoints.build(seed=seed), SemiImplicitEuler(), dt)
        return NLPFunctions(ocp, build_nlp(ocp, lift=lift), parametric=parametric)

    a, b = fns(0, 0.1), fns(4, 0.1)
    assert a.identity("fatrop") == b.identity("fatrop")
    assert len({a.identity("fatrop"), a.identity("ipopt"), fns(0, 0.05).identity("fatrop"),
                fns(0, 0.1, lift=True).identity("fatrop")}) == 4
    # constants in the functions: the seed's numbers are part of the identity
    assert fns(0, 0.1, parametric=False).identity("ipopt") != fns(4, 0.1, parametric=False).identity("ipopt")
