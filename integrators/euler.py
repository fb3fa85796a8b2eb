"""Semi-implicit (symplectic) Euler: v⁺ = v + Δt a(q, v, u), q⁺ = q ⊕ Δt v⁺."""
from __future__ import annotations

import casadi as ca

from integrators.base import ExplicitIntegrator, continuous_dynamics


class SemiImplicitEuler(ExplicitIntegrator):
    name = "euler"

    def step_sym(self, robot, x, u, dt):
        nq, nv = robot.nq, robot.nv
        q, v = x[:nq], x[nq:nq + nv]
        a = continuous_dynamics(robot, x, u)[nv:]
        v_next = v + dt * a
        return ca.vertcat(robot.sym.integrate(q, dt * v_next), v_next)
