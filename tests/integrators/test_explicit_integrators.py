"""Semi-implicit Euler and RK4 as implicit dynamics F = φ(x,u) ⊖ y: Jacobians on the
manifold against finite differences, and trajectories against Pinocchio integrated by hand."""
import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from integrators.euler import SemiImplicitEuler
from integrators.rk4 import RK4
from problems.spec import ProblemSpec
from tests.conftest import random_state


def _spec(robot):
    return ProblemSpec(name="t", robot=robot, T=1.0, q0=robot.neutral(), v0=np.zeros(robot.nv), terms=[])


def tangent_jacobians(space, F: ca.Function, nu: int) -> ca.Function:
    """(x, u, y) -> (F, ∂F/∂δx, ∂F/∂δu, ∂F/∂δy) with x ⊕ δx, y ⊕ δy."""
    x, y, u = ca.SX.sym("x", space.nx), ca.SX.sym("y", space.nx), ca.SX.sym("u", nu)
    dx, dy = ca.SX.sym("dx", space.ndx), ca.SX.sym("dy", space.ndx)
    Fe = F(space.integrate_sym(x, dx), u, space.integrate_sym(y, dy))
    outs = [ca.jacobian(Fe, dx), ca.jacobian(Fe, u), ca.jacobian(Fe, dy)]
    outs = [ca.substitute(o, ca.vertcat(dx, dy), ca.DM.zeros(2 * space.ndx)) for o in outs]
    return ca.Function("J", [x, u, y], [F(x, u, y)] + outs)


def fd_jacobians(space, F, x, u, y, h=1e-6):
    f = lambda x_, u_, y_: np.asarray(F(x_, u_, y_)).ravel()  # noqa: E731
    E = np.eye(space.ndx)
    Jx = np.column_stack([(f(space.integrate(x, h * e), u, y) - f(space.integrate(x, -h * e), u, y)) / (2 * h) for e in E])
    Ju = np.column_stack([(f(x, u + h * e, y) - f(x, u - h * e, y)) / (2 * h) for e in np.eye(u.size)])
    Jy = np.column_stack([(f(x, u, space.integrate(y, h * e)) - f(x, u, space.integrate(y, -h * e))) / (2 * h) for e in E])
    return Jx, Ju, Jy


@pytest.mark.parametrize("integrator", [SemiImplicitEuler(), RK4()], ids=["euler", "rk4"])
@pytest.mark.parametrize("name", ["double_pendulum", "ur5", "solo12"])
def test_jacobians_match_finite_differences_on_the_manifold(robots, name, integrator):
    robot = robots(name)
    spec = _spec(robot)
    space = integrator.state_space(robot, spec)
    F = integrator.residual(robot, spec, 0.05)
    J = tangent_jacobians(space, F, robot.nu)
    rng = np.random.default_rng(7)
    for _ in range(2):
        x, u = random_state(robot, rng), rng.standard_normal(robot.nu)
        # y near φ(x,u), where the solver spends its time, and y generic
        phi = np.asarray(integrator.step(robot, spec, 0.05)(x, u)).ravel()
        for y in (space.integrate(phi, 0.1 * rng.standard_normal(space.ndx)), random_state(robot, rng)):
            _, Jx, Ju, Jy = (np.asarray(a) for a in J(x, u, y))
            Fx, Fu, Fy = fd_jacobians(space, F, x, u, y)
            # central difference, h = 1e-6: truncation h²/6·|F‴| ≈ 2e-13·|F‴|, rounding ≈ u·|F|/h
            # ≈ 1e-10·|F|; 1e-6·scale covers both with margin, a wrong Jacobian entry fails
            scale = max(1.0, np.abs(Jx).max())
            np.testing.assert_allclose(Jx, Fx, atol=1e-6 * scale)
            np.testing.assert_allclose(Ju, Fu, atol=1e-6 * scale)
            np.testing.assert_allclose(Jy, Fy, atol=1e-6 * scale)
        # at y = φ(x,u) the residual vanishes and ∂F/∂δy = −I
        Fv, _, _, Jy = (np.asarray(a) for a in J(x, u, phi))
        np.testing.assert_allclose(Fv.ravel(), 0.0, atol=1e-12)
        np.testing.assert_allclose(Jy, -np.eye(space.ndx), atol=1e-9)


def _pinocchio_euler(model, data, q, v, tau, dt):
    v = v + dt * pin.aba(model, data, q, v, tau)
    return pin.integrate(model, q, dt * v), v


def _pinocchio_rk4(model, data, q, v, tau, dt):
    def f(q_, v_):
        return v_, pin.aba(model, data, q_, v_, tau)

    def step(q_, v_, dq, dv, h):
        return pin.integrate(model, q_, h * dq), v_ + h * dv

    k1 = f(q, v)
    k2 = f(*step(q, v, *k1, dt / 2))
    k3 = f(*step(q, v, *k2, dt / 2))
    k4 = f(*step(q, v, *k3, dt))
    dq = (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]) / 6
    dv = (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]) / 6
    return pin.integrate(model, q, dt * dq), v + dt * dv


@pytest.mark.parametrize("integrator,reference", [(SemiImplicitEuler(), _pinocchio_euler), (RK4(), _pinocchio_rk4)],
                         ids=["euler", "rk4"])
def test_free_fall_matches_pinocchio_integrated_by_hand(robots, integrator, reference):
    robot = robots("double_pendulum", actuated=[0, 1])
    spec = _spec(robot)
    dt, steps = 0.01, 200
    phi = integrator.step(robot, spec, dt)
    x = np.array([1.0, -0.5, 0.0, 0.0])
    q, v = x[:2].copy(), x[2:].copy()
    for _ in range(steps):
        x = np.asarray(phi(x, np.zeros(2))).ravel()
        q, v = reference(robot.model, robot.data, q, v, np.zeros(2), dt)
    np.testing.assert_allclose(x, np.concatenate([q, v]), atol=1e-9)
    assert np.abs(v).max() > 1.0  # the pendulum really moved


@pytest.mark.parametrize("name", ["double_pendulum", "ur5", "solo12"])
def test_inverse_dynamics_euler_is_euler_in_momentum_form(robots, name):
    """`euler_inverse`: Jacobians against finite differences; its rows vanish at Euler's step, and its velocity
    rows are ``M(q)(φ_v − v⁺)`` (Pinocchio's CRBA and ABA) at any next state."""
    from integrators.euler import SemiImplicitEulerInverseDynamics

    robot, euler, inverse = robots(name), SemiImplicitEuler(), SemiImplicitEulerInverseDynamics()
    spec, dt, eps = _spec(robot), 0.05, np.finfo(float).eps / 2
    space = inverse.state_space(robot, spec)
    F = inverse.residual(robot, spec, dt)
    J = tangent_jacobians(space, F, robot.nu)
    model, data = robot.model, robot.model.createData()
    nq, nv = robot.nq, robot.nv
    rng = np.random.default_rng(11)
    for _ in range(2):
        x, u = random_state(robot, rng), rng.standard_normal(robot.nu)
        phi = np.asarray(euler.step(robot, spec, dt)(x, u)).ravel()
        y = space.integrate(phi, 0.1 * rng.standard_normal(space.ndx))
        _, Jx, Ju, Jy = (np.asarray(a) for a in J(x, u, y))
        Fx, Fu, Fy = fd_jacobians(space, F, x, u, y)
        scale = max(1.0, np.abs(Jx).max())  # the finite-difference bound of the test above
        for got, fd in ((Jx, Fx), (Ju, Fu), (Jy, Fy)):
            np.testing.assert_allclose(got, fd, atol=1e-6 * scale)
        q, v, tau = x[:nq], x[nq:], robot.B @ u
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        b = pin.rnea(model, data, q, v, np.zeros(nv))
        # every entry is a sum of O(n) chained products of terms no larger than these (RNEA's recursion over the
        # n bodies), so its rounding error is at most a few n·u times their size: 100·n·u·scale bounds it
        size = np.abs(M).sum(axis=1).max() * (np.abs(v).max() + np.abs(y[nq:]).max() + np.abs(phi[nq:]).max()) \
            + dt * (np.abs(tau).max() + np.abs(b).max())
        at_step = np.asarray(F(x, u, phi)).ravel()
        assert np.abs(at_step).max() <= 100 * nv * eps * size
        phi_v = v + dt * pin.aba(model, data, q, v, tau)
        vel_rows = np.asarray(F(x, u, y)).ravel()[nv:]
        np.testing.assert_allclose(vel_rows, M @ (phi_v - y[nq:]), rtol=0,
                                   atol=100 * nv * eps * size * np.linalg.cond(M))
