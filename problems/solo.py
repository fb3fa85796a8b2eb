"""Shared setup of the Solo quadruped tasks (paper §IV): the four feet and the
standing configuration with the feet on the ground plane z = 0."""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from problems.robot import Robot

#: contact frames of Solo-8 and Solo-12 (example-robot-data URDFs)
FEET = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")
#: the feet are held by contact constraints, which only this integrator models (paper eq. 31);
#: any other integrator would solve a robot floating without its contacts
CONTACT_INTEGRATORS = ("variational_constrained",)


def standing_configuration(robot: Robot, reference: str = "standing") -> np.ndarray:
    """``model.referenceConfigurations[reference]`` with the base height shifted so that
    the foot frames are at z = 0 (they are all at the same height in that posture)."""
    q = np.array(robot.model.referenceConfigurations[reference], float)
    heights = np.array([robot.frame_position(q, f)[2] for f in FEET])
    if np.ptp(heights) > 1e-9:
        raise ValueError(f"feet of {robot.name} are not level in {reference!r}: heights {heights}")
    q[2] -= heights.mean()
    return q


def base_pose(q_ref: np.ndarray, dz: float = 0.0, roll: float = 0.0, pitch: float = 0.0,
              yaw: float = 0.0) -> np.ndarray:
    """``q_ref`` with the base raised by ``dz`` [m] and rotated by roll–pitch–yaw [rad]
    (R = Rz(yaw) Ry(pitch) Rx(roll) R_ref, about the base origin)."""
    q = np.array(q_ref, float)
    q[2] += dz
    R_ref = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
    q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(roll, pitch, yaw) @ R_ref).coeffs()
    return q
