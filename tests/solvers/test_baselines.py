"""The peer solvers: Crocoddyl FDDP (penalties), mim-solvers CSQP, IPOPT and FATROP.

(a) the native Crocoddyl problem compiled from the terms *is* the transcription:
    same total cost (penalty and constraint forms) and same discrete dynamics;
(b) where the problems coincide, the solvers reach the same optimum as each other
    and as IDDP (UR5 waypoints, seed 1, dt = 0.1, N = 10: every solver lands in the
    same local minimum from the shared guess);
(c) the returned trajectories have the OCP's layout, so the harness can re-score them.
"""
from __future__ import annotations

import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from integrators.rk4 import RK4
from problems import acrobot, ur5_waypoints
from problems.spec import initial_guess, transcribe
from problems.terms import Term
from solvers.crocoddyl_fddp import CrocoddylFDDP
from solvers.crocoddyl_problem import build_problem, compile_term
from solvers.base import UnsupportedProblem
from solvers.csqp import CSQP
from solvers.iddp import IDDP
from solvers.nlp import Fatrop, Ipopt, solve_nlp

DT = 0.1
SEED = 1
INTEGRATORS = {"euler": SemiImplicitEuler(), "rk4": RK4()}
SPECS = {
    "ur5": lambda: ur5_waypoints.build(seed=SEED),  # GravityCompensatedEffort, JointVelocity, FramePosition
    "ur5_ee_torque": lambda: ur5_waypoints.build(seed=SEED, terminal_rest="ee_velocity", effort="torque"),
    "acrobot": lambda: acrobot.build(),  # underactuated (custom actuation), ConfigurationTarget
}


def _random_trajectory(spec, N, rng, scale=0.3):
    nx, nu = spec.x0.size, spec.robot.nu
    xs = spec.x0 + scale * rng.standard_normal((N + 1, nx))
    xs[0] = spec.x0
    us = spec.robot.gravity_compensation(spec.q0) + rng.standard_normal((N, nu))
    return xs, us


def _close(a, b, rel):
    return abs(a - b) <= rel * max(1.0, abs(b))


# -- (a) the compiled Crocoddyl problem equals the transcription ------------------------------
@pytest.mark.parametrize("problem, integrator", [("ur5", "euler"), ("ur5", "rk4"), ("ur5_ee_torque", "euler"),
                                                  ("acrobot", "euler"), ("acrobot", "rk4")])
def test_crocoddyl_problem_matches_transcription(problem, integrator):
    spec, integ = SPECS[problem](), INTEGRATORS[integrator]
    pen = transcribe(spec, integ, DT, hard_as_penalty=True, penalty_weight=600.0)
    croc = build_problem(spec, integrator, DT, penalty_weight=600.0)
    step = integ.step(spec.robot, spec, DT)
    rng = np.random.default_rng(0)
    for _ in range(2):
        xs, us = _random_trajectory(spec, pen.N, rng)
        total = croc.calc(list(xs), list(us))
        expected = pen.values(xs, us).total_cost
        assert _close(total, expected, 1e-8), (total, expected)
        for t, d in enumerate(croc.runningDatas):
            phi = np.asarray(step(xs[t], us[t])).ravel()
            assert np.max(np.abs(d.xnext - phi)) <= 1e-8 * max(1.0, np.max(np.abs(phi))), t


def test_crocoddyl_constraint_form_matches_transcription():
    """CSQP's problem: soft terms as costs, hard terms as 0 ≤ r ≤ 0 rows equal to the OCP's."""
    spec = SPECS["ur5"]()
    ocp = transcribe(spec, INTEGRATORS["euler"], DT)
    croc = build_problem(spec, "euler", DT, hard_as="constraint")
    xs, us = _random_trajectory(spec, ocp.N, np.random.default_rng(1))
    total = croc.calc(list(xs), list(us))
    v = ocp.values(xs, us)
    assert _close(total, v.total_cost, 1e-10)

    def bounded(model, data):
        rows = np.isfinite(model.g_lb)
        assert np.all(model.g_lb[rows] == 0) and np.all(model.g_ub[rows] == 0)
        return np.asarray(data.g)[rows]

    labels = np.array(ocp.constraint_labels)
    for t, (m, d) in enumerate(zip(croc.runningModels, croc.runningDatas)):
        active = [lab for lab in dict.fromkeys(labels[ocp.n_dynamics:]) if np.any(v.c[t, labels == lab] != 0)]
        expected = np.concatenate([v.c[t, labels == lab] for lab in sorted(active)]) if active else np.zeros(0)
        np.testing.assert_allclose(bounded(m, d), expected, atol=1e-10)
    tl = np.array(ocp.terminal_labels)
    expected_T = np.concatenate([v.cT[tl == lab] for lab in sorted(set(tl))])  # Crocoddyl orders by name
    np.testing.assert_allclose(bounded(croc.terminalModel, croc.terminalData), expected_T, atol=1e-10)


def test_unsupported_term_is_named():
    class Bogus(Term):
        def residual(self, robot, q, v, u, target):
            return q[:1]

    spec = SPECS["ur5"]()
    spec.terms.append(Bogus("bogus_term", times=[spec.T]))
    with pytest.raises(UnsupportedProblem, match="bogus_term.*Bogus"):
        build_problem(spec, "euler", DT)
    with pytest.raises(UnsupportedProblem, match="Bogus"):
        compile_term(spec.terms[-1], spec.robot, None, spec.robot.nu)


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="variant"):
        CrocoddylFDDP(variant="ilqr")
    with pytest.raises(ValueError, match="unknown crocoddyl_fddp option"):
        CrocoddylFDDP(max_iters=3)
    with pytest.raises(ValueError, match="unknown csqp option"):
        CSQP(tol=1e-3)
    with pytest.raises(ValueError, match="graph"):
        Ipopt(graph="jit")
    with pytest.raises(ValueError, match="supports integrator"):
        CSQP().check_integrator(RK4())


# -- (b) same optimum -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ur5_solutions():
    spec = SPECS["ur5"]()
    euler = INTEGRATORS["euler"]
    out = {"spec": spec, "ocp": transcribe(spec, euler, DT)}
    # uncompiled (no build in the unit tests); the compiled paths: tests/solvers/test_nlp_derivatives.py
    for solver in (IDDP(compile=False), Ipopt(compile=False), Fatrop(compile=False, derivatives="casadi"), CSQP(),
                   CrocoddylFDDP()):
        out[solver.name] = solver.solve_problem(spec, euler, DT)
    return out


@pytest.mark.parametrize("name, ref, traj_tol", [("ipopt", "iddp", 1e-5), ("fatrop", "ipopt", 1e-5),
                                                 ("csqp", "ipopt", 1e-4)])
def test_hard_constraint_solvers_agree(ur5_solutions, name, ref, traj_tol):
    ocp = ur5_solutions["ocp"]
    a, b = ur5_solutions[name], ur5_solutions[ref]
    assert a.status == "converged" and b.status == "converged", (a.status, a.message, b.status, b.message)
    # two solvers' solutions of one problem, each stopped at its own tolerance (primal 1e-8, dual
    # ~1e-6): they agree to the stopping tolerances times the sensitivity of the optimum, not to
    # round-off (cost: first order in the dual tolerance, 1e-6 relative); no BLAS kernel comes near
    ca_, cb = ocp.values(a.xs, a.us).total_cost, ocp.values(b.xs, b.us).total_cost
    assert abs(ca_ - cb) <= 1e-6 * abs(cb), (ca_, cb)
    assert np.max(np.abs(a.xs - b.xs)) <= traj_tol
    assert np.max(np.abs(a.us - b.us)) <= 10 * traj_tol


def test_crocoddyl_fddp_reaches_the_penalty_optimum(ur5_solutions):
    """FDDP on the native problem = IPOPT on ``transcribe(hard_as_penalty=True)`` (same guess)."""
    spec, fddp = ur5_solutions["spec"], ur5_solutions["crocoddyl_fddp"]
    pen = transcribe(spec, INTEGRATORS["euler"], DT, hard_as_penalty=True, penalty_weight=600.0)
    ref = solve_nlp(pen, *initial_guess(spec, pen), "ipopt")
    assert fddp.status == "converged" and ref.status == "converged"
    cf, cr = pen.values(fddp.xs, fddp.us).total_cost, pen.values(ref.xs, ref.us).total_cost
    assert abs(cf - cr) <= 1e-8 * abs(cr), (cf, cr)
    assert np.max(np.abs(fddp.xs - ref.xs)) <= 1e-3
    # a penalty solution misses the waypoints by a visible margin (the paper's point)
    v = ur5_solutions["ocp"].values(fddp.xs, fddp.us)
    assert 1e-4 < np.max(np.abs(v.cT)) < 0.1


# -- (c) layout ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["iddp", "ipopt", "fatrop", "csqp", "crocoddyl_fddp"])
def test_result_layout(ur5_solutions, name):
    ocp, r = ur5_solutions["ocp"], ur5_solutions[name]
    N, nx, nu, ndx = ocp.N, ocp.space.nx, ocp.nu, ocp.space.ndx
    assert r.xs.shape == (N + 1, nx) and r.us.shape == (N, nu)
    np.testing.assert_allclose(r.xs[0], ocp.x0, atol=1e-8)
    assert r.trace and all(k in r.trace[-1] for k in ("primal_residual", "dual_residual", "mu", "alpha"))
    assert r.iterations > 0 and r.solver == name
    if name in ("csqp", "crocoddyl_fddp"):
        assert r.K.shape == (N, nu, ndx)
    if name in ("ipopt", "fatrop"):
        assert r.lams.shape == (N, ocp.nc) and r.lamT.shape == (ocp.nT,)
    v = ocp.values(r.xs, r.us)
    assert np.max(np.abs(v.c[:, :ocp.n_dynamics])) < 1e-6  # dynamics closed (penalty solvers too)


@pytest.mark.parametrize("problem, integrator, variant", [("acrobot", "euler", "fddp"), ("ur5", "euler", "ddp"),
                                                          ("ur5", "rk4", "fddp")])
def test_crocoddyl_variants_solve(problem, integrator, variant):
    """Custom actuation (acrobot), SolverDDP, and RK4 with the node cost converge."""
    spec, integ = SPECS[problem](), INTEGRATORS[integrator]
    r = CrocoddylFDDP(variant=variant).solve_problem(spec, integ, DT)
    assert r.status == "converged", (r.status, r.message)
    ocp = transcribe(spec, integ, DT)
    assert r.xs.shape == (ocp.N + 1, ocp.space.nx) and r.us.shape == (ocp.N, ocp.nu)
    v = ocp.values(r.xs, r.us)
    assert np.max(np.abs(v.c[:, :ocp.n_dynamics])) < 1e-6
    assert np.max(np.abs(v.cT)) < 0.1  # penalized terminal terms, roughly met


def test_non_finite_trajectory_is_a_divergence_for_every_solver():
    from solvers.result import Result

    xs, us = np.zeros((3, 2)), np.zeros((2, 1))
    xs[1, 0] = np.nan
    r = Result("converged", xs, us, iterations=4, message="stopped by th_stop")
    assert r.status == "diverged" and r.message == "non-finite trajectory; stopped by th_stop"
    assert not r.solver_converged
    assert Result("error", xs, us, iterations=0).status == "error"  # an error stays an error
    assert Result("max_iter", np.zeros((3, 2)), us, iterations=9).status == "max_iter"
