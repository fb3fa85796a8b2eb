"""Acrobot swing-up (paper §IV): double pendulum, only the elbow actuated, from
hanging ``q = (π, 0)`` to upright ``q = 0`` at rest, as hard terminal constraints."""
from __future__ import annotations

import numpy as np

from problems import validation as check
from problems.robot import Robot
from problems.spec import ProblemSpec
from problems.terms import ConfigurationTarget, ControlEffort, JointVelocity


def build(T: float = 1.0, control_weight: float = 1.0, tolerance: float = 1e-6, seed: int = 0) -> ProblemSpec:
    """``seed`` is accepted for sweep uniformity; the task has no random data."""
    check.task_common(T, tolerance, control_weight=control_weight)
    robot = Robot("double_pendulum", actuated=[1])
    return ProblemSpec(
        name="acrobot", robot=robot, T=T, q0=np.array([np.pi, 0.0]), v0=np.zeros(2), tolerance=tolerance,
        terms=[
            ControlEffort("control", weight=control_weight),
            ConfigurationTarget("upright", times=[T], hard=True, target=np.zeros(2)),
            JointVelocity("at_rest", times=[T], hard=True, target=np.zeros(2)),
        ],
    )
