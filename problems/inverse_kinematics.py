"""Position inverse kinematics of one frame (damped least squares): the configurations an initial
guess passes through (`problems.joint_path_guess`)."""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from problems.robot import Robot


def frame_position_ik(robot: Robot, frame: str, target: np.ndarray, q_start: np.ndarray, *, damping: float = 1e-3,
                      tol: float = 1e-10, max_iter: int = 500, max_step: float = 0.2) -> tuple[np.ndarray, float]:
    """A configuration ``q`` with ``p_frame(q) = target``, found from ``q_start`` by Levenberg–Marquardt
    steps ``δq = Jᵀ(JJᵀ + λI)⁻¹ e`` (the least-norm step: ``q`` stays near ``q_start`` along the redundant
    directions; each step is scaled to ``|δq|∞ ≤ max_step``). Returns ``(q, ‖e‖₂)``; the caller decides what a residual means."""
    fid = robot.frame_id(frame)
    model, data = robot.model, robot.data
    q = np.array(q_start, float)
    err = np.inf
    for _ in range(max_iter):
        pin.framesForwardKinematics(model, data, q)
        e = np.asarray(target, float) - data.oMf[fid].translation
        err = float(np.linalg.norm(e))
        if err <= tol:
            break
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        # the damping keeps the step bounded at the wrist singularity of q = 0, where J loses rank
        lam = damping * (1.0 + err)
        dq = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(3), e)
        # a bounded step follows the least-norm path instead of jumping to a far branch
        dq *= min(1.0, max_step / max(np.abs(dq).max(), 1e-300))
        q = pin.integrate(model, q, dq)
    return q, err
