"""Semi-implicit (symplectic) Euler: v⁺ = v + Δt a(q, v, u), q⁺ = q ⊕ Δt v⁺."""
from __future__ import annotations

import casadi as ca

from integrators.base import ExplicitIntegrator, Integrator, continuous_dynamics


class SemiImplicitEuler(ExplicitIntegrator):
    name = "euler"

    def step_sym(self, robot, x, u, dt):
        nq, nv = robot.nq, robot.nv
        q, v = x[:nq], x[nq:nq + nv]
        a = continuous_dynamics(robot, x, u)[nv:]
        v_next = v + dt * a
        return ca.vertcat(robot.sym.integrate(q, dt * v_next), v_next)


class SemiImplicitEulerInverseDynamics(Integrator):
    """The same scheme, its velocity rows in inverse-dynamics (momentum) form:
    ``F = [(q ⊕ Δt v⁺) ⊖ q⁺;  Δt (B u − RNEA(q, v, (v⁺ − v)/Δt))]``, i.e. ``[φ_q ⊖ q⁺;  M(q)(φ_v − v⁺)]``.

    The same discrete trajectories as `SemiImplicitEuler` (``M(q)`` is invertible), so the same OCP
    solutions; the rows are linear in ``u`` and in ``v⁺`` and free of ``M(q)⁻¹``, as the variational
    integrator's DEL rows are. A Newton step on them is far less curved on a robot with light links (the
    UR5's wrist: ABA's ``M⁻¹`` turns a torque change into a large acceleration), which is what a solver
    with a linear rollout (multiple shooting) sees; measured in paper/PROTOCOL.md ("An eighth round").
    Implicit (``explicit = False``): shooting solvers (DDP, Crocoddyl) use `SemiImplicitEuler`."""

    name = "euler_inverse"

    def residual_expr(self, robot, spec, x, u, y, dt):
        nq, nv = robot.nq, robot.nv
        q, v = x[:nq], x[nq:nq + nv]
        qn, vn = y[:nq], y[nq:nq + nv]
        tau = ca.mtimes(ca.DM(robot.B), u)
        kin = robot.sym.difference(qn, robot.sym.integrate(q, dt * vn))  # (q ⊕ Δt v⁺) ⊖ q⁺
        dyn = dt * (tau - robot.sym.rnea(q, v, (vn - v) / dt))
        return ca.vertcat(kin, dyn)
