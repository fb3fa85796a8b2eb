"""Integrators turn continuous dynamics into implicit discrete dynamics ``F(x, u, y) = 0``."""
from __future__ import annotations

from abc import ABC, abstractmethod

import casadi as ca
import numpy as np

from problems.state_space import RobotStateSpace


class Integrator(ABC):
    """One integration scheme. ``residual`` is what the implicit transcription uses."""

    name: str = ""
    explicit: bool = False

    def __init__(self, **options):
        # no integrator has options today: an unknown key is a configuration error naming it
        if options:
            raise ValueError(f"unknown integrator option(s) {sorted(options)}: integrator={self.name} has no options")

    def check_problem(self, spec) -> None:
        """Raise ValueError when this integrator cannot transcribe ``spec`` (before any solve)."""

    def state_space(self, robot, spec) -> RobotStateSpace:
        return robot.state_space()

    def initial_state(self, robot, spec) -> np.ndarray:
        return np.asarray(spec.x0, float)

    @abstractmethod
    def residual_expr(self, robot, spec, x, u, y, dt):
        """Symbolic ``F(x, u, y)``; ``dt`` may be a number or a CasADi symbol (then one compiled
        function serves every time step)."""

    def residual(self, robot, spec, dt: float) -> ca.Function:
        """``F(x, u, y)`` as a CasADi function at a fixed ``dt``."""
        sp = self.state_space(robot, spec)
        x, y, u = ca.SX.sym("x", sp.nx), ca.SX.sym("y", sp.nx), ca.SX.sym("u", robot.nu)
        return ca.Function(f"{self.name}_F", [x, u, y], [self.residual_expr(robot, spec, x, u, y, dt)])


class ExplicitIntegrator(Integrator):
    """``y = φ(x, u)`` written implicitly as ``F = φ(x, u) ⊖ y``."""

    explicit = True

    @abstractmethod
    def step_sym(self, robot, x, u, dt: float):
        """Symbolic ``φ(x, u)``."""

    def step(self, robot, spec, dt: float) -> ca.Function:
        sp = self.state_space(robot, spec)
        x, u = ca.SX.sym("x", sp.nx), ca.SX.sym("u", robot.nu)
        return ca.Function(f"{self.name}_step", [x, u], [self.step_sym(robot, x, u, dt)])

    def residual_expr(self, robot, spec, x, u, y, dt):
        return self.state_space(robot, spec).difference_sym(y, self.step_sym(robot, x, u, dt))  # φ ⊖ y


def continuous_dynamics(robot, x, u):
    """Tangent-space state derivative (v, a) with a = ABA(q, v, B u)."""
    nq, nv = robot.nq, robot.nv
    q, v = x[:nq], x[nq:nq + nv]
    tau = ca.mtimes(ca.DM(robot.B), u)
    return ca.vertcat(v, robot.sym.aba(q, v, tau))
