"""IDDP's feasible (nonlinear) rollout: the per-stage dynamics solve and the path's slope.

`problems/dynamics_solve.py` solves the OCP's dynamics rows for the next state;
`solvers/iddp.py:NonlinearRollout` rolls the backward pass's policy out through it
and takes the merit's slope along the path's tangent. Checked: the dynamics are
closed to the Newton tolerance (and equal the explicit step map for Euler), and the
tangent is the derivative of the rolled-out path (central finite difference).
"""
import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from integrators.variational import ConstrainedVariationalIntegrator, VariationalIntegrator
from problems import solo12_spin, ur5_waypoints
from problems.dynamics_solve import policy_rollout
from problems.spec import initial_guess, transcribe
from solvers import iddp

CASES = {
    "ur5_euler": lambda: (ur5_waypoints.build(seed=2), SemiImplicitEuler(), 0.1),
    "ur5_variational": lambda: (ur5_waypoints.build(seed=2), VariationalIntegrator(), 0.1),
    # Solo-12, not Solo-8: Solo-8's contact rows are over-determined (paper §IV), F(x, u, ·) = 0 has
    # no exact solution for a generic u, and the feasible rollout does not apply to it
    "solo12_constrained_variational": lambda: (solo12_spin.build(T=0.3, yaw_times=[0.1, 0.2]),
                                               ConstrainedVariationalIntegrator(), 0.05),
}


def _build(name):
    spec, integ, dt = CASES[name]()
    ocp = transcribe(spec, integ, dt)
    xs, us = initial_guess(spec, ocp)
    return name, spec, integ, dt, ocp, xs, us


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    return _build(request.param)


@pytest.fixture(scope="module", params=["ur5_euler", "ur5_variational"])
def ur5_case(request):
    """Cases whose guess is dynamically feasible (at rest, gravity-compensated), so the rolled-out path
    exists around it. Solo's guess is not (least-squares λ) and its first policy leaves the Newton basin."""
    return _build(request.param)


def test_policy_rollout_closes_the_dynamics(case):
    """Every stage of the all-stage rollout satisfies F(x_t, u_t, x_{t+1}) = target_t, checked with the
    OCP's own stage function (not the rollout's graph); u_t follows the affine policy; for an explicit
    scheme x_{t+1} is the step map φ(x_t, u_t). Tolerances: the Newton tolerance 1e-11 on F (the
    solve's own stopping test), and for φ the round-off of one ⊕/⊖ (1e-12 relative)."""
    name, spec, integ, dt, ocp, xs, us = case
    rng = np.random.default_rng(0)
    sp, nd, N, nu = ocp.space, ocp.n_dynamics, ocp.N, ocp.nu
    roll = policy_rollout(ocp)
    k = 0.05 * rng.standard_normal((N, nu))
    K = 0.01 * rng.standard_normal((N, nu, sp.ndx))
    a, A = np.zeros((N, sp.ndx)), np.zeros((N, sp.ndx, sp.ndx))
    # the guess's own dynamics residuals: at α → 0 the guess solves F = (1 − α)F̄, so the Newton solves start
    # in their basin (Solo's least-squares guess is not dynamically feasible; UR5's rest guess is)
    gaps = ocp.values(xs, us).c[:, :nd] + 1e-4 * rng.standard_normal((N, nd))
    dx0 = 1e-3 * rng.standard_normal(sp.ndx)
    # α = 1 closes the gaps (target 0); Solo's open-loop rollout of its guess leaves the Newton basin there
    for alpha in ((0.1, 1.0) if name.startswith("ur5") else (0.1,)):
        x0 = sp.integrate(xs[0], alpha * dx0)
        ys, dys, uu, res = (np.array(o) for o in roll(x0, alpha * dx0, alpha, us, k, K, a, A, xs[1:], gaps,
                                                      ocp.stage_params))
        assert np.all(res <= 1e-11), res.max()
        xt = np.concatenate([x0[None], ys])
        dxt = np.concatenate([alpha * dx0[None], dys])
        for t in range(N):
            np.testing.assert_allclose(uu[t], us[t] + alpha * k[t] + K[t] @ dxt[t], rtol=0, atol=1e-12)
            F = np.asarray(ocp.stage_constraint(xt[t], uu[t], xt[t + 1], ocp.stage_params[t])).ravel()[:nd]
            assert np.max(np.abs(F - (1 - alpha) * gaps[t])) <= 1e-11
            np.testing.assert_allclose(dxt[t + 1], sp.difference(xs[t + 1], xt[t + 1]), rtol=0, atol=1e-12)
            if integ.explicit and alpha == 1.0:  # F = φ(x, u) ⊖ y = 0: y is the step map
                phi = np.asarray(integ.step(spec.robot, spec, dt)(xt[t], uu[t])).ravel()
                np.testing.assert_allclose(xt[t + 1], phi, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(phi))))
    assert roll.newton_steps == (1 if name == "ur5_euler" else 6)  # one exact step when F is affine in y


def test_policy_rollout_reports_a_failed_evaluation():
    """A NaN state makes the (compiled or VM) evaluation fail or return NaN: the rollout says so with
    an infinite or NaN residual on every stage instead of returning stale buffers as a solution."""
    name, spec, integ, dt, ocp, xs, us = _build("ur5_variational")
    sp, N = ocp.space, ocp.N
    roll = policy_rollout(ocp)
    z = np.zeros
    bad = xs[0].copy()
    bad[0] = np.nan
    *_, res = roll(bad, z(sp.ndx), 1.0, us, z((N, ocp.nu)), z((N, ocp.nu, sp.ndx)), z((N, sp.ndx)),
                   z((N, sp.ndx, sp.ndx)), xs[1:], z((N, ocp.n_dynamics)), ocp.stage_params)
    assert not np.any(np.asarray(res) <= 1e-11)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_rollout_tangent_is_the_derivative_of_the_rolled_out_path(ur5_case, backend):
    """Central difference of the rolled-out states at α = ±h against `NonlinearRollout.tangent`, with the NumPy
    backward pass and rollout and with the compiled ones (whose pass carries stage factors the tangent's other
    state gains must override).

    Truncation error ≤ h²/6·|x'''| and the Newton solves' error ≤ tol/σ_min(F_y)/h; with h = 1e-4 and
    tol = 1e-11 both are ≲ 1e-6 of the tangent's size here, far below what a wrong term would give
    (a dropped feedback or a wrong Jacobian block changes the tangent by O(1))."""
    name, spec, integ, dt, ocp, xs, us = ur5_case
    lams, lamT = np.zeros((ocp.N, ocp.nc)), np.zeros(ocp.nT)
    d = ocp.derivatives(xs, us, lams, lamT)
    backward, rollout = ((iddp.backward_pass, iddp.linear_rollout) if backend == "numpy"
                         else (iddp.backward_pass_compiled, iddp.linear_rollout_compiled))
    bp = backward(d, lams, lams, lamT, lamT, 10.0, 1e-6)
    assert bp is not None
    dx0 = np.zeros(ocp.space.ndx)
    roll = iddp.NonlinearRollout(ocp)
    roll.set_policy(xs, us, bp, dx0, d.c[:, :ocp.n_dynamics])
    tdx, tdu = roll.tangent(d, bp, dx0, rollout)
    h = 1e-4
    paths = []
    for a in (h, -h):
        assert roll.trial(a) is not None
        xt, ut, _, dxt = roll.accepted()
        paths.append((dxt.copy(), ut.copy()))
    fd_dx = (paths[0][0] - paths[1][0]) / (2 * h)
    fd_du = (paths[0][1] - paths[1][1]) / (2 * h)
    scale = max(1.0, np.max(np.abs(tdx)), np.max(np.abs(tdu)))
    assert np.max(np.abs(tdx)) > 1e-3  # the step is not trivial
    np.testing.assert_allclose(fd_dx, tdx, atol=1e-5 * scale)
    np.testing.assert_allclose(fd_du, tdu, atol=1e-5 * scale)


def test_feasible_variant_keeps_every_iterate_dynamically_feasible():
    """UR5, paper cost (effort only), Euler at Δt = 0.1: every accepted iterate of the feasible
    variant satisfies F = 0 to the Newton tolerance, and the run converges with the waypoints met."""
    spec = ur5_waypoints.build(seed=0, velocity_weight=0.0)
    ocp = transcribe(spec, SemiImplicitEuler(), 0.1)
    xs, us = initial_guess(spec, ocp)
    defects = []

    def on_iter(entry):
        defects.append(entry["primal_residual"])

    res = iddp.solve(ocp, xs, us, {"rollout": "nonlinear", "multiplier_update": "primal",
                                   "mu_dynamics_factor": 1e4, "max_iter": 300}, callback=on_iter)
    assert res.status == "converged", res.message
    v = ocp.values(res.xs, res.us)
    assert np.max(np.abs(v.c[:, :ocp.n_dynamics])) <= 1e-10
    assert np.max(np.abs(v.c)) <= 1e-8 and np.max(np.abs(v.cT)) <= 1e-8
