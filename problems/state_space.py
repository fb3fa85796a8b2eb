"""State manifolds: `⊕` (integrate) and `⊖` (difference), symbolic and batched numeric.

A state space exposes both a CasADi symbolic form (used to build derivatives in
tangent coordinates, so every Jacobian the solvers see is taken on the manifold)
and batched numeric forms over arrays of shape ``(M, nx)``.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from functools import cached_property

import casadi as ca
import numpy as np

from problems.buffered import BufferedFunction


class StateSpace(ABC):
    """Base class: subclasses implement the symbolic operations; numerics are derived."""

    nx: int
    ndx: int

    @abstractmethod
    def integrate_sym(self, x: ca.SX, dx: ca.SX) -> ca.SX:
        """Symbolic ``x ⊕ dx``."""

    @abstractmethod
    def difference_sym(self, x0: ca.SX, x1: ca.SX) -> ca.SX:
        """Symbolic ``x1 ⊖ x0``."""

    @cached_property
    def integrate_fn(self) -> ca.Function:
        x, dx = ca.SX.sym("x", self.nx), ca.SX.sym("dx", self.ndx)
        return ca.Function("integrate", [x, dx], [self.integrate_sym(x, dx)])

    @cached_property
    def difference_fn(self) -> ca.Function:
        x0, x1 = ca.SX.sym("x0", self.nx), ca.SX.sym("x1", self.nx)
        return ca.Function("difference", [x0, x1], [self.difference_sym(x0, x1)])

    def integrate(self, xs: np.ndarray, dxs: np.ndarray) -> np.ndarray:
        """Batched ``x ⊕ dx`` over the leading axis (or a single vector)."""
        return self._batched("integrate", self.integrate_fn, xs, dxs)

    def difference(self, x0s: np.ndarray, x1s: np.ndarray) -> np.ndarray:
        """Batched ``x1 ⊖ x0`` over the leading axis (or a single vector)."""
        return self._batched("difference", self.difference_fn, x0s, x1s)

    def _batched(self, kind: str, fn: ca.Function, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = 1 if a.ndim == 1 else a.shape[0]
        cache = self.__dict__.setdefault("_evaluators", {})  # one zero-copy evaluator per (operation, batch size)
        if (kind, n) not in cache:
            cache[(kind, n)] = BufferedFunction(fn.map(n), n)
        out = cache[(kind, n)](a, b)
        return out.ravel() if a.ndim == 1 else out


class VectorSpace(StateSpace):
    """Euclidean space R^n: `⊕` is `+`."""

    def __init__(self, n: int):
        self.nx = self.ndx = int(n)

    def integrate_sym(self, x, dx):
        return x + dx

    def difference_sym(self, x0, x1):
        return x1 - x0

    def integrate(self, xs, dxs):
        return np.asarray(xs, float) + dxs

    def difference(self, x0s, x1s):
        return np.asarray(x1s, float) - x0s


class RobotStateSpace(StateSpace):
    """``x = (q, v, w)``: configuration on the robot's manifold, velocity, and ``n_extra``
    Euclidean components (contact impulses of the constrained variational integrator)."""

    def __init__(self, dynamics, n_extra: int = 0):
        self.dyn = dynamics
        self.nq, self.nv, self.n_extra = dynamics.nq, dynamics.nv, int(n_extra)
        self.nx = self.nq + self.nv + self.n_extra
        self.ndx = 2 * self.nv + self.n_extra

    def split(self, x):
        """(q, v, w) views of a state (symbolic or numeric)."""
        nq, nv = self.nq, self.nv
        return x[:nq], x[nq:nq + nv], x[nq + nv:]

    def integrate_sym(self, x, dx):
        q, v, w = self.split(x)
        nv = self.nv
        return ca.vertcat(self.dyn.integrate(q, dx[:nv]), v + dx[nv:2 * nv], w + dx[2 * nv:])

    def difference_sym(self, x0, x1):
        q0, v0, w0 = self.split(x0)
        q1, v1, w1 = self.split(x1)
        return ca.vertcat(self.dyn.difference(q0, q1), v1 - v0, w1 - w0)
