"""The local model DDP iterates on (solvers/ddp.py): the linearized dynamics through the implicit-function
theorem and the residual Gauss–Newton cost Hessian."""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from problems.buffered import BufferedFunction
from problems.fused import fused_derivatives
from problems.ocp import OCP
from problems.spec import box_distance, term_schedule


# -- linearized dynamics -----------------------------------------------------------------
@dataclass
class Linearization:
    """Stage models of one iterate: costs (Gauss–Newton in the dynamics) and explicit dynamics."""

    cost: float
    lx: np.ndarray  # (N, ndx)
    lu: np.ndarray  # (N, nu)
    Lxx: np.ndarray  # (N, ndx, ndx)
    Lxu: np.ndarray  # (N, ndx, nu)
    Luu: np.ndarray  # (N, nu, nu)
    hx: np.ndarray  # (ndx,)
    hxx: np.ndarray  # (ndx, ndx)
    fx: np.ndarray  # (N, ndx, ndx)
    fu: np.ndarray  # (N, ndx, nu)
    fs: np.ndarray  # (N + 1, ndx): fs[0] = x̄0 ⊖ x0, fs[t+1] = gap of stage t


class ResidualGaussNewton:
    """The cost Hessian model Crocoddyl uses: with the stage cost written ``ℓ_t = ‖R_t(x, u)‖²``
    (every term ``c‖r‖²`` contributes the rows ``√c·r``), ``ℓ'' ≈ 2 J_Rᵀ J_R`` in tangent
    coordinates; likewise ``h'' ≈ 2 J_{R_N}ᵀ J_{R_N}`` at the terminal node.

    The residuals are the spec's own terms, weighted exactly as
    ``transcribe(..., hard_as_penalty=True)`` weights them: both read `problems.spec.term_schedule`
    (hard: ``w_g``; soft: ``w/2``, times ``dt`` when running); tests/test_ddp.py checks ``Σ‖R‖² = ℓ``
    with `check` at random points.
    """

    def __init__(self, spec, ocp: OCP, dt: float, penalty_weight: float):
        robot, sp = spec.robot, ocp.space
        nq, nv, nu, ndx, N = robot.nq, robot.nv, ocp.nu, sp.ndx, ocp.N
        x, dx, u, du = ca.SX.sym("x", sp.nx), ca.SX.sym("dx", ndx), ca.SX.sym("u", nu), ca.SX.sym("du", nu)
        xe, ue = sp.integrate_sym(x, dx), u + du
        q, v = xe[:nq], xe[nq:nq + nv]
        run, fin, wsyms, weights = [], [], [], []
        for sched in term_schedule(spec, dt, hard_as_penalty=True, penalty_weight=penalty_weight, N=N):
            term = sched.term
            target = ca.DM(np.asarray(term.target, float).ravel())
            if sched.running:  # per-stage weight √(c·scale) on the active stages, 0 elsewhere
                w = ca.SX.sym(f"{term.name}_w")
                wsyms.append(w)
                r = term.residual(robot, q, v, ue, target)
                run.append(w * (box_distance(term, r) if term.inequality else r))
                col = np.zeros(N)
                col[list(sched.running)] = math.sqrt(sched.running_weight(dt))
                weights.append(col)
            if sched.terminal:
                fin.append(math.sqrt(sched.coefficient) * term.residual(robot, q, v, ca.DM.zeros(nu), target))
        self.W = np.stack(weights, axis=1) if weights else np.zeros((N, 0))
        z = ca.vertcat(dx, du)
        R = ca.vertcat(*run) if run else ca.SX(0, 1)
        RT = ca.vertcat(*fin) if fin else ca.SX(0, 1)
        J, JT = ca.jacobian(R, z), ca.jacobian(RT, dx)
        G = ca.substitute(ca.vertcat(ca.sumsqr(R), ca.vec(2 * ca.mtimes(J.T, J))), z, ca.DM.zeros(z.shape))
        GT = ca.substitute(ca.vertcat(ca.sumsqr(RT), ca.vec(2 * ca.mtimes(JT.T, JT))), dx, ca.DM.zeros(ndx))
        wv = ca.vertcat(*wsyms) if wsyms else ca.SX.sym("w", 0)
        stage = ocp.maybe_compiled(ca.Function("gn_stage", [x, u, wv], [ca.densify(G)]))
        self.stage = BufferedFunction(stage.map(N), N)
        self.term = BufferedFunction(ocp.maybe_compiled(ca.Function("gn_term", [x], [ca.densify(GT)])))
        self.dims = (N, ndx, nu)

    def __call__(self, xs, us):
        """``(ℓ_t (N,), h, G_t (N, ndx+nu, ndx+nu), G_N (ndx, ndx))``."""
        N, ndx, nu = self.dims
        nz = ndx + nu
        out = self.stage(xs[:-1], us, self.W)
        outT = self.term(xs[-1]).ravel()
        return out[:, 0].copy(), float(outT[0]), out[:, 1:].reshape(N, nz, nz), outT[1:].reshape(ndx, ndx)

    def check(self, ocp: OCP, xs, us, rtol: float = 1e-9) -> None:
        """Raise unless ``Σ‖R_t‖² = ℓ_t`` and ``‖R_N‖² = h`` along ``(xs, us)``."""
        ref = ocp.values(xs, us)
        costs, terminal, _, _ = self(xs, us)
        scale = rtol * max(1.0, float(np.max(np.abs(ref.costs))), abs(ref.terminal_cost))
        err = max(float(np.max(np.abs(costs - ref.costs))), abs(terminal - ref.terminal_cost))
        if not err <= scale:
            raise RuntimeError(f"the residual Gauss–Newton model does not reproduce the transcription's cost "
                               f"(error {err:.3e}): did problems/spec.py:transcribe change its weighting?")


def linearize(ocp: OCP, xs: np.ndarray, us: np.ndarray, gn: ResidualGaussNewton | None = None) -> Linearization:
    """One batched derivative call of the OCP, then the implicit-function-theorem Jacobians.
    ``gn``: replace the exact cost Hessian ``ℓ''`` by the residual Gauss–Newton model.

    ``lx``, ``lu`` and ``hx`` view the OCP's persistent derivative buffers (`problems.fused.fused_derivatives`):
    the next call overwrites them, which is safe because one linearization is alive at a time."""
    N, ndx, nu, nd = ocp.N, ocp.space.ndx, ocp.nu, ocp.n_dynamics
    d = fused_derivatives(ocp, exact_hessian=False)(xs, us, np.zeros((N, ocp.nc)), np.zeros(ocp.nT))
    rhs = np.concatenate([d.Cx[:, :nd], d.Cu[:, :nd], d.c[:, :nd, None]], axis=2)
    sol = -np.linalg.solve(d.Cy[:, :nd], rhs)  # batched: −F_y⁻¹ [F_x | F_u | F]
    fs = np.empty((N + 1, ndx))
    fs[0] = ocp.space.difference(xs[0], ocp.x0)
    fs[1:] = sol[:, :, -1]
    if gn is None:
        H, hxx = d.H, d.hxx
    else:
        _, _, H, hxx = gn(xs, us)
    return Linearization(
        cost=d.total_cost, lx=d.lx, lu=d.lu,
        Lxx=np.ascontiguousarray(H[:, :ndx, :ndx]), Lxu=np.ascontiguousarray(H[:, :ndx, ndx:ndx + nu]),
        Luu=np.ascontiguousarray(H[:, ndx:ndx + nu, ndx:ndx + nu]), hx=d.hx, hxx=np.ascontiguousarray(hxx),
        fx=np.ascontiguousarray(sol[:, :, :ndx]), fu=np.ascontiguousarray(sol[:, :, ndx:ndx + nu]), fs=fs)
