"""Forward simulation with any integrator: explicit schemes by their step map,
implicit ones by solving ``F(x, u, y) = 0`` for ``y`` with Newton's method on the
state manifold (``y ← y ⊕ δy``, ``F_y δy = −F`` in tangent coordinates).

`NewtonStepper` is the one-step solver of an integrator (its Newton iteration is
`problems.dynamics_solve.newton_solve`, which a solver's rollout uses on the OCP's
own dynamics rows); `simulate` rolls a control sequence out.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from problems.dynamics_solve import constant_velocity_guess, newton_solve


class NewtonFailure(RuntimeError):
    """Newton did not reach the tolerance; ``info`` holds the step's `StepInfo`."""

    def __init__(self, message: str, info: "StepInfo"):
        super().__init__(message)
        self.info = info


@dataclass
class StepInfo:
    converged: bool
    iterations: int
    residual: float  # ‖F(x, u, y)‖∞ at the returned y


@dataclass
class SimulationResult:
    xs: np.ndarray  # (n_done + 1, nx): the states reached (stops at a failed step)
    success: bool
    steps: list[StepInfo] = field(default_factory=list)
    failed_step: int | None = None  # index k of the step x_k -> x_{k+1} that failed
    message: str = ""

    @property
    def max_residual(self) -> float:
        return max((s.residual for s in self.steps), default=0.0)


class NewtonStepper:
    """Solves ``F(x, u, y) = 0`` for ``y`` (`newton_solve`: least squares, backtracking on ‖F‖₂).

    ``tol``: on ‖F‖∞; ``max_iter``: Newton iterations per step.
    """

    def __init__(self, robot, integrator, dt: float, spec=None, tol: float = 1e-10, max_iter: int = 50):
        self.robot, self.integrator, self.dt = robot, integrator, float(dt)
        self.tol, self.max_iter = float(tol), int(max_iter)
        self.space = integrator.state_space(robot, spec)
        sp = self.space
        if getattr(integrator, "explicit", False):
            self._step = integrator.step(robot, spec, dt)
            self._F = None
            return
        F = integrator.residual(robot, spec, dt)
        x, y, u = ca.SX.sym("x", sp.nx), ca.SX.sym("y", sp.nx), ca.SX.sym("u", robot.nu)
        dy = ca.SX.sym("dy", sp.ndx)
        r = F(x, u, sp.integrate_sym(y, dy))
        Jy = ca.substitute(ca.jacobian(r, dy), dy, ca.DM.zeros(sp.ndx))
        self._F = F
        self._FJ = ca.Function("F_and_Fy", [x, u, y], [F(x, u, y), Jy])

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Initial Newton guess: constant velocity (``q ⊕ dt v``, same ``v`` and extra entries)."""
        return constant_velocity_guess(self.space, x, self.dt)

    def step(self, x: np.ndarray, u: np.ndarray, y0: np.ndarray | None = None,
             raise_on_failure: bool = False) -> tuple[np.ndarray, StepInfo]:
        x, u = np.asarray(x, float), np.asarray(u, float)
        if self._F is None:
            return np.asarray(self._step(x, u)).ravel(), StepInfo(True, 0, 0.0)
        y = self.predict(x) if y0 is None else np.asarray(y0, float).copy()
        y, it, res = newton_solve(self._FJ, (x, u), y, self.space, self.tol, self.max_iter)
        info = StepInfo(converged=bool(res <= self.tol), iterations=it, residual=res)
        if raise_on_failure and not info.converged:
            raise NewtonFailure(f"Newton did not converge: |F|_inf = {res:.3e} > tol {self.tol:.1e} "
                                f"after {it} iterations", info)
        return y, info


def simulate(robot, integrator, x0: np.ndarray, us: np.ndarray, dt: float, spec=None, tol: float = 1e-10,
             max_iter: int = 50, raise_on_failure: bool = False) -> SimulationResult:
    """Roll ``us`` (shape (N, nu)) out from ``x0``. ``spec`` is passed to the integrator
    (needed by the constrained variational integrator: contact frames and targets).

    On a Newton failure, returns the states up to the failed step with ``success=False``
    and ``failed_step`` set, or raises `NewtonFailure` when ``raise_on_failure``."""
    stepper = NewtonStepper(robot, integrator, dt, spec=spec, tol=tol, max_iter=max_iter)
    us = np.atleast_2d(np.asarray(us, float))
    xs = [np.asarray(x0, float)]
    steps: list[StepInfo] = []
    for k, u in enumerate(us):
        y, info = stepper.step(xs[-1], u)
        steps.append(info)
        if not info.converged:
            msg = (f"step {k}: Newton did not converge (|F|_inf = {info.residual:.3e} > tol {tol:.1e} "
                   f"after {info.iterations} iterations)")
            if raise_on_failure:
                raise NewtonFailure(msg, info)
            return SimulationResult(np.array(xs), False, steps, failed_step=k, message=msg)
        xs.append(y)
    return SimulationResult(np.array(xs), True, steps)
