"""The waypoint-IK initial guess (`problem.initial_guess=waypoint_ik`): IK against Pinocchio's forward
kinematics, a dynamically feasible rollout on the OCP's own rows, second-order tracking of the path,
and one guess for every solver."""
from __future__ import annotations

import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from integrators.variational import VariationalIntegrator
from problems import ur5_waypoints
from problems.inverse_kinematics import frame_position_ik
from problems.robot import Robot
from problems.spec import initial_guess, transcribe

WORKSPACE = dict(q0=[0.0] * 6, waypoint_spread=3.14159, velocity_weight=0.0, terminal_rest="ee_velocity",
                 initial_guess="waypoint_ik")


def _at(spec, xs, dt):
    """The guess's configuration at each knot time of the path."""
    return np.array([xs[int(round(t / dt)), :spec.robot.nq] for t in spec.guess_path.times])


def test_ik_reaches_a_reachable_target_from_the_singular_zero_configuration():
    robot = Robot("ur5")
    rng = np.random.default_rng(7)
    for _ in range(3):
        target = robot.frame_position(rng.uniform(-np.pi, np.pi, 6), "tool0")
        q, err = frame_position_ik(robot, "tool0", target, np.zeros(6))
        assert err <= 1e-10
        np.testing.assert_allclose(robot.frame_position(q, "tool0"), target, atol=1e-9)  # Pinocchio's FK


def test_waypoint_path_passes_each_waypoint_at_its_time():
    spec = ur5_waypoints.build(seed=3, **WORKSPACE)
    knots, times = np.array(spec.guess_path.configurations), spec.guess_path.times
    assert times == (0.0, 0.3, 0.7, 1.0)
    np.testing.assert_array_equal(knots[0], spec.q0)
    for q, p in zip(knots[1:], spec.info["waypoints"]):
        np.testing.assert_allclose(spec.robot.frame_position(q, "tool0"), p, atol=1e-9)


@pytest.mark.parametrize("integrator", [SemiImplicitEuler(), VariationalIntegrator()], ids=["euler", "variational"])
def test_guess_is_dynamically_feasible_on_the_ocp_rows(integrator):
    spec = ur5_waypoints.build(seed=3, **WORKSPACE)
    ocp = transcribe(spec, integrator, 0.05)
    xs, us = initial_guess(spec, ocp)
    np.testing.assert_array_equal(xs[0], ocp.x0)
    gaps = max(np.abs(np.asarray(ocp.stage_constraint(xs[t], us[t], xs[t + 1], ocp.stage_params[t]))
                      [:ocp.n_dynamics]).max() for t in range(ocp.N))
    assert gaps <= 1e-10  # StageNewton's tolerance: the guess has no gaps for the solvers to close


def test_tracking_error_at_the_knots_is_second_order_in_dt():
    """Dead-beat gains leave the per-step discretization error of the spline, O(Δt²): halving Δt divides
    the knot error by about 4 (3 allows for the constant)."""
    spec = ur5_waypoints.build(seed=3, **WORKSPACE)
    errs = []
    for dt in (0.01, 0.005):
        xs, _ = initial_guess(spec, transcribe(spec, SemiImplicitEuler(), dt))
        errs.append(np.abs(_at(spec, xs, dt) - np.array(spec.guess_path.configurations)).max())
    assert errs[1] < errs[0] / 3, errs


def test_native_and_transcribed_solvers_get_the_same_guess():
    from solvers.crocoddyl_fddp import CrocoddylFDDP
    from solvers.iddp import IDDP

    spec = ur5_waypoints.build(seed=2, **WORKSPACE)
    hard = IDDP(compile=False).problem(spec, SemiImplicitEuler(), 0.1)
    native = CrocoddylFDDP().problem(spec, SemiImplicitEuler(), 0.1)
    np.testing.assert_array_equal(native.xs0, hard.xs0)  # the same rows evaluated the same way
    np.testing.assert_array_equal(native.us0, hard.us0)
    rest = ur5_waypoints.build(seed=2, **{**WORKSPACE, "initial_guess": "rest"})
    assert rest.guess_path is None


def test_unknown_guess_is_refused_naming_the_key():
    with pytest.raises(ValueError, match="problem.initial_guess"):
        ur5_waypoints.build(seed=0, initial_guess="spline")


def test_an_unsolved_stage_of_the_tracking_rollout_is_reported(monkeypatch):
    """A stage whose dynamics rows Newton does not solve leaves a gap in the guess: a warning names it."""
    from problems import dynamics_solve, joint_path_guess

    spec = ur5_waypoints.build(seed=0, initial_guess="waypoint_ik")
    ocp = transcribe(spec, SemiImplicitEuler(), 0.1)
    real = dynamics_solve.StageNewton.step

    def failing_at_3(self, t, x, u, y0=None):
        y, ok, it, res = real(self, t, x, u, y0)
        return (y, False, it, 1.0) if t == 3 else (y, ok, it, res)

    monkeypatch.setattr(dynamics_solve.StageNewton, "step", failing_at_3)
    with pytest.warns(RuntimeWarning, match="stage 3"):
        joint_path_guess.JointPath.guess(spec.guess_path, spec.robot, ocp)
