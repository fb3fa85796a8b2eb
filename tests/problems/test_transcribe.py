"""The task vocabulary and its transcription, tested directly: each term's residual against Pinocchio,
the transcribed stage cost and constraints against a hand computation of the same task, the penalty
form (eq. 32), and the UR5 task builder's waypoints."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from integrators.euler import SemiImplicitEuler
from problems import ur5_waypoints
from problems.robot import Robot
from problems.spec import ProblemSpec, term_schedule, transcribe
from problems.terms import (ConfigurationTarget, ControlEffort, FramePosition, FrameVelocity,
                            GravityCompensatedEffort, JointPosition, JointVelocity, residual_function)

ROBOT = Robot("ur5")
RNG = np.random.default_rng(7)
Q, V, U = RNG.uniform(-2, 2, 6), RNG.uniform(-2, 2, 6), RNG.uniform(-20, 20, 6)
#: the symbolic and Pinocchio evaluations are the same arithmetic in another order: a few ulps of the
#: largest intermediate (|q| ≤ 2, link lengths < 1 m, torques ~ 100 N·m)
TOL = 1e-12


def _eval(term, q=Q, v=V, u=U):
    f = residual_function(term, ROBOT, 6, 6, 6)
    return np.asarray(f(q, v, u, np.asarray(term.target, float).ravel())).ravel()


def test_term_residuals_equal_pinocchio():
    data = ROBOT.model.createData()
    fid = ROBOT.model.getFrameId("tool0")
    pin.forwardKinematics(ROBOT.model, data, Q, V)
    pin.updateFramePlacements(ROBOT.model, data)
    target = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(_eval(FramePosition("p", frame="tool0", target=target)),
                               data.oMf[fid].translation - target, atol=TOL)
    twist = pin.getFrameVelocity(ROBOT.model, data, fid, pin.LOCAL).vector
    np.testing.assert_allclose(_eval(FrameVelocity("w", frame="tool0")), twist, atol=TOL)
    np.testing.assert_allclose(_eval(FrameVelocity("w", frame="tool0", linear_only=True)), twist[:3], atol=TOL)
    g = pin.computeGeneralizedGravity(ROBOT.model, ROBOT.model.createData(), Q)
    np.testing.assert_allclose(_eval(GravityCompensatedEffort("e")), U - g, atol=1e-10 * max(1, np.abs(g).max()))
    np.testing.assert_allclose(_eval(ControlEffort("u", target=np.ones(6))), U - 1, atol=0)
    np.testing.assert_allclose(_eval(JointVelocity("v")), V, atol=0)
    np.testing.assert_allclose(_eval(JointPosition("q")), Q, atol=0)
    qt = RNG.uniform(-1, 1, 6)
    np.testing.assert_allclose(_eval(ConfigurationTarget("c", target=qt, selection=[1, 3])),
                               pin.difference(ROBOT.model, qt, Q)[[1, 3]], atol=TOL)


def _spec(**kw):
    """A small UR5 task: effort and velocity costs, a waypoint at 0.2 s, rest at T = 0.4 s."""
    terms = [ControlEffort("effort", weight=0.3), JointVelocity("speed", weight=0.7),
             FramePosition("wp", times=[0.2], hard=True, frame="tool0", target=np.array([0.3, 0.1, 0.4])),
             JointVelocity("rest", times=[0.4], hard=True)]
    return ProblemSpec("tiny", ROBOT, 0.4, np.zeros(6), np.zeros(6), terms, **kw)


def _trajectory(N):
    xs = RNG.uniform(-1, 1, (N + 1, 12))
    xs[0] = 0.0
    return xs, RNG.uniform(-5, 5, (N, 6))


def test_transcribed_costs_and_constraints_are_the_task():
    spec, dt = _spec(), 0.1
    ocp = transcribe(spec, SemiImplicitEuler(), dt)
    N = 4
    assert ocp.N == N and ocp.n_dynamics == 12
    xs, us = _trajectory(N)
    v = ocp.values(xs, us)
    # running cost: (0.3/2 |u|² + 0.7/2 |v|²) dt at every stage; no terminal cost
    expected = [dt * (0.15 * us[k] @ us[k] + 0.35 * xs[k, 6:] @ xs[k, 6:]) for k in range(N)]
    np.testing.assert_allclose(v.costs, expected, rtol=1e-14)
    assert v.terminal_cost == 0.0
    # the waypoint row is active at stage 2 only (t = 0.2 s), zero elsewhere; the rest condition is terminal
    labels = np.array(ocp.constraint_labels)
    wp = v.c[:, labels == "wp"]
    p2 = ROBOT.frame_position(xs[2, :6], "tool0") - np.array([0.3, 0.1, 0.4])
    np.testing.assert_allclose(wp[2], p2, atol=TOL)
    assert np.all(wp[[0, 1, 3]] == 0.0)
    np.testing.assert_allclose(v.cT, xs[N, 6:], atol=0)
    # the dynamics rows are the integrator's residual φ(x, u) ⊖ y
    F = SemiImplicitEuler().residual(ROBOT, spec, dt)
    for k in range(N):
        np.testing.assert_allclose(v.c[k, :12], np.asarray(F(xs[k], us[k], xs[k + 1])).ravel(), atol=1e-12)


def test_penalty_form_is_eq_32():
    """Hard terms cost w_g‖r‖² (no ½): a point term without Δt, the terminal one at N."""
    spec, dt, wg = _spec(), 0.1, 600.0
    hard, pen = transcribe(spec, SemiImplicitEuler(), dt), transcribe(spec, SemiImplicitEuler(), dt,
                                                                      hard_as_penalty=True, penalty_weight=wg)
    xs, us = _trajectory(4)
    vh, vp = hard.values(xs, us), pen.values(xs, us)
    labels = np.array(hard.constraint_labels)
    extra = np.zeros(4)
    extra[2] = wg * np.sum(vh.c[2, labels == "wp"] ** 2)
    np.testing.assert_allclose(vp.costs, vh.costs + extra, rtol=1e-13)
    np.testing.assert_allclose(vp.terminal_cost, wg * vh.cT @ vh.cT, rtol=1e-13)
    assert pen.nc == 12 and pen.nT == 0


def test_term_schedule():
    spec = _spec()
    sched = {s.term.name: s for s in term_schedule(spec, 0.1, hard_as_penalty=True, penalty_weight=600.0)}
    assert sched["effort"].running == (0, 1, 2, 3) and not sched["effort"].terminal
    assert sched["effort"].coefficient == 0.15 and sched["effort"].running_weight(0.1) == pytest.approx(0.015)
    assert sched["wp"].running == (2,) and sched["wp"].coefficient == 600.0 and not sched["wp"].dt_scaled
    assert sched["rest"].running == () and sched["rest"].terminal and not sched["rest"].hard
    with pytest.raises(ValueError, match="not on the grid"):
        term_schedule(spec, 0.4 / 3)  # N = 3: t = 0.2 s falls between nodes


def test_ur5_waypoints_are_reachable_seeded_and_above_the_table():
    a, b, c = (ur5_waypoints.build(seed=s) for s in (3, 3, 4))
    wa, wc = np.array(a.info["waypoints"]), np.array(c.info["waypoints"])
    np.testing.assert_array_equal(wa, np.array(b.info["waypoints"]))
    assert not np.allclose(wa, wc)
    assert (wa[:, 2] >= 0.05).all()
    # reachable: each is the end-effector position of a configuration drawn around q0, redrawn here
    rng = np.random.default_rng(3)
    found = []
    while len(found) < 3:
        q = a.q0 + rng.uniform(-0.8, 0.8, 6)
        p = ROBOT.frame_position(q, "tool0")
        if p[2] >= 0.05:
            found.append(p)
    np.testing.assert_allclose(wa, np.array(found), atol=0)


def test_residual_functions_are_shared_by_equal_terms_only():
    """`residual_function` builds one function per term content and robot (the target is an input): two
    robots of one model and two targets share it; another frame, robot or actuation does not."""
    other = Robot("ur5")
    a = FramePosition("p", frame="tool0", target=np.array([0.3, -0.2, 0.5]))
    b = FramePosition("p", frame="tool0", target=np.array([-0.1, 0.4, 0.2]))
    assert residual_function(a, ROBOT, 6, 6, 6) is residual_function(b, other, 6, 6, 6)
    assert residual_function(FramePosition("p", frame="wrist_1_link", target=b.target), ROBOT, 6, 6, 6) \
        is not residual_function(a, ROBOT, 6, 6, 6)
    assert residual_function(FramePosition("p", frame="tool0", target=b.target), Robot("ur5", actuated=[0, 1, 2]),
                             6, 6, 3) is not residual_function(a, ROBOT, 6, 6, 6)
    # the shared function evaluates each target's residual (against Pinocchio)
    data = ROBOT.model.createData()
    pin.framesForwardKinematics(ROBOT.model, data, Q)
    p = data.oMf[ROBOT.model.getFrameId("tool0")].translation
    for term in (a, b):
        np.testing.assert_allclose(_eval(term), p - term.target, atol=TOL)
