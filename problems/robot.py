"""A robot: Pinocchio numerics plus the CasADi symbolic dynamics of the same model."""
from __future__ import annotations

import hashlib
from functools import cached_property, lru_cache

import numpy as np
import pinocchio as pin

from problems.state_space import RobotStateSpace

#: names accepted by `Robot(name)`, i.e. `example_robot_data.load(name)` models used by the suite
KNOWN_ROBOTS = ("double_pendulum", "ur5", "solo8", "solo12")


def model_fingerprint(model: pin.Model) -> str:
    """sha256 of the serialized model: equal for two models of the same content (joints, placements,
    inertias, gravity, frames, limits), the key of the per-process caches built from a model."""
    return hashlib.sha256(model.saveToString().encode()).hexdigest()


@lru_cache(maxsize=None)
def _load_model(name: str) -> pin.Model:
    import example_robot_data as erd

    if name not in KNOWN_ROBOTS:
        raise ValueError(f"unknown robot {name!r}; allowed: {list(KNOWN_ROBOTS)}")
    return erd.load(name).model


class Robot:
    """Pinocchio model + data, its symbolic twin, and the actuation matrix ``B`` (τ = B u).

    ``actuated``: indices in the velocity vector of the actuated joints (default: every
    joint that is not the free-flyer's six base coordinates).
    """

    def __init__(self, name: str, actuated: list[int] | None = None):
        self.name = name
        self.model = _load_model(name).copy()
        self.data = self.model.createData()
        self.nq, self.nv = self.model.nq, self.model.nv
        self.has_free_flyer = self.model.joints[1].shortname() == "JointModelFreeFlyer"
        if actuated is None:
            actuated = list(range(6 if self.has_free_flyer else 0, self.nv))
        if not actuated or min(actuated) < 0 or max(actuated) >= self.nv:
            raise ValueError(f"actuated joints {actuated} out of range for {name} (nv={self.nv})")
        self.actuated = list(actuated)
        self.nu = len(self.actuated)
        self.B = np.zeros((self.nv, self.nu))
        self.B[self.actuated, np.arange(self.nu)] = 1.0

    @cached_property
    def sym(self):
        """CasADi symbolic dynamics (built on first use: robots are never loaded at import)."""
        from problems.symbolic_dynamics import shared_symbolic_dynamics

        return shared_symbolic_dynamics(self.model, model_fingerprint(self.model))

    def state_space(self, n_extra: int = 0) -> RobotStateSpace:
        return RobotStateSpace(self.sym, n_extra)

    def frame_id(self, frame: str) -> int:
        if not self.model.existFrame(frame):
            names = [f.name for f in self.model.frames]
            raise ValueError(f"robot {self.name} has no frame {frame!r}; frames: {names}")
        return self.model.getFrameId(frame)

    # -- numerics (Pinocchio) ------------------------------------------------------
    def frame_position(self, q: np.ndarray, frame: str | int) -> np.ndarray:
        fid = frame if isinstance(frame, int) else self.frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[fid].translation.copy()

    def frame_velocity(self, q, v, frame: str | int, reference=pin.LOCAL) -> np.ndarray:
        fid = frame if isinstance(frame, int) else self.frame_id(frame)
        pin.forwardKinematics(self.model, self.data, q, v)
        return pin.getFrameVelocity(self.model, self.data, fid, reference).vector.copy()

    def mechanical_energy(self, q, v) -> float:
        return float(pin.computeKineticEnergy(self.model, self.data, q, v)
                     + pin.computePotentialEnergy(self.model, self.data, q))

    def actuated_part(self, tau: np.ndarray) -> np.ndarray:
        """The least-squares ``u`` with ``B u ≈ τ``: ``B`` selects the actuated joints (``BᵀB = I``), so
        ``u = Bᵀτ``, the actuated entries of ``τ``, exactly (no LAPACK call, whose rounding depends on the CPU)."""
        return np.asarray(tau, float)[self.actuated].copy()

    def gravity_compensation(self, q: np.ndarray) -> np.ndarray:
        """Least-squares ``u`` with ``B u ≈ g(q)`` (exact for fully actuated arms): `actuated_part` of ``g(q)``."""
        return self.actuated_part(pin.computeGeneralizedGravity(self.model, self.data, q))

    def neutral(self) -> np.ndarray:
        return pin.neutral(self.model)
