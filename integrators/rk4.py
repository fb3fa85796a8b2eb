"""Classic fourth-order Runge–Kutta on the state manifold (stages taken with ⊕)."""
from __future__ import annotations

from integrators.base import ExplicitIntegrator, continuous_dynamics


class RK4(ExplicitIntegrator):
    name = "rk4"

    def step_sym(self, robot, x, u, dt):
        sp = robot.state_space()
        f = lambda xx: continuous_dynamics(robot, xx, u)  # noqa: E731
        k1 = f(x)
        k2 = f(sp.integrate_sym(x, 0.5 * dt * k1))
        k3 = f(sp.integrate_sym(x, 0.5 * dt * k2))
        k4 = f(sp.integrate_sym(x, dt * k3))
        return sp.integrate_sym(x, dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))
