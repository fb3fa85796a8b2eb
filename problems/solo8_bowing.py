"""Solo-8 "bowing" (paper §IV, Figs. 2 and 4): the four feet stay at their standing
positions on the ground (bilateral contacts of the constrained variational
integrator, ``contact_frames``); the base moves down and pitches forward by
``T/2``, comes back to the start and is at rest at ``T``.

Solo-8's legs move in their sagittal planes only, so with the feet fixed the
base keeps three degrees of freedom: forward position, height and pitch (tangent
rows 0, 2, 4 of the free-flyer). Every hard base target is written on those rows
only; the other three (lateral, roll, yaw) are held by the contacts, and targeting
them too would add redundant constraints.
"""
from __future__ import annotations

import numpy as np

from problems import validation as check
from problems.robot import Robot
from problems.solo import CONTACT_INTEGRATORS, FEET, base_pose, standing_configuration
from problems.spec import ProblemSpec
from problems.terms import ConfigurationTarget, ControlEffort, JointVelocity, SelectedJointVelocity

#: free-flyer tangent rows left free by Solo-8's four fixed feet: x, z, pitch
SAGITTAL_BASE = [0, 2, 4]


def build(T: float = 1.0, bow_time: float | None = None, bow_depth: float = 0.05, bow_pitch: float = 0.2,
          control_weight: float = 1.0, velocity_weight: float = 1e-2, tolerance: float = 1e-6,
          seed: int = 0) -> ProblemSpec:
    """``bow_time`` defaults to ``T/2``; ``bow_depth`` [m] lowers the base, ``bow_pitch``
    [rad] tilts it nose-down (positive about the base y axis). ``seed`` is accepted for
    sweep uniformity; the task has no random data."""
    check.task_common(T, tolerance, control_weight=control_weight, velocity_weight=velocity_weight)
    if bow_time is None:
        bow_time = 0.5 * T
    check.real("problem.bow_time", bow_time, gt=0, lt=T)
    check.real("problem.bow_depth", bow_depth)
    check.real("problem.bow_pitch", bow_pitch)
    robot = Robot("solo8")
    q0 = standing_configuration(robot)
    q_bow = base_pose(q0, dz=-bow_depth, pitch=bow_pitch)
    terms = [
        ControlEffort("control", weight=control_weight),
        JointVelocity("velocity", weight=velocity_weight, target=np.zeros(robot.nv)),
        ConfigurationTarget("bow", times=[bow_time], hard=True, target=q_bow, selection=[2, 4]),
        ConfigurationTarget("back_to_start", times=[T], hard=True, target=q0, selection=SAGITTAL_BASE),
        SelectedJointVelocity("at_rest", times=[T], hard=True, target=np.zeros(len(SAGITTAL_BASE)),
                              selection=SAGITTAL_BASE),
    ]
    return ProblemSpec(name="solo8_bowing", robot=robot, T=T, q0=q0, v0=np.zeros(robot.nv), terms=terms,
                       tolerance=tolerance, contact_frames=list(FEET), integrators=CONTACT_INTEGRATORS,
                       info={"q_bow": q_bow.tolist(), "bow_time": bow_time})
