"""An initial guess along a joint-space path: a clamped cubic spline through configuration knots
(at rest at both ends), tracked through the OCP's own dynamics rows by computed-torque control, so the
guess is dynamically feasible (zero gaps) and near the path."""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.interpolate import CubicSpline

from problems.robot import Robot


@dataclass(frozen=True)
class JointPath:
    """Knots ``(t_k, q_k)``, ``t_0 = 0`` and ``t_last = T``; zero joint velocity at ``t_0`` and ``T``."""

    times: tuple[float, ...]
    configurations: tuple[tuple[float, ...], ...]

    def sample(self, N: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, v, a)`` on the grid ``t = k·dt``, ``k = 0..N`` (vector-space joints: ``v = q̇``)."""
        spline = CubicSpline(np.asarray(self.times), np.asarray(self.configurations), bc_type="clamped")
        t = np.arange(N + 1) * dt
        return spline(t), spline(t, 1), spline(t, 2)

    def guess(self, robot: Robot, ocp) -> tuple[np.ndarray, np.ndarray]:
        """``(xs, us)``: the path tracked from ``ocp.x0`` through the OCP's dynamics rows (`tracking_rollout`)."""
        if robot.nq != robot.nv:
            raise ValueError(f"a joint-path guess needs vector-space joints (nq = nv); robot {robot.name} "
                             f"has nq = {robot.nq}, nv = {robot.nv}")
        return tracking_rollout(robot, ocp, *self.sample(ocp.N, ocp.dt))


def tracking_rollout(robot: Robot, ocp, q_ref: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray,
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Computed-torque tracking of ``(q_ref, v_ref, a_ref)``: ``B u_t ≈ RNEA(q_t, v_t, a_ref + k_p e + k_d ė)``,
    the next state from ``F(x_t, u_t, x_{t+1}) = 0`` (`StageNewton`). ``k_p = 1/Δt²``, ``k_d = 1/Δt``: the
    dead-beat gains of the error dynamics ``ë = −k_p e − k_d ė`` under semi-implicit Euler
    (``ė⁺ = ė + Δt ë``, ``e⁺ = e + Δt ė⁺``: both eigenvalues 0), so the path is followed at every Δt."""
    from problems.dynamics_solve import StageNewton

    newton = StageNewton(ocp)
    nq, nv, N = robot.nq, robot.nv, ocp.N
    kp, kd = 1.0 / ocp.dt ** 2, 1.0 / ocp.dt
    xs, us = np.empty((N + 1, ocp.space.nx)), np.empty((N, ocp.nu))
    xs[0] = ocp.x0
    for t in range(N):
        q, v = xs[t, :nq], xs[t, nq:nq + nv]
        a = a_ref[t] + kp * (q_ref[t] - q) + kd * (v_ref[t] - v)
        us[t] = robot.actuated_part(pin.rnea(robot.model, robot.data, q, v, a))
        xs[t + 1], converged, _, res = newton.step(t, xs[t], us[t])
        if not converged:  # the guess keeps a gap there: every solver accepts it, but it is not silent
            warnings.warn(f"initial guess: the dynamics rows of stage {t} were not solved (‖F‖∞ = {res:.1e}); "
                          f"the guess has a gap there", RuntimeWarning, stacklevel=2)
    return xs, us
