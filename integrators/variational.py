"""Variational integrators (paper §III): discrete Euler–Lagrange equations (eq. 29),
with controls as virtual work (eq. 30) and bilateral contacts (eq. 31).

Discrete Lagrangian (trapezoidal rule, eq. 28)::

    L_d(qa, qb) = dt/2 [L(qa, ξ/dt) + L(qb, ξ/dt)],   ξ = qb ⊖ qa,   L = T − V.

For the free-flyer, ``ξ`` is the SE(3) log of the relative placement expressed in
``qa``'s local frame, i.e. the constant body twist of the geodesic from ``qa`` to
``qb``, which is also the body twist at ``qb``: Pinocchio's LOCAL velocity
convention at both ends.

State and index convention. ``x_k = (q_k, v_k)`` with ``v_k = (q_k ⊖ q_{k−1})/dt``
the backward discrete velocity, so ``q_{k−1} = q_k ⊕ (−dt v_k)`` (exact on SE(3)).
With ``y = (q_{k+1}, v_{k+1})`` the implicit dynamics are::

    F(x, u, y) = [ q_{k+1} ⊖ (q_k ⊕ dt v_{k+1})                          (kinematics, nv)
                   D₂L_d(q_{k−1}, q_k) + D₁L_d(q_k, q_{k+1}) + dt B u ]    (DEL, nv)

where ``q_{k+1}`` in the DEL is ``y``'s configuration. ``D₁, D₂`` are gradients
for a right perturbation ``q ⊕ ε`` at ``ε = 0`` (AD through ``sym.integrate`` and
``sym.difference``), i.e. covectors in Pinocchio's tangent coordinates, so the
scheme is correct on the free-flyer manifold.

The constrained integrator appends contact *forces* ``λ`` (N, one 3-vector per foot,
world frame) to the state, ``z = (q, v, λ)`` (paper: "configuration, velocity, and
contact forces"), and uses eq. (31) with the impulse written ``dt λ`` like the
control's ``dt u``::

    F = [ kinematics;  DEL + dt B u + dt Dφ(q_k)ᵀ λ_{k+1};  φ(q_{k+1}) ],
    φ(q) = (p_foot(q) − p̄_foot)_feet ∈ R^{3 n_c},

``Dφ`` the tangent Jacobian ``∂/∂ε φ(q ⊕ ε)``, ``p̄`` the foot positions at
``spec.q0`` (world frame), no Baumgarte stabilisation.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from integrators.base import Integrator
from problems import fixed_order


def _tangent_gradient(expr_of_q, q: ca.SX, nv: int, integrate) -> ca.SX:
    """∂/∂ε expr(q ⊕ ε) at ε = 0 (a right-perturbation derivative, tangent coordinates)."""
    eps = ca.SX.sym("eps", nv)
    out = expr_of_q(integrate(q, eps))
    J = ca.jacobian(out, eps) if out.numel() > 1 else ca.gradient(out, eps)
    return ca.substitute(J, eps, ca.DM.zeros(nv))


def discrete_lagrangian(sym, dt: float, qa, qb) -> ca.SX:
    """Trapezoidal ``L_d(qa, qb)``."""
    xi_dt = sym.difference(qa, qb) / dt
    La = sym.kinetic_energy(qa, xi_dt) - sym.potential_energy(qa)
    Lb = sym.kinetic_energy(qb, xi_dt) - sym.potential_energy(qb)
    return 0.5 * dt * (La + Lb)


def del_residual(robot, dt: float, q_prev, q, q_next) -> ca.SX:
    """``D₂L_d(q_prev, q) + D₁L_d(q, q_next)``: one right perturbation ``q ⊕ ε`` of the
    shared middle configuration in the two-term action sum, differentiated at ε = 0."""
    sym = robot.sym

    def action(qe):
        return discrete_lagrangian(sym, dt, q_prev, qe) + discrete_lagrangian(sym, dt, qe, q_next)

    return _tangent_gradient(action, q, robot.nv, sym.integrate)


class VariationalIntegrator(Integrator):
    """Discrete Euler–Lagrange (eq. 29) with trapezoidal ``L_d`` and forcing ``dt B u``."""

    name = "variational"

    def _split(self, robot, x):
        nq, nv = robot.nq, robot.nv
        return x[:nq], x[nq:nq + nv], x[nq + nv:]

    def _residual_rows(self, robot, x, u, y, dt):
        sym = robot.sym
        q, v, _ = self._split(robot, x)
        q1, v1, _ = self._split(robot, y)
        q_prev = sym.integrate(q, -dt * v)
        kin = sym.difference(sym.integrate(q, dt * v1), q1)  # q_{k+1} ⊖ (q_k ⊕ dt v_{k+1})
        dyn = del_residual(robot, dt, q_prev, q, q1) + dt * ca.mtimes(ca.DM(robot.B), u)
        return q, q1, kin, dyn

    def residual_expr(self, robot, spec, x, u, y, dt):
        _, _, kin, dyn = self._residual_rows(robot, x, u, y, dt)
        return ca.vertcat(kin, dyn)


class ConstrainedVariationalIntegrator(VariationalIntegrator):
    """Eq. (31): the DEL with contact impulses ``dt Dφ(q_k)ᵀ λ_{k+1}`` (λ a force) and the holonomic
    constraint ``φ(q_{k+1}) = 0`` for the feet in ``spec.contact_frames``; state
    ``z = (q, v, λ)``."""

    name = "variational_constrained"

    def check_problem(self, spec) -> None:
        if not spec.contact_frames:
            raise ValueError(f"integrator=variational_constrained needs a problem with contacts (contact_frames, "
                             f"e.g. solo8_bowing, solo12_spin); problem {spec.name!r} has none")

    @staticmethod
    def _contacts(robot, spec) -> tuple[list[int], np.ndarray]:
        frames = list(spec.contact_frames)
        if not frames:
            raise ValueError(f"integrator 'variational_constrained' needs spec.contact_frames; "
                             f"problem {spec.name!r} has none")
        fids = [robot.frame_id(f) for f in frames]
        targets = np.array([robot.frame_position(np.asarray(spec.q0, float), fid) for fid in fids])
        return fids, targets

    def state_space(self, robot, spec):
        return robot.state_space(n_extra=3 * len(self._contacts(robot, spec)[0]))

    def constraint_sym(self, robot, spec):
        """``φ(q)`` as a function of a symbolic ``q`` (stacked foot-position errors)."""
        fids, targets = self._contacts(robot, spec)

        def phi(q):
            return ca.vertcat(*[robot.sym.frame_placement(q, fid)[1] - ca.DM(p) for fid, p in zip(fids, targets)])

        return phi

    def constraint_jacobian(self, robot, spec) -> ca.Function:
        """``Dφ(q)`` (3 n_c × nv, tangent coordinates) as a CasADi function."""
        phi = self.constraint_sym(robot, spec)
        q = ca.SX.sym("q", robot.nq)
        return ca.Function("Dphi", [q], [_tangent_gradient(phi, q, robot.nv, robot.sym.integrate)])

    def residual_expr(self, robot, spec, x, u, y, dt):
        phi = self.constraint_sym(robot, spec)
        q, q1, kin, dyn = self._residual_rows(robot, x, u, y, dt)
        lam1 = self._split(robot, y)[2]
        # Dφ(q_k)ᵀ λ = ∂/∂ε ⟨λ, φ(q_k ⊕ ε)⟩ at ε = 0: a gradient, cheaper than the Jacobian.
        jt_lam = _tangent_gradient(lambda qe: ca.dot(lam1, phi(qe)), q, robot.nv, robot.sym.integrate)
        return ca.vertcat(kin, dyn + dt * jt_lam, phi(q1))

    def static_force(self, robot, spec, u: np.ndarray | None = None) -> np.ndarray:
        """Least-squares contact forces ``λ`` of the standing equilibrium at ``spec.q0``:
        at rest the DEL reduces to ``dt (−g(q) + B u + Dφᵀ λ) = 0``; ``u`` defaults to the
        initial-guess torques ``robot.gravity_compensation(q0)`` (`problems.spec.initial_guess`),
        so ``λ`` minimises the dynamics residual of the initial guess (the minimum-norm minimiser: Solo-8's
        planar legs make ``Dφᵀ`` rank-deficient, and the internal forces between feet are then zero)."""
        import pinocchio as pin

        q0 = np.asarray(spec.q0, float)
        if u is None:
            u = robot.gravity_compensation(q0)
        g = pin.computeGeneralizedGravity(robot.model, robot.data, q0)
        J = np.asarray(self.constraint_jacobian(robot, spec)(q0))
        # in a fixed order (problems/fixed_order.py): LAPACK's lstsq rounds by the CPU's kernels, and λ0 is
        # problem data (the state x̄0 and the multiplier guess)
        return fixed_order.min_norm_lstsq(J.T, g - fixed_order.matvec(robot.B, u))

    def initial_state(self, robot, spec) -> np.ndarray:
        """``(q0, v0, λ0)`` with ``λ0`` the static least-squares contact force. ``λ0`` does not
        enter ``F`` (only ``y``'s ``λ_{k+1}`` does); it is the multiplier guess held over
        the horizon by `problems.spec.initial_guess`."""
        return np.concatenate([np.asarray(spec.x0, float), self.static_force(robot, spec)])
