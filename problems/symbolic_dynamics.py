"""CasADi (SX) rigid-body dynamics built directly from a Pinocchio model.

The PyPI ``pin`` wheel ships without Pinocchio's CasADi scalar bindings, so the
algorithms needed by the benchmark (kinematics, RNEA, CRBA, ABA, energies and the
configuration-space Lie-group operations) are re-implemented here on CasADi SX,
following Pinocchio's conventions exactly:

* an SE(3) placement ``(R, p)`` maps child coordinates to parent ones,
  ``x_parent = R x_child + p``;
* spatial motions are 6-vectors ``(linear; angular)`` expressed at the origin of
  the body frame, spatial forces are ``(force; torque)``;
* body ``i`` is placed as ``oMi = oM_parent * jointPlacement[i] * jMi(q)``;
* gravity enters RNEA/ABA as the base acceleration ``-model.gravity``.

Spatial vectors are kept as 6x1 SX columns and rotations as 3x3 SX matrices; the
algorithms only use 3x3 rotations and cross products (never dense 6x6 spatial
transforms) so that the generated expressions stay compact.
"""

from __future__ import annotations

import functools
import math
from fractions import Fraction
from typing import Callable, Sequence, Union

import casadi as ca
import numpy as np
import pinocchio

ArrayLike = Union[ca.SX, ca.DM, np.ndarray, Sequence[float]]
Placement = tuple[ca.SX, ca.SX]  # (R 3x3, p 3x1)

_REVOLUTE_AXIS = {
    "JointModelRX": 0,
    "JointModelRY": 1,
    "JointModelRZ": 2,
    "JointModelRUBX": 0,
    "JointModelRUBY": 1,
    "JointModelRUBZ": 2,
}
_CONTINUOUS = {"JointModelRUBX", "JointModelRUBY", "JointModelRUBZ"}
_FREE_FLYER = "JointModelFreeFlyer"

# Small-angle switch points.  Each Taylor series below is truncated so that its
# remainder is < 1e-19 inside its branch, while the closed forms are only used
# away from their removable singularity, where cancellation costs at most
# ~1e-14 in values and stays benign for first/second derivatives.
_TAYLOR_T2 = 1e-2  # on theta^2 (theta = rotation angle)
_TAYLOR_X2 = 2.5e-3  # on tan(theta/2)^2 for the quaternion log


# --------------------------------------------------------------------------- #
# Small helpers: conversion, 3D algebra, quaternions
# --------------------------------------------------------------------------- #
def _as_sx(x: ArrayLike, n: int, name: str) -> ca.SX:
    """Return ``x`` as an n x 1 SX column (DM / numpy / lists become constants)."""
    if isinstance(x, ca.MX):
        raise TypeError(f"{name}: MX is not supported, pass SX (or numeric) input")
    if not isinstance(x, ca.SX):
        x = ca.SX(ca.DM(np.asarray(x, dtype=float).reshape(-1, 1)))
    if x.numel() != n:
        raise ValueError(f"{name}: expected {n} entries, got shape {x.shape}")
    return ca.reshape(x, n, 1)


def _traced_once(*arg_names: str) -> Callable:
    """Build a whole-body algorithm once per model, not once per use.

    Building RNEA/ABA from Python, one SX operation at a time, costs 0.1–0.25 s for the UR5,
    and a transcription used it twice to eight times (RK4). The decorated algorithm is traced
    once on fresh symbols into a ``casadi.Function`` (per `SymbolicDynamics`); every call then
    evaluates that function on its arguments, which inlines the same operations into the
    caller's SX graph (same operation count, same values; the order of the graph's nodes may
    differ, so compiled-code cache keys differ from a graph built in place). ``arg_names``: the
    arguments' sizes, ``q`` → ``nq``, anything else → ``nv``.
    """
    def decorate(algorithm):
        @functools.wraps(algorithm)
        def traced(self, *args):
            sizes = [self.nq if n == "q" else self.nv for n in arg_names]
            fn = self._trace(algorithm.__name__, [ca.SX.sym(n, k) for n, k in zip(arg_names, sizes)],
                             lambda *syms: [algorithm(self, *syms)])
            return fn(*[_as_sx(a, k, n) for a, k, n in zip(args, sizes, arg_names)])
        return traced
    return decorate


_SHARED: dict[str, "SymbolicDynamics"] = {}


def shared_symbolic_dynamics(model: pinocchio.Model, key: str) -> "SymbolicDynamics":
    """The process's `SymbolicDynamics` of the model whose content is ``key``
    (`problems.robot.model_fingerprint`), so that the traced algorithms are built once per robot per
    process, not once per run of a sweep."""
    if key not in _SHARED:
        _SHARED[key] = SymbolicDynamics(model.copy())
    return _SHARED[key]


def _const(a: np.ndarray) -> ca.SX:
    """Numeric constant as SX (exact zeros then simplify away in products)."""
    a = np.asarray(a, dtype=float)
    return ca.SX(ca.DM(a.reshape(a.shape[0], -1)))


def _cross(a: ca.SX, b: ca.SX) -> ca.SX:
    return ca.vertcat(
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def _dot(a: ca.SX, b: ca.SX) -> ca.SX:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _skew(a: ca.SX) -> ca.SX:
    z = ca.SX(0)
    return ca.vertcat(
        ca.horzcat(z, -a[2], a[1]),
        ca.horzcat(a[2], z, -a[0]),
        ca.horzcat(-a[1], a[0], z),
    )


def _sym3(f) -> ca.SX:
    """Build a symmetric 3x3 matrix from its upper triangle ``f(i, j)``, i <= j.

    Only 6 of the 9 entries are computed, which matters for the articulated
    inertias of ABA (the lower triangle would be a duplicate expression graph).
    """
    e = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            e[i][j] = e[j][i] = f(i, j)
    return ca.vertcat(*[ca.horzcat(*row) for row in e])


def _congruence(R: ca.SX, S: ca.SX) -> ca.SX:
    """R S R^T for symmetric S."""
    T = ca.mtimes(R, S)
    return _sym3(lambda i, j: ca.dot(T[i, :], R[j, :]))


def _quat_to_matrix(q: ca.SX) -> ca.SX:
    """Rotation of quaternion (x, y, z, w), Eigen's formula (no normalisation)."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


def _quat_mul(a: ca.SX, b: ca.SX) -> ca.SX:
    """Hamilton product of (x, y, z, w) quaternions."""
    av, aw, bv, bw = a[:3], a[3], b[:3], b[3]
    return ca.vertcat(aw * bv + bw * av + _cross(av, bv), aw * bw - _dot(av, bv))


def _quat_conj(q: ca.SX) -> ca.SX:
    return ca.vertcat(-q[:3], q[3])


def _rot_axis(axis: int, c: ca.SX, s: ca.SX) -> ca.SX:
    """Rotation about a coordinate axis given (cos, sin)."""
    one, z = ca.SX(1), ca.SX(0)
    if axis == 0:
        rows = [(one, z, z), (z, c, -s), (z, s, c)]
    elif axis == 1:
        rows = [(c, z, s), (z, one, z), (-s, z, c)]
    else:
        rows = [(c, -s, z), (s, c, z), (z, z, one)]
    return ca.vertcat(*[ca.horzcat(*r) for r in rows])


# --------------------------------------------------------------------------- #
# Smooth small-angle functions (safe values AND derivatives at zero)
# --------------------------------------------------------------------------- #
def _horner(x: ca.SX, coeffs: Sequence[float]) -> ca.SX:
    acc = ca.SX(coeffs[-1])
    for c in reversed(coeffs[:-1]):
        acc = acc * x + c
    return acc


def _even_fn(t2: ca.SX, series: Sequence[float], closed_form) -> ca.SX:
    """Evaluate an even analytic function of theta given theta^2.

    SX ``if_else`` evaluates both branches (and their derivatives) and zeroes the
    untaken one; a 0 * inf from the untaken branch would still give NaN, so the
    closed form only ever sees a safe, well-inside-its-domain argument.
    """
    small = t2 < _TAYLOR_T2
    t2_safe = ca.if_else(small, 1.0, t2)
    return ca.if_else(small, _horner(t2, series), closed_form(t2_safe))


def _series(term) -> list[float]:
    return [float(term(k)) for k in range(7)]


# Coefficients of the series in theta^2.
_COS_HALF = _series(lambda k: Fraction((-1) ** k, 4**k * math.factorial(2 * k)))
_SINC_HALF = _series(lambda k: Fraction((-1) ** k, 2 ** (2 * k + 1) * math.factorial(2 * k + 1)))
_V_A = _series(lambda k: Fraction((-1) ** k, math.factorial(2 * k + 2)))  # (1-cos t)/t^2
_V_B = _series(lambda k: Fraction((-1) ** k, math.factorial(2 * k + 3)))  # (t-sin t)/t^3
_ATAN_X = [(-1) ** k / (2 * k + 1) for k in range(9)]  # atan(x)/x in x^2
# (1 - (t/2)cot(t/2)) / t^2 = -sum_{k>=1} (-1)^k B_2k t^(2k-2) / (2k)!
_BERNOULLI = [Fraction(1, 6), Fraction(-1, 30), Fraction(1, 42), Fraction(-1, 30),
              Fraction(5, 66), Fraction(-691, 2730)]
_LOG_BETA = [float(-((-1) ** k) * b / math.factorial(2 * k)) for k, b in enumerate(_BERNOULLI, 1)]


def _exp_quat_and_v(w: ca.SX, v: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Quaternion of exp3(w) and translation V(w) v of exp6((v, w))."""
    t2 = _dot(w, w)
    c_half = _even_fn(t2, _COS_HALF, lambda s: ca.cos(0.5 * ca.sqrt(s)))
    sinc_half = _even_fn(t2, _SINC_HALF, lambda s: ca.sin(0.5 * ca.sqrt(s)) / ca.sqrt(s))
    a = _even_fn(t2, _V_A, lambda s: (1 - ca.cos(ca.sqrt(s))) / s)
    b = _even_fn(t2, _V_B, lambda s: (ca.sqrt(s) - ca.sin(ca.sqrt(s))) / (s * ca.sqrt(s)))
    wxv = _cross(w, v)
    trans = v + a * wxv + b * _cross(w, wxv)
    return ca.vertcat(sinc_half * w, c_half), trans


def _log_quat(q: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Log of a (unit) quaternion: rotation vector w and the two log6 coefficients.

    Returns ``(w, alpha, beta)`` with ``V^{-1}(w) p = alpha p - w x p / 2 + beta (w.p) w``,
    ``alpha = (t/2) cot(t/2)`` and ``beta = (1 - alpha) / t^2``.  ``q`` and ``-q``
    give the same result (the shortest rotation, angle in [0, pi]).
    """
    flip = q[3] < 0
    qv = ca.if_else(flip, -q[:3], q[:3])
    qw = ca.if_else(flip, -q[3], q[3])
    n2 = _dot(qv, qv)
    # f = 2 atan2(|qv|, qw) / |qv|; x = |qv|/qw = tan(t/2) is small near identity.
    small = n2 < _TAYLOR_X2 * qw * qw
    qw_small = ca.if_else(small, qw, 1.0)
    n_large = ca.sqrt(ca.if_else(small, 1.0, n2))
    f = ca.if_else(
        small,
        2.0 / qw_small * _horner(n2 / (qw_small * qw_small), _ATAN_X),
        2.0 * ca.atan2(n_large, qw) / n_large,
    )
    w = f * qv
    alpha = 0.5 * f * qw  # = (t/2)/tan(t/2), smooth since f is
    t2 = f * f * n2
    small_t = t2 < _TAYLOR_T2
    beta = ca.if_else(
        small_t, _horner(t2, _LOG_BETA), (1.0 - alpha) / ca.if_else(small_t, 1.0, t2)
    )
    return w, alpha, beta


# --------------------------------------------------------------------------- #
# Spatial algebra on 6x1 (linear; angular) columns
# --------------------------------------------------------------------------- #
def _act_inv_motion(R: ca.SX, p: ca.SX, m: ca.SX) -> ca.SX:
    """M.actInv(motion): parent -> child coordinates."""
    return ca.vertcat(ca.mtimes(R.T, m[:3] - _cross(p, m[3:])), ca.mtimes(R.T, m[3:]))


def _act_force(R: ca.SX, p: ca.SX, f: ca.SX) -> ca.SX:
    """M.act(force): child -> parent coordinates."""
    lin = ca.mtimes(R, f[:3])
    return ca.vertcat(lin, _cross(p, lin) + ca.mtimes(R, f[3:]))


def _unit6(row: int, x: ca.SX) -> ca.SX:
    """6-vector with x at position row and exact zeros elsewhere (revolute S * qdot)."""
    out = [ca.SX(0)] * 6
    out[row] = x
    return ca.vertcat(*out)


def _motion_cross(v: ca.SX, m: ca.SX) -> ca.SX:
    """v x m (motion cross product)."""
    return ca.vertcat(_cross(v[3:], m[:3]) + _cross(v[:3], m[3:]), _cross(v[3:], m[3:]))


def _motion_cross_force(v: ca.SX, f: ca.SX) -> ca.SX:
    """v x* f (dual cross product)."""
    return ca.vertcat(_cross(v[3:], f[:3]), _cross(v[3:], f[3:]) + _cross(v[:3], f[:3]))


class _RigidInertia:
    """Rigid-body inertia as (mass m, first moment h = m c, rotational inertia about origin I_o).

    This parametrisation is linear under summation (composite inertias) and has a
    closed-form change of frame, so CRBA never needs 6x6 products.
    """

    def __init__(self, m: ca.SX, h: ca.SX, Io: ca.SX) -> None:
        self.m, self.h, self.Io = m, h, Io

    @staticmethod
    def from_pinocchio(I: pinocchio.Inertia) -> "_RigidInertia":
        c = np.asarray(I.lever, dtype=float)
        m = float(I.mass)
        # |c|² summed in this order, not by `c @ c`: NumPy's dot calls OpenBLAS, whose kernels round this sum
        # differently from one CPU to another (the double pendulum's under SkylakeX), hence other SX constants
        cc = float(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
        Io = np.asarray(I.inertia, dtype=float) + m * (cc * np.eye(3) - np.outer(c, c))
        return _RigidInertia(ca.SX(m), _const(m * c), _const(Io))

    def mul(self, v: ca.SX) -> ca.SX:
        """I * v (momentum of the motion v)."""
        lin, ang = v[:3], v[3:]
        return ca.vertcat(self.m * lin - _cross(self.h, ang), ca.mtimes(self.Io, ang) + _cross(self.h, lin))

    def __add__(self, o: "_RigidInertia") -> "_RigidInertia":
        return _RigidInertia(self.m + o.m, self.h + o.h, self.Io + o.Io)

    def act(self, R: ca.SX, p: ca.SX) -> "_RigidInertia":
        """Express in the parent frame: Io' = R Io R^T - [Rh]x[p]x - [p]x[Rh]x - m [p]x^2."""
        Rh = ca.mtimes(R, self.h)
        RIR = _congruence(R, self.Io)
        pd = _dot(p, Rh)
        pp = _dot(p, p)

        def entry(i: int, j: int) -> ca.SX:
            e = RIR[i, j] - (p[i] * Rh[j] + Rh[i] * p[j]) - self.m * p[i] * p[j]
            return e + 2 * pd + self.m * pp if i == j else e

        return _RigidInertia(self.m, Rh + self.m * p, _sym3(entry))

    def matrix6(self) -> "_Inertia6":
        return _Inertia6(self.m * ca.SX.eye(3), -_skew(self.h), self.Io)


class _Inertia6:
    """Symmetric 6x6 (articulated) inertia [[A, B], [B^T, C]] stored by blocks."""

    def __init__(self, A: ca.SX, B: ca.SX, C: ca.SX) -> None:
        self.A, self.B, self.C = A, B, C

    def full(self) -> ca.SX:
        return ca.vertcat(ca.horzcat(self.A, self.B), ca.horzcat(self.B.T, self.C))

    def mul(self, v: ca.SX) -> ca.SX:
        lin, ang = v[:3], v[3:]
        return ca.vertcat(ca.mtimes(self.A, lin) + ca.mtimes(self.B, ang),
                          ca.mtimes(self.B.T, lin) + ca.mtimes(self.C, ang))

    def __add__(self, o: "_Inertia6") -> "_Inertia6":
        return _Inertia6(self.A + o.A, self.B + o.B, self.C + o.C)

    def act(self, R: ca.SX, p: ca.SX) -> "_Inertia6":
        """X^T Ia X with X the parent->child motion transform of (R, p).

        Rotate the blocks, then shift by P = [p]x:
        A' = A1, B' = B1 - A1 P, C' = C1 + P B1 + (P B1)^T - P A1 P.
        """
        A1 = _congruence(R, self.A)
        B1 = ca.mtimes(ca.mtimes(R, self.B), R.T)
        C1 = _congruence(R, self.C)
        P = _skew(p)
        PB1 = ca.mtimes(P, B1)
        PA1P = _congruence(P, A1)  # P A1 P = -(P A1 P^T)
        C2 = _sym3(lambda i, j: C1[i, j] + PB1[i, j] + PB1[j, i] + PA1P[i, j])
        return _Inertia6(A1, B1 - ca.mtimes(A1, P), C2)


def _ldl_solve(A: ca.SX, b: ca.SX) -> ca.SX:
    """Solve A x = b for a small symmetric positive-definite SX matrix (LDL^T, no pivoting).

    Used for the 6x6 articulated inertia of a free-flyer in ABA; an explicit
    factorisation keeps the expression graph far smaller than casadi's generic inverse.
    """
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    D = [None] * n
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d = d - L[j][k] * L[j][k] * D[k]
        D[j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k] * D[k]
            L[i][j] = s / d
    y = [None] * n
    for i in range(n):
        s = b[i]
        for k in range(i):
            s = s - L[i][k] * y[k]
        y[i] = s
    x = [None] * n
    for i in reversed(range(n)):
        s = y[i] / D[i]
        for k in range(i + 1, n):
            s = s - L[k][i] * x[k]
        x[i] = s
    return ca.vertcat(*x)


# --------------------------------------------------------------------------- #
# Public class
# --------------------------------------------------------------------------- #
class SymbolicDynamics:
    """CasADi SX rigid-body algorithms mirroring a Pinocchio model (same joints, placements, inertias, gravity)."""

    def __init__(self, model: pinocchio.Model) -> None:
        self.model = model
        self._traced: dict[str, ca.Function] = {}  # see `_traced_once`
        self.nq: int = int(model.nq)
        self.nv: int = int(model.nv)
        self.njoints: int = int(model.njoints)
        self._kinds: list[str] = [""]
        for i in range(1, self.njoints):
            name = model.joints[i].shortname()
            if name not in _REVOLUTE_AXIS and name != _FREE_FLYER:
                raise ValueError(
                    f"SymbolicDynamics: unsupported joint type '{name}' for joint "
                    f"'{model.names[i]}' (supported: {sorted(_REVOLUTE_AXIS)} + {_FREE_FLYER})"
                )
            self._kinds.append(name)
        self._parents = [int(j) for j in model.parents]
        self._idx_q = [int(j) for j in model.idx_qs]
        self._idx_v = [int(j) for j in model.idx_vs]
        self._placements = [
            (_const(model.jointPlacements[i].rotation), _const(model.jointPlacements[i].translation))
            for i in range(self.njoints)
        ]
        self._inertias = [_RigidInertia.from_pinocchio(model.inertias[i]) for i in range(self.njoints)]
        self._masses = [float(model.inertias[i].mass) for i in range(self.njoints)]
        self._levers = [np.asarray(model.inertias[i].lever, dtype=float) for i in range(self.njoints)]
        self._gravity = np.concatenate([np.asarray(model.gravity.linear), np.asarray(model.gravity.angular)])

    # ------------------------------------------------------------------ joints
    def _v_cols(self, i: int) -> list[int]:
        """Rows of the 6-vector spanned by joint i's motion subspace S (S is a selection)."""
        kind = self._kinds[i]
        return list(range(6)) if kind == _FREE_FLYER else [3 + _REVOLUTE_AXIS[kind]]

    def _joint_transform(self, i: int, q: ca.SX) -> Placement:
        """jMi(q) for joint i."""
        kind, iq = self._kinds[i], self._idx_q[i]
        if kind == _FREE_FLYER:
            return _quat_to_matrix(q[iq + 3: iq + 7]), q[iq: iq + 3]
        axis = _REVOLUTE_AXIS[kind]
        if kind in _CONTINUOUS:
            c, s = q[iq], q[iq + 1]  # Pinocchio uses (cos, sin) as given, unnormalised
        else:
            c, s = ca.cos(q[iq]), ca.sin(q[iq])
        return _rot_axis(axis, c, s), ca.SX.zeros(3, 1)

    def _joint_motion(self, i: int, x: ca.SX) -> ca.SX:
        """S_i * x_i as a 6-vector (x is a full nv vector)."""
        iv = self._idx_v[i]
        if self._kinds[i] == _FREE_FLYER:
            return x[iv: iv + 6]
        return _unit6(self._v_cols(i)[0], x[iv])

    def _local_placements(self, q: ca.SX) -> list[Placement]:
        """liMi = jointPlacement[i] * jMi(q) for every joint (index 0 unused)."""
        out: list[Placement] = [(ca.SX.eye(3), ca.SX.zeros(3, 1))]
        for i in range(1, self.njoints):
            Rp, pp = self._placements[i]
            Rj, pj = self._joint_transform(i, q)
            out.append((ca.mtimes(Rp, Rj), pp + ca.mtimes(Rp, pj)))
        return out

    def _world_placements(self, q: ca.SX) -> list[Placement]:
        """oMi for every joint, index 0 = identity (universe)."""
        loc = self._local_placements(q)
        out: list[Placement] = [loc[0]]
        for i in range(1, self.njoints):
            R0, p0 = out[self._parents[i]]
            R, p = loc[i]
            out.append((ca.mtimes(R0, R), p0 + ca.mtimes(R0, p)))
        return out

    def _velocities(self, loc: list[Placement], v: ca.SX) -> list[ca.SX]:
        """Body spatial velocities in local frames (index 0 = universe, zero)."""
        vel = [ca.SX.zeros(6, 1)]
        for i in range(1, self.njoints):
            vj = self._joint_motion(i, v)
            lam = self._parents[i]
            vel.append(vj if lam == 0 else _act_inv_motion(*loc[i], vel[lam]) + vj)
        return vel

    # ------------------------------------------------------------- Lie groups
    def integrate(self, q: ArrayLike, dq: ArrayLike) -> ca.SX:
        """q ⊕ dq, == pinocchio.integrate(model, q, dq)."""
        q, dq = _as_sx(q, self.nq, "q"), _as_sx(dq, self.nv, "dq")
        out: list = [None] * self.nq
        for i in range(1, self.njoints):
            kind, iq, iv = self._kinds[i], self._idx_q[i], self._idx_v[i]
            if kind == _FREE_FLYER:
                p0, quat0 = q[iq: iq + 3], q[iq + 3: iq + 7]
                dquat, trans = _exp_quat_and_v(dq[iv + 3: iv + 6], dq[iv: iv + 3])
                p1 = p0 + ca.mtimes(_quat_to_matrix(quat0), trans)
                quat1 = _quat_mul(quat0, dquat)
                # Pinocchio goes through a rotation matrix and picks the quaternion
                # sign with non-negative dot to quat0; that dot equals |quat0|^2 dquat_w.
                quat1 = ca.if_else(dquat[3] < 0, -quat1, quat1)
                # Pinocchio's first-order re-normalisation.
                quat1 = quat1 * (3.0 - ca.sumsqr(quat1)) / 2.0
                piece = ca.vertcat(p1, quat1)
            elif kind in _CONTINUOUS:
                c0, s0, w = q[iq], q[iq + 1], dq[iv]
                cw, sw = ca.cos(w), ca.sin(w)
                c1, s1 = cw * c0 - sw * s0, sw * c0 + cw * s0
                scale = (3.0 - (c1 * c1 + s1 * s1)) / 2.0  # same first-order renormalisation
                piece = ca.vertcat(c1 * scale, s1 * scale)
            else:
                piece = q[iq] + dq[iv]
            for k in range(piece.numel()):
                out[iq + k] = piece[k]
        return ca.vertcat(*out)

    def difference(self, q0: ArrayLike, q1: ArrayLike) -> ca.SX:
        """q1 ⊖ q0 (tangent at q0), == pinocchio.difference(model, q0, q1)."""
        q0, q1 = _as_sx(q0, self.nq, "q0"), _as_sx(q1, self.nq, "q1")
        out: list = [None] * self.nv
        for i in range(1, self.njoints):
            kind, iq, iv = self._kinds[i], self._idx_q[i], self._idx_v[i]
            if kind == _FREE_FLYER:
                quat0, quat1 = q0[iq + 3: iq + 7], q1[iq + 3: iq + 7]
                # log6(M0^{-1} M1): relative rotation as a quaternion, relative
                # translation expressed in frame 0.
                p = ca.mtimes(_quat_to_matrix(quat0).T, q1[iq: iq + 3] - q0[iq: iq + 3])
                w, alpha, beta = _log_quat(_quat_mul(_quat_conj(quat0), quat1))
                lin = alpha * p - 0.5 * _cross(w, p) + beta * _dot(w, p) * w
                piece = ca.vertcat(lin, w)
            elif kind in _CONTINUOUS:
                c0, s0, c1, s1 = q0[iq], q0[iq + 1], q1[iq], q1[iq + 1]
                piece = ca.atan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
            else:
                piece = q1[iq] - q0[iq]
            for k in range(piece.numel()):
                out[iv + k] = piece[k]
        return ca.vertcat(*out)

    # ------------------------------------------------------------- kinematics
    def _trace(self, key: str, syms: list[ca.SX], build) -> ca.Function:
        """The function ``key`` of ``syms`` -> ``build(*syms)``, traced on first use and kept (`_traced_once`)."""
        fn = self._traced.get(key)
        if fn is None:
            fn = self._traced[key] = ca.Function(key, syms, build(*syms))
        return fn

    def joint_placements(self, q: ArrayLike) -> list[Placement]:
        """World placements oMi (R, p) of joints 1..njoints-1."""
        return self._world_placements(_as_sx(q, self.nq, "q"))[1:]

    def frame_placement(self, q: ArrayLike, frame_id: int) -> Placement:
        """(R, p) == data.oMf[frame_id] after updateFramePlacements; traced once per frame, like the
        `_traced_once` algorithms (a transcription places the waypoint frames three times, ~7 ms each on the UR5)."""
        fid = int(frame_id)
        fn = self._trace(f"frame_placement_{fid}", [ca.SX.sym("q", self.nq)],
                         lambda qs: list(self._frame_placement(qs, fid)))
        R, p = fn(_as_sx(q, self.nq, "q"))
        return R, p

    def _frame_placement(self, q: ca.SX, frame_id: int) -> Placement:
        frame = self.model.frames[frame_id]
        # Only the chain to the frame's joint is needed.
        R, p = ca.SX.eye(3), ca.SX.zeros(3, 1)
        chain = []
        j = int(frame.parentJoint)
        while j > 0:
            chain.append(j)
            j = self._parents[j]
        for j in reversed(chain):
            Rp, pp = self._placements[j]
            Rj, pj = self._joint_transform(j, q)
            Rl, pl = ca.mtimes(Rp, Rj), pp + ca.mtimes(Rp, pj)
            R, p = ca.mtimes(R, Rl), p + ca.mtimes(R, pl)
        Rf, pf = _const(frame.placement.rotation), _const(frame.placement.translation)
        return ca.mtimes(R, Rf), p + ca.mtimes(R, pf)

    def frame_velocity(self, q: ArrayLike, v: ArrayLike, frame_id: int) -> ca.SX:
        """Spatial velocity (linear; angular) of a frame in its LOCAL frame."""
        q, v = _as_sx(q, self.nq, "q"), _as_sx(v, self.nv, "v")
        frame = self.model.frames[frame_id]
        j = int(frame.parentJoint)
        if j == 0:
            return ca.SX.zeros(6, 1)
        vel = self._velocities(self._local_placements(q), v)[j]
        return _act_inv_motion(_const(frame.placement.rotation), _const(frame.placement.translation), vel)

    # --------------------------------------------------------------- dynamics
    @_traced_once("q", "v", "a")
    def rnea(self, q: ArrayLike, v: ArrayLike, a: ArrayLike) -> ca.SX:
        """Inverse dynamics tau = M(q) a + C(q, v) v + g(q), == pinocchio.rnea."""
        q = _as_sx(q, self.nq, "q")
        v, a = _as_sx(v, self.nv, "v"), _as_sx(a, self.nv, "a")
        loc = self._local_placements(q)
        a_base = _const(-self._gravity)  # gravity as a fictitious base acceleration
        vel = self._velocities(loc, v)
        acc: list = [a_base] * self.njoints
        forces: list = [None] * self.njoints
        for i in range(1, self.njoints):
            lam = self._parents[i]
            vj = self._joint_motion(i, v)
            acc[i] = (_act_inv_motion(*loc[i], acc[lam]) + self._joint_motion(i, a)
                      + _motion_cross(vel[i], vj))
            I = self._inertias[i]
            forces[i] = I.mul(acc[i]) + _motion_cross_force(vel[i], I.mul(vel[i]))
        tau: list = [None] * self.nv
        for i in range(self.njoints - 1, 0, -1):
            for k, row in enumerate(self._v_cols(i)):
                tau[self._idx_v[i] + k] = forces[i][row]
            lam = self._parents[i]
            if lam > 0:
                forces[lam] = forces[lam] + _act_force(*loc[i], forces[i])
        return ca.vertcat(*tau)

    @_traced_once("q")
    def mass_matrix(self, q: ArrayLike) -> ca.SX:
        """Joint-space inertia matrix (full, symmetric), == pinocchio.crba."""
        q = _as_sx(q, self.nq, "q")
        loc = self._local_placements(q)
        comp = list(self._inertias)
        M = [[ca.SX(0)] * self.nv for _ in range(self.nv)]
        for i in range(self.njoints - 1, 0, -1):
            cols_i = self._v_cols(i)
            for k, row_i in enumerate(cols_i):
                unit = [0.0] * 6
                unit[row_i] = 1.0
                F = comp[i].mul(_const(np.array(unit)))  # Ic_i S_i[:, k]
                ci = self._idx_v[i] + k
                j = i
                while j > 0:
                    for l, row_j in enumerate(self._v_cols(j)):
                        rj = self._idx_v[j] + l
                        M[rj][ci] = M[ci][rj] = F[row_j]
                    if self._parents[j] == 0:
                        break
                    F = _act_force(*loc[j], F)
                    j = self._parents[j]
            lam = self._parents[i]
            if lam > 0:
                comp[lam] = comp[lam] + comp[i].act(*loc[i])
        return ca.vertcat(*[ca.horzcat(*row) for row in M])

    def nonlinear_effects(self, q: ArrayLike, v: ArrayLike) -> ca.SX:
        """C(q, v) v + g(q), == pinocchio.nonLinearEffects."""
        return self.rnea(q, v, np.zeros(self.nv))

    def gravity_torque(self, q: ArrayLike) -> ca.SX:
        """g(q), == pinocchio.computeGeneralizedGravity."""
        return self.rnea(q, np.zeros(self.nv), np.zeros(self.nv))

    @_traced_once("q", "v", "tau")
    def aba(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike) -> ca.SX:
        """Forward dynamics by Featherstone's articulated-body algorithm, == pinocchio.aba."""
        q = _as_sx(q, self.nq, "q")
        v, tau = _as_sx(v, self.nv, "v"), _as_sx(tau, self.nv, "tau")
        n = self.njoints
        loc = self._local_placements(q)
        vel = self._velocities(loc, v)
        bias_acc: list = [None] * n  # c_i = v_i x v_J
        Ia: list = [None] * n
        pA: list = [None] * n
        # Pass 1: bias accelerations and forces.
        for i in range(1, n):
            vj = self._joint_motion(i, v)
            bias_acc[i] = _motion_cross(vel[i], vj)
            I = self._inertias[i]
            Ia[i] = I.matrix6()
            pA[i] = _motion_cross_force(vel[i], I.mul(vel[i]))
        # Pass 2: articulated inertias, leaf to root.
        U: list = [None] * n
        D: list = [None] * n
        u: list = [None] * n
        for i in range(n - 1, 0, -1):
            lam = self._parents[i]
            iv = self._idx_v[i]
            if self._kinds[i] == _FREE_FLYER:
                # S = I6: U = D = Ia, the articulated inertia passed to the parent
                # vanishes and the transmitted force is exactly tau_i.
                u[i] = tau[iv: iv + 6] - pA[i]
                if lam > 0:
                    pA[lam] = pA[lam] + _act_force(*loc[i], tau[iv: iv + 6])
                continue
            row = self._v_cols(i)[0]
            full = Ia[i].full()
            U[i] = full[:, row]
            D[i] = U[i][row]
            u[i] = tau[iv] - pA[i][row]
            if lam > 0:
                UD = U[i] / D[i]
                IaA = _Inertia6(
                    _sym3(lambda r, c: Ia[i].A[r, c] - UD[r] * U[i][c]),
                    Ia[i].B - ca.mtimes(UD[:3], U[i][3:].T),
                    _sym3(lambda r, c: Ia[i].C[r, c] - UD[3 + r] * U[i][3 + c]),
                )
                pa = pA[i] + IaA.mul(bias_acc[i]) + UD * u[i]
                Ia[lam] = Ia[lam] + IaA.act(*loc[i])
                pA[lam] = pA[lam] + _act_force(*loc[i], pa)
        # Pass 3: accelerations, root to leaf (gravity as base acceleration).
        acc: list = [_const(-self._gravity)] * n
        qdd: list = [None] * self.nv
        for i in range(1, n):
            lam = self._parents[i]
            iv = self._idx_v[i]
            a_prime = _act_inv_motion(*loc[i], acc[lam]) + bias_acc[i]
            if self._kinds[i] == _FREE_FLYER:
                # qdd = Ia^{-1}(u - Ia a') and a_i = a' + qdd = Ia^{-1} u.
                acc[i] = _ldl_solve(Ia[i].full(), u[i])
                dd = acc[i] - a_prime
                for k in range(6):
                    qdd[iv + k] = dd[k]
            else:
                row = self._v_cols(i)[0]
                qi = (u[i] - ca.dot(U[i], a_prime)) / D[i]
                qdd[iv] = qi
                acc[i] = a_prime + _unit6(row, qi)
        return ca.vertcat(*qdd)

    # --------------------------------------------------------------- energies
    @_traced_once("q", "v")
    def kinetic_energy(self, q: ArrayLike, v: ArrayLike) -> ca.SX:
        """0.5 v^T M(q) v, == pinocchio.computeKineticEnergy."""
        q, v = _as_sx(q, self.nq, "q"), _as_sx(v, self.nv, "v")
        vel = self._velocities(self._local_placements(q), v)
        return 0.5 * sum((ca.dot(vel[i], self._inertias[i].mul(vel[i])) for i in range(1, self.njoints)),
                         ca.SX(0))

    @_traced_once("q")
    def potential_energy(self, q: ArrayLike) -> ca.SX:
        """-sum_i m_i g . com_i, == pinocchio.computePotentialEnergy."""
        q = _as_sx(q, self.nq, "q")
        oM = self._world_placements(q)
        g = _const(self._gravity[:3])
        pe = ca.SX(0)
        for i in range(1, self.njoints):
            R, p = oM[i]
            com = p + ca.mtimes(R, _const(self._levers[i]))
            pe = pe - self._masses[i] * _dot(com, g)
        return pe
