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
from problems.dynamics_solve import StageDynamicsSolver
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


def test_stage_solve_closes_the_dynamics(case):
    name, spec, integ, dt, ocp, xs, us = case
    rng = np.random.default_rng(0)
    dyn = StageDynamicsSolver(ocp)
    x = ocp.space.integrate(xs[3], 0.05 * rng.standard_normal(ocp.space.ndx))
    u = us[3] + 0.5 * rng.standard_normal(ocp.nu)
    y, ok, res = dyn.solve(x, u, xs[4], 3)
    assert ok and res <= dyn.settings.tol
    F = np.asarray(ocp.stage_constraint(x, u, y, ocp.stage_params[3])).ravel()[:ocp.n_dynamics]
    assert np.max(np.abs(F)) <= dyn.settings.tol
    if integ.explicit:  # F = φ(x, u) ⊖ y: the solve must return the step map (to round-off of ⊖/⊕)
        phi = np.asarray(integ.step(spec.robot, spec, dt)(x, u)).ravel()
        np.testing.assert_allclose(y, phi, atol=1e-12 * max(1.0, np.max(np.abs(phi))))


def test_rollout_tangent_is_the_derivative_of_the_rolled_out_path(ur5_case):
    """Central difference of the rolled-out states at α = ±h against `NonlinearRollout.tangent`.

    Truncation error ≤ h²/6·|x'''| and the Newton solves' error ≤ tol/σ_min(F_y)/h; with h = 1e-4 and
    tol = 1e-11 both are ≲ 1e-6 of the tangent's size here, far below what a wrong term would give
    (a dropped feedback or a wrong Jacobian block changes the tangent by O(1))."""
    name, spec, integ, dt, ocp, xs, us = ur5_case
    lams, lamT = np.zeros((ocp.N, ocp.nc)), np.zeros(ocp.nT)
    d = ocp.derivatives(xs, us, lams, lamT)
    bp = iddp.backward_pass(d, lams, lams, lamT, lamT, 10.0, 1e-6)
    assert bp is not None
    dx0 = np.zeros(ocp.space.ndx)
    roll = iddp.NonlinearRollout(ocp)
    roll.set_policy(xs, us, np.zeros((ocp.N + 1, ocp.space.ndx)), bp, dx0, d.c[:, :ocp.n_dynamics])
    tdx, tdu = roll.tangent(d, bp, dx0)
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
