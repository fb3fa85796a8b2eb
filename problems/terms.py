"""Cost and constraint terms: the vocabulary a task is written in.

A term is a residual ``r(q, v, u; target)``, the times at which it applies, and
whether it is a *hard* constraint (``r = 0``, or ``lower ≤ r ≤ upper`` when it has
bounds: an *inequality*) or a *penalty* (``w/2‖r‖²``, times Δt when it is a running
cost). The same terms are transcribed for IDDP
(hard constraints as constraints), turned into quadratic penalties for the
penalty-based baselines (paper eq. 32), or compiled into native Crocoddyl
residual models.
"""
from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

#: time value meaning "every running stage" (t = 0 … T−dt)
RUNNING = "running"


@dataclass
class Term(ABC):
    """Base term. ``times``: list of times in seconds (``T`` = the terminal node) or RUNNING."""

    name: str
    times: list[float] | str = RUNNING
    hard: bool = False
    weight: float = 1.0
    target: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: with ``upper``: the hard inequality ``lower ≤ r ≤ upper`` (one entry per residual row, ±inf for
    #: a one-sided bound); None on both = an equality (hard) or a penalty
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None

    #: whether the residual needs the control (then it cannot apply at the terminal node)
    uses_control = False

    @property
    def integral(self) -> bool:
        """Running penalties approximate ∫ w/2‖r‖² dt and are scaled by Δt."""
        return self.times == RUNNING

    @property
    def inequality(self) -> bool:
        """A hard box ``lower ≤ r ≤ upper`` (rather than ``r = 0`` or a penalty)."""
        return self.lower is not None or self.upper is not None

    def bounds(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` as float arrays of length ``n`` (a missing side is ∓inf)."""
        lo = np.full(n, -np.inf) if self.lower is None else np.broadcast_to(np.asarray(self.lower, float), (n,)).copy()
        up = np.full(n, np.inf) if self.upper is None else np.broadcast_to(np.asarray(self.upper, float), (n,)).copy()
        if np.isnan(lo).any() or np.isnan(up).any() or (lo > up).any():
            raise ValueError(f"term {self.name!r}: bounds must satisfy lower <= upper (no NaN), got {lo}, {up}")
        return lo, up

    @abstractmethod
    def residual(self, robot, q, v, u, target):
        """Symbolic residual (CasADi SX)."""


def _minus(r, target):
    """``r − target``; an empty target means zero."""
    return r - target if target.numel() else r


@dataclass
class ControlEffort(Term):
    """r = u (running cost ½ w ‖u‖² Δt)."""

    uses_control = True

    def residual(self, robot, q, v, u, target):
        return _minus(u, target)


@dataclass
class GravityCompensatedEffort(Term):
    """r = u − g(q): torque beyond gravity compensation (Crocoddyl's ResidualModelControlGrav),
    for fully actuated robots (``B = I``)."""

    uses_control = True

    def residual(self, robot, q, v, u, target):
        if robot.nu != robot.nv:
            raise ValueError(f"{type(self).__name__} needs a fully actuated robot; {robot.name} has nu={robot.nu}, nv={robot.nv}")
        return u - robot.sym.gravity_torque(q)


@dataclass
class JointVelocity(Term):
    """r = v − v̄ (zero by default: the robot at rest)."""

    def residual(self, robot, q, v, u, target):
        return _minus(v, target)


@dataclass
class ConfigurationTarget(Term):
    """r = q ⊖ q̄ on the configuration manifold (``selection`` keeps some tangent rows)."""

    selection: list[int] | None = None

    def residual(self, robot, q, v, u, target):
        r = robot.sym.difference(target, q)
        return r if self.selection is None else r[self.selection]


@dataclass
class FramePosition(Term):
    """r = p_frame(q) − p̄ (world frame), e.g. an end-effector waypoint."""

    frame: str = ""

    def residual(self, robot, q, v, u, target):
        _, p = robot.sym.frame_placement(q, robot.frame_id(self.frame))
        return p - target


@dataclass
class FrameVelocity(Term):
    """r = spatial velocity of the frame in its LOCAL frame (6: linear, angular), or its
    linear part only (``linear_only``); zero target."""

    frame: str = ""
    linear_only: bool = False

    def residual(self, robot, q, v, u, target):
        w = robot.sym.frame_velocity(q, v, robot.frame_id(self.frame))
        return w[:3] if self.linear_only else w


@dataclass
class JointPosition(Term):
    """r = q (the configuration vector itself), for joint position limits of a robot whose
    configuration is a vector space (no free-flyer, no continuous joint: nq = nv)."""

    def residual(self, robot, q, v, u, target):
        if robot.nq != robot.nv:
            raise ValueError(f"{type(self).__name__} needs nq = nv; {robot.name} has nq={robot.nq}, nv={robot.nv}")
        return _minus(q, target)


#: `residual_function`'s functions, by what they are made of: a sweep worker replays every run of a task with
#: the same terms and robot, and building them costs ~15 ms a run (UR5)
_RESIDUALS: dict[tuple, ca.Function] = {}


def residual_function(term: Term, robot, nq: int, nv: int, nu: int) -> ca.Function:
    """``r(q, v, u, target)`` as a CasADi function (built once per process for equal terms and robots: the
    target is an input, every other field of the term and the robot's model and actuation are the key)."""
    fields_ = tuple((f.name, repr(getattr(term, f.name))) for f in dataclasses.fields(term) if f.name != "target")
    # robot.sym is the process's one symbolic model per model content (problems/symbolic_dynamics.py)
    key = (type(term), fields_, int(np.size(term.target)), id(robot.sym), robot.B.tobytes(), nq, nv, nu)
    if key not in _RESIDUALS:
        q, v, u = ca.SX.sym("q", nq), ca.SX.sym("v", nv), ca.SX.sym("u", nu)
        tgt = ca.SX.sym("target", int(np.size(term.target)))
        _RESIDUALS[key] = ca.Function(term.name, [q, v, u, tgt], [term.residual(robot, q, v, u, tgt)])
    return _RESIDUALS[key]


@dataclass
class SelectedJointVelocity(Term):
    """r = v[selection] − v̄ (zero by default): some velocity coordinates only, e.g. the
    free-flyer base twist of a robot whose joint velocities the contacts determine."""

    selection: list[int] = field(default_factory=list)

    def residual(self, robot, q, v, u, target):
        if not self.selection:
            raise ValueError(f"term {self.name!r}: selection must list at least one velocity index")
        r = v[self.selection]
        return _minus(r, target)
