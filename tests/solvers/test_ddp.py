"""Our penalty-based DDP / FDDP (solvers/ddp.py) against Crocoddyl, closed-form LQ solutions
and the Newton simulator.

(a) Crocoddyl cross-check. With the default cost-Hessian model (``hessian="residual"``:
    Gauss–Newton on the cost residuals, which is Crocoddyl's) our solver and Crocoddyl's
    ``SolverFDDP`` / ``SolverDDP`` on the native problem of `solvers.crocoddyl_problem.build_problem`
    (RK4 with ``rk4_cost: node``) take the same steps with the same regularization schedule:
    the first five iterates agree to 1e-8 in cost, trajectory, step length and ρ, from the
    shared guess and from an infeasible one (gaps open), and a full solve ends at the same
    point after the same number of iterations.
(b) With ``hessian="cost"`` (the OCP's exact ``ℓ''``) the paths differ *by construction*: the
    exact Hessian of the waypoint penalties ``w_g‖p(q) − p̄‖²`` carries the residual-curvature
    term ``2w_g Σ r_i ∇²p_i`` that Crocoddyl's ``R_xᵀR_x`` drops, so ``Q_uu`` differs (and can
    be indefinite, raising ρ early); the solvers only share the optimum.
(c) LQ without constraints: DDP is exact in one step up to ρ = reg_min, converged in two.
(d) The Newton rollout of the variational integrator reproduces `integrators.simulate`, and a
    failed Newton solve is counted and rejects the trial step.
"""
from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from integrators.rk4 import RK4
from integrators.simulate import simulate
from integrators.variational import VariationalIntegrator
from problems import acrobot, ur5_waypoints
from problems.lq import lq_ocp, random_lq, solve_lq_kkt
from problems.spec import initial_guess, transcribe
from solvers import ddp
from solvers.crocoddyl_problem import build_problem

DT = 0.05
W_G = 600.0
INTEGRATORS = {"euler": SemiImplicitEuler(), "rk4": RK4(), "variational": VariationalIntegrator()}


@lru_cache(maxsize=None)
def spec_of(seed: int, terminal_rest: str = "joint_velocity"):
    return ur5_waypoints.build(seed=seed, terminal_rest=terminal_rest)


@lru_cache(maxsize=None)
def setup(seed: int, integrator: str, dt: float = DT):
    """(spec, penalty OCP, residual GN model, dynamics) — built once per test session."""
    spec, integ = spec_of(seed), INTEGRATORS[integrator]
    ocp = transcribe(spec, integ, dt, hard_as_penalty=True, penalty_weight=W_G)
    gn = ddp.ResidualGaussNewton(spec, ocp, dt, W_G)
    return spec, ocp, gn, ddp.DDP().dynamics(ocp)


def perturbed_guess(ocp, spec, scale=0.05, seed=0):
    xs, us = initial_guess(spec, ocp)
    rng = np.random.default_rng(seed)
    xs = xs + scale * rng.standard_normal(xs.shape)
    xs[0] = ocp.x0
    return xs, us


def crocoddyl_iterates(problem, xs0, us0, n, variant="fddp", reg_init=None):
    """Crocoddyl's iterates (cost, xs, us, step length, ρ) after each of its first ``n`` iterations."""
    import crocoddyl

    solver = {"fddp": crocoddyl.SolverFDDP, "ddp": crocoddyl.SolverDDP}[variant](problem)
    log = []

    class Log(crocoddyl.CallbackAbstract):
        def __init__(self):
            crocoddyl.CallbackAbstract.__init__(self)

        def __call__(self, s):
            log.append((float(s.cost), np.array(s.xs), np.array(s.us), float(s.stepLength), float(s.preg)))

    solver.setCallbacks([Log()])
    solver.solve(list(xs0), list(us0), n, False, *([] if reg_init is None else [reg_init]))
    return log


def our_iterates(ocp, gn, dynamics, xs0, us0, n, **options):
    """Our iterates after 1..n iterations (each from scratch: the solver is deterministic)."""
    out = []
    for k in range(1, n + 1):
        r = ddp.solve(ocp, xs0, us0, dynamics, {"max_iter": k, **options}, gn=gn)
        e = r.trace[-1]
        out.append((e["cost"], r.xs, r.us, e["alpha"], e["reg"]))
        if r.status == "converged":
            break
    return out


def assert_same_iterates(ours, theirs, tol=1e-8):
    assert len(ours) == min(len(theirs), len(ours)) and ours, (len(ours), len(theirs))
    for i, ((c, xs, us, a, reg), (c2, xs2, us2, a2, reg2)) in enumerate(zip(ours, theirs)):
        assert abs(c - c2) <= tol * max(1.0, abs(c2)), (i, c, c2)
        assert np.max(np.abs(xs - xs2)) <= tol, (i, np.max(np.abs(xs - xs2)))
        assert np.max(np.abs(us - us2)) <= tol * max(1.0, np.max(np.abs(us2))), (i, np.max(np.abs(us - us2)))
        assert a == a2 and reg == pytest.approx(reg2, rel=1e-12), (i, a, a2, reg, reg2)


# -- (a) the same algorithm as Crocoddyl --------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_first_five_fddp_iterates_match_crocoddyl(seed, integrator):
    spec, ocp, gn, dyn = setup(seed, integrator)
    xs0, us0 = initial_guess(spec, ocp)
    theirs = crocoddyl_iterates(build_problem(spec, integrator, DT, penalty_weight=W_G), xs0, us0, 5)
    assert_same_iterates(our_iterates(ocp, gn, dyn, xs0, us0, 5), theirs)


@pytest.mark.parametrize("variant, reg_init", [("fddp", None), ("ddp", None), ("fddp", 1.0)])
def test_iterates_match_crocoddyl_from_an_infeasible_guess(variant, reg_init):
    """Open gaps exercise FDDP's gap-aware backward pass, expected improvement and
    gap-keeping rollout (DDP closes them in its first rollout); ``reg_init = 1`` the
    regularization schedule (ρ falls by 10 per long step)."""
    spec, ocp, gn, dyn = setup(0, "euler")
    xs0, us0 = perturbed_guess(ocp, spec)
    assert np.max(np.abs(ocp.values(xs0, us0).c)) > 0.05
    n = 5 if reg_init is None else 8
    theirs = crocoddyl_iterates(build_problem(spec, "euler", DT, penalty_weight=W_G), xs0, us0, n, variant, reg_init)
    ours = our_iterates(ocp, gn, dyn, xs0, us0, n, variant=variant, reg_init=reg_init)
    assert_same_iterates(ours, theirs)
    if reg_init is not None:
        assert len({it[4] for it in ours}) >= 3  # ρ moved


def test_ddp_variant_matches_crocoddyl_solver_ddp():
    spec, ocp, gn, dyn = setup(1, "euler")
    xs0, us0 = initial_guess(spec, ocp)
    theirs = crocoddyl_iterates(build_problem(spec, "euler", DT, penalty_weight=W_G), xs0, us0, 5, "ddp")
    assert_same_iterates(our_iterates(ocp, gn, dyn, xs0, us0, 5, variant="ddp"), theirs)


def test_full_solve_matches_crocoddyl():
    import crocoddyl

    spec, ocp, gn, dyn = setup(2, "euler")
    xs0, us0 = initial_guess(spec, ocp)
    ours = ddp.solve(ocp, xs0, us0, dyn, {}, gn=gn)
    solver = crocoddyl.SolverFDDP(build_problem(spec, "euler", DT, penalty_weight=W_G))
    assert solver.solve(list(xs0), list(us0), 500, False)
    assert ours.status == "converged" and ours.iterations == solver.iter + 1
    np.testing.assert_allclose(ours.xs, np.array(solver.xs), atol=1e-8)
    np.testing.assert_allclose(ours.us, np.array(solver.us), atol=1e-8)
    np.testing.assert_allclose(ours.K, -np.array(solver.K), atol=1e-6)  # δu = K δx convention
    assert ours.K.shape == (ocp.N, ocp.nu, ocp.space.ndx)


@pytest.mark.parametrize("seed, terminal_rest", [(0, "joint_velocity"), (1, "ee_velocity")])
def test_residual_model_is_the_transcription_and_crocoddyl(seed, terminal_rest):
    """Σ‖R‖² = ℓ at random points (so the model cannot drift from `transcribe`), and 2JᵀJ is
    Crocoddyl's Lxx / Lxu / Luu on its native problem."""
    spec = spec_of(seed, terminal_rest)
    ocp = transcribe(spec, INTEGRATORS["euler"], DT, hard_as_penalty=True, penalty_weight=W_G)
    gn = ddp.ResidualGaussNewton(spec, ocp, DT, W_G)
    croc = build_problem(spec, "euler", DT, penalty_weight=W_G)
    rng = np.random.default_rng(seed)
    xs, us = perturbed_guess(ocp, spec, scale=0.3, seed=seed)
    us = us + rng.standard_normal(us.shape)
    gn.check(ocp, xs, us)
    _, _, G, GT = gn(xs, us)
    croc.calc(list(xs), list(us))
    croc.calcDiff(list(xs), list(us))
    n = ocp.space.ndx
    for t, d in enumerate(croc.runningDatas):
        np.testing.assert_allclose(G[t, :n, :n], d.Lxx, atol=1e-8 * max(1, np.abs(d.Lxx).max()))
        np.testing.assert_allclose(G[t, :n, n:], d.Lxu, atol=1e-8 * max(1, np.abs(d.Lxu).max()))
        np.testing.assert_allclose(G[t, n:, n:], d.Luu, atol=1e-10)
    np.testing.assert_allclose(GT, croc.terminalData.Lxx, atol=1e-8 * np.abs(GT).max())


def test_residual_model_on_an_underactuated_robot():
    spec = acrobot.build()
    ocp = transcribe(spec, INTEGRATORS["euler"], 0.1, hard_as_penalty=True, penalty_weight=W_G)
    gn = ddp.ResidualGaussNewton(spec, ocp, 0.1, W_G)
    xs, us = perturbed_guess(ocp, spec, scale=0.5)
    gn.check(ocp, xs, us + 1.0)


# -- (b) exact cost Hessian: a different path, the same optimum ---------------------------------------
def test_exact_cost_hessian_reaches_crocoddyls_optimum():
    """Seed 1: both models land in the same local minimum (on seed 0 they do not: the exact
    Hessian's first steps, taken at large ρ, lead to another basin)."""
    import crocoddyl

    spec, ocp, gn, dyn = setup(1, "euler")
    xs0, us0 = initial_guess(spec, ocp)
    ours = ddp.solve(ocp, xs0, us0, dyn, {"hessian": "cost", "th_stop": 1e-12})
    solver = crocoddyl.SolverFDDP(build_problem(spec, "euler", DT, penalty_weight=W_G))
    solver.th_stop = 1e-12
    solver.solve(list(xs0), list(us0), 500, False)
    assert ours.status == "converged"
    ref = ocp.values(np.array(solver.xs), np.array(solver.us)).total_cost
    assert abs(ocp.values(ours.xs, ours.us).total_cost - ref) <= 1e-6 * ref
    np.testing.assert_allclose(ours.xs, np.array(solver.xs), atol=1e-6)


# -- (c) linear–quadratic ---------------------------------------------------------------------------
def _lq():
    data = random_lq(seed=3, ng=0, nT=0)
    ocp = lq_ocp(data)
    nx, nu = data.B.shape
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    phi = ca.Function("phi", [x, u], [ca.mtimes(data.A, x) + ca.mtimes(data.B, u)])
    return data, ocp, phi


@pytest.mark.parametrize("variant", ["fddp", "ddp"])
@pytest.mark.parametrize("feasible", [True, False])
def test_lq_is_solved_by_one_riccati_step(variant, feasible):
    data, ocp, phi = _lq()
    xs_ref, us_ref, *_ = solve_lq_kkt(data)
    xs0, us0 = np.tile(ocp.x0, (ocp.N + 1, 1)), np.zeros((ocp.N, ocp.nu))
    if feasible:
        for t in range(ocp.N):
            xs0[t + 1] = data.A @ xs0[t]
    opts = {"hessian": "cost", "variant": variant}
    r = ddp.solve(ocp, xs0, us0, phi, opts)
    assert r.status == "converged" and r.iterations <= 2 and r.trace[0]["alpha"] == 1.0
    np.testing.assert_allclose(r.xs, xs_ref, atol=1e-9)
    np.testing.assert_allclose(r.us, us_ref, atol=1e-9)
    one = ddp.solve(ocp, xs0, us0, phi, {**opts, "max_iter": 1, "reg_min": 0.0})  # no regularization: exact
    np.testing.assert_allclose(one.us, us_ref, atol=1e-10)


def test_backends_agree():
    data, ocp, phi = _lq()
    rng = np.random.default_rng(0)
    xs, us = rng.standard_normal((ocp.N + 1, ocp.space.nx)), rng.standard_normal((ocp.N, ocp.nu))
    lin = ddp.linearize(ocp, xs, us)
    for use_gaps in (True, False):
        ref = ddp.backward_pass(lin, 1e-3, use_gaps)
        fast = ddp.backward_pass_compiled(lin, 1e-3, use_gaps)
        for name in ("k", "K", "Qu", "Quuk", "Vx", "Vxx"):
            np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=1e-12, atol=1e-12)
    p, grad = lin.hx, np.empty_like(lin.lu)  # adjoint recursion, NumPy reference
    for t in range(ocp.N - 1, -1, -1):
        grad[t], p = lin.lu[t] + lin.fu[t].T @ p, lin.lx[t] + lin.fx[t].T @ p
    np.testing.assert_allclose(ddp.reduced_gradient(lin), grad, rtol=1e-12, atol=1e-12)
    lin.Luu[2] = -10 * np.eye(ocp.nu)  # not positive definite: both report the failure
    assert ddp.backward_pass(lin, 1e-9, True) is None and ddp.backward_pass_compiled(lin, 1e-9, True) is None


# -- (d) implicit integrator: the Newton rollout ----------------------------------------------------
def test_newton_rollout_reproduces_simulate():
    spec, ocp, gn, stepper = setup(0, "variational")
    rng = np.random.default_rng(1)
    xs, us = initial_guess(spec, ocp)
    us = us + 2.0 * rng.standard_normal(us.shape)
    roll = ddp.make_rollout(stepper, ocp.space, ocp.N)
    zeros = np.zeros((ocp.N + 1, ocp.space.ndx))
    xs_try, us_try, failed = roll(ocp.x0, xs, us, zeros, np.zeros_like(us), np.zeros((ocp.N, ocp.nu, ocp.space.ndx)))
    sim = simulate(spec.robot, INTEGRATORS["variational"], ocp.x0, us, DT, spec=spec)
    assert not failed and sim.success
    np.testing.assert_allclose(us_try, us)
    np.testing.assert_allclose(xs_try, sim.xs, atol=1e-9)


def test_variational_solve_closes_the_dynamics():
    spec, ocp, gn, stepper = setup(0, "variational")
    r = ddp.solve(ocp, *initial_guess(spec, ocp), stepper, {}, gn=gn)
    assert r.status == "converged", r.message
    sim = simulate(spec.robot, INTEGRATORS["variational"], ocp.x0, r.us, DT, spec=spec)
    np.testing.assert_allclose(r.xs, sim.xs, atol=1e-8)
    assert all("newton_failures" in e for e in r.trace)


def test_newton_failures_reject_steps_and_are_reported():
    spec = spec_of(0)
    solver = ddp.DDP(newton_max_iter=0, newton_tol=1e-300, max_iter=30, compile=False)
    r = solver.solve_problem(spec, INTEGRATORS["variational"], 0.1)
    assert r.status == "diverged" and "regularization reached" in r.message
    assert "Newton rollout failed in" in r.message
    assert r.trace and all(e["newton_failures"] == 10 and e["alpha"] == 0.0 for e in r.trace)
    np.testing.assert_allclose(r.xs, initial_guess(spec, transcribe(spec, INTEGRATORS["variational"], 0.1))[0])


# -- plug-in --------------------------------------------------------------------------------------------
def test_plugin_layout_and_trace():
    spec = spec_of(1)
    r = ddp.DDP(compile=False).solve_problem(spec, INTEGRATORS["euler"], 0.1)
    ocp = transcribe(spec, INTEGRATORS["euler"], 0.1)
    assert r.status == "converged" and r.solver == "ddp" and r.iterations == len(r.trace) > 0
    assert r.xs.shape == (ocp.N + 1, ocp.space.nx) and r.us.shape == (ocp.N, ocp.nu)
    assert r.K.shape == (ocp.N, ocp.nu, ocp.space.ndx)
    keys = ("cost", "primal_residual", "dual_residual", "grad_u", "mu", "alpha", "reg", "newton_failures")
    assert all(k in e for e in r.trace for k in keys)
    assert r.trace[-1]["dual_residual"] < 1e-9
    assert np.max(np.abs(ocp.values(r.xs, r.us).c[:, :ocp.n_dynamics])) < 1e-10


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="unknown ddp option"):
        ddp.DDP(max_iters=3)
    with pytest.raises(ValueError, match="variant"):
        ddp.DDP(variant="ilqr")
    with pytest.raises(ValueError, match="hessian"):
        ddp.DDP(hessian="exact")
    with pytest.raises(ValueError, match="penalty_weight"):
        ddp.DDP(penalty_weight=0)
    data, ocp, phi = _lq()
    xs, us = np.tile(ocp.x0, (ocp.N + 1, 1)), np.zeros((ocp.N, ocp.nu))
    with pytest.raises(ValueError, match="residual"):
        ddp.solve(ocp, xs, us, phi, {})  # the default Hessian model needs the spec
    with pytest.raises(ValueError, match="hard_as_penalty"):
        ddp.solve(lq_ocp(random_lq(seed=0)), xs, us, phi, {"hessian": "cost"})  # constrained LQ


def test_config_file_instantiates_the_plugin():
    from pathlib import Path

    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    root = Path(__file__).resolve().parents[2] / "configs"
    solver = instantiate(OmegaConf.load(root / "solver" / "ddp.yaml"))
    assert isinstance(solver, ddp.DDP) and solver.opt == ddp.DDPOptions()
    for integrator in ("euler", "rk4", "variational"):
        text = (root / "method" / f"ddp_{integrator}.yaml").read_text()
        assert "override /solver: ddp" in text and f"override /integrator: {integrator}" in text
