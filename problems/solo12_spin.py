"""Solo-12 "spin" (paper §IV, Fig. 5): the four feet stay at their standing positions
on the ground (bilateral contacts of the constrained variational integrator,
``contact_frames``); the base yaws to one side (``+yaw`` at ``t₁``), then to the
other (``−yaw`` at ``t₂``), comes back to the start and is at rest at ``T``.

With three joints per leg and the feet fixed, the base keeps all six degrees of
freedom; the joint motion follows from the contacts. The yaw targets are hard
constraints on the base's rotation about its own vertical axis (tangent row 5 of
the free-flyer ``q ⊖ q̄``); the other base coordinates are free in between.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from problems import validation as check
from problems.robot import Robot
from problems.solo import CONTACT_INTEGRATORS, FEET, base_pose, standing_configuration
from problems.spec import ProblemSpec
from problems.terms import ConfigurationTarget, ControlEffort, JointVelocity, SelectedJointVelocity

BASE = [0, 1, 2, 3, 4, 5]


def build(T: float = 1.5, yaw_times: Sequence[float] | None = None, yaw: float = 0.3, control_weight: float = 1.0,
          velocity_weight: float = 1e-2, base_weight: float = 100.0, tolerance: float = 1e-6,
          seed: int = 0) -> ProblemSpec:
    """``yaw_times`` default to ``(T/3, 2T/3)``; ``yaw`` [rad] is the amplitude of the
    base rotation about the vertical. ``base_weight``: running cost keeping the base's
    position, roll and pitch at the start (tangent rows 0–4 of ``q ⊖ q0``; 0 = off).
    ``seed`` is accepted for sweep uniformity; the task has no random data."""
    check.task_common(T, tolerance, control_weight=control_weight, velocity_weight=velocity_weight,
                      base_weight=base_weight)
    t1, t2 = (T / 3, 2 * T / 3) if yaw_times is None else check.increasing_times("problem.yaw_times", yaw_times, 2, T)
    check.real("problem.yaw", yaw)
    robot = Robot("solo12")
    q0 = standing_configuration(robot)
    q_left, q_right = base_pose(q0, yaw=yaw), base_pose(q0, yaw=-yaw)
    terms = [
        ControlEffort("control", weight=control_weight),
        JointVelocity("velocity", weight=velocity_weight, target=np.zeros(robot.nv)),
        *([ConfigurationTarget("base_posture", weight=base_weight, target=q0, selection=BASE[:5])]
          if base_weight > 0 else []),
        ConfigurationTarget("yaw_left", times=[t1], hard=True, target=q_left, selection=[5]),
        ConfigurationTarget("yaw_right", times=[t2], hard=True, target=q_right, selection=[5]),
        ConfigurationTarget("back_to_start", times=[T], hard=True, target=q0, selection=BASE),
        SelectedJointVelocity("at_rest", times=[T], hard=True, target=np.zeros(len(BASE)), selection=BASE),
    ]
    return ProblemSpec(name="solo12_spin", robot=robot, T=T, q0=q0, v0=np.zeros(robot.nv), terms=terms,
                       tolerance=tolerance, contact_frames=list(FEET), integrators=CONTACT_INTEGRATORS,
                       info={"yaw": yaw, "yaw_times": [t1, t2]})
