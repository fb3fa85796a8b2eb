"""Our own penalty-based explicit DDP / FDDP on the suite's shared OCP (the paper's baseline,
re-implemented on the same transcription and derivative code as IDDP).

Problem. ``transcribe(spec, integrator, dt, hard_as_penalty=True, penalty_weight=w_g)``:
hard task terms are penalties ``w_g‖r‖²`` (paper eq. 32) in the stage / terminal costs, and
the only constraints are the dynamics rows ``F(x_t, u_t, x_{t+1}) = 0``.

Dynamics as an explicit map. DDP needs ``x_{t+1} = φ(x_t, u_t)``. Its Jacobians come from
the implicit residual by the implicit function theorem, at the current iterate
``(x_t, u_t, x_{t+1})``::

    f_x = −F_y⁻¹ F_x,   f_u = −F_y⁻¹ F_u,   gap f̄_{t+1} = −F_y⁻¹ F   (tangent at x_{t+1})

i.e. the Newton linearization ``δy = f̄ + f_x δx + f_u δu`` of ``F = 0``. For an explicit
scheme ``F = φ(x, u) ⊖ y``; on a vector space (the UR5) ``F_y = −I`` exactly, so these are
exactly ``φ``'s Jacobians and Crocoddyl's gaps ``f̄_{t+1} = φ(x_t, u_t) ⊖ x_{t+1}``. On a
Lie group with nonzero gaps they are the transported ones (Crocoddyl mixes the tangent
spaces at ``φ`` and ``x_{t+1}``); both coincide on a feasible trajectory.

Q model: Gauss–Newton in the dynamics (no ``V_x·f''`` tensor term), like Crocoddyl. The cost
curvature (option ``hessian``): ``residual`` (default) is Crocoddyl's model, the Gauss–Newton
``2 J_rᵀ J_r`` of the cost residuals, built from the spec's terms with the transcription's
weights (`ResidualGaussNewton`, checked against the OCP's cost); ``cost`` is the OCP's own
exact ``ℓ''`` (what the shared derivative code returns), which differs where a residual is
nonlinear (frame positions, gravity-compensated effort) and can be indefinite there. With
``residual`` this solver reproduces Crocoddyl's iterates on the UR5 (tests/test_ddp.py); with
``cost`` it follows a different path and may stop in a different local minimum.

Algorithm (Crocoddyl 3's ``SolverDDP`` / ``SolverFDDP``, Mastalli et al. 2020), in the
Crocoddyl sign convention ``u⁺ = u − αk − K(x⁺ ⊖ x)``:

* backward pass: ``Q_uu + ρI`` factorized by Cholesky (failure ⇒ ρ ← ρ·reg_increase and
  retry), ``V_xx + ρI`` (``reg_vxx``), gaps in the value gradient ``V_x += V_xx f̄``
  while the iterate is not (known to be) feasible;
* forward pass: nonlinear rollout through the integrator. Explicit schemes evaluate ``φ``
  (the whole rollout is one CasADi ``mapaccum`` call); implicit ones (variational) solve
  ``F(x, u, y) = 0`` for ``y`` by Newton–Raphson at every stage
  (`problems.dynamics_solve.StageNewton` on the OCP's dynamics rows, warm-started at the linear prediction
  ``x_{t+1} ⊕ (f̄ + f_x δx + f_u δu)``, retried once from the constant-velocity
  prediction). A Newton failure (or a non-finite value) rejects that trial step length;
  failures are counted per iteration in the trace and in total in the result message.
  FDDP keeps the gaps open by ``(1 − α)`` (``x⁺_t = φ(·) ⊕ (α − 1) f̄_t``), DDP closes them
  (pure rollout from ``x̄_0``);
* line search over ``α ∈ {1, ½, …, 2^{1−n_alphas}}`` on the cost, accepting when
  ``ΔV > th_acceptstep·ΔV_exp`` (FDDP: Crocoddyl's expected improvement with gaps,
  ``ΔV_exp = α(d₁ + ½αd₂)``; an ascent prediction is accepted when
  ``ΔV > th_acceptnegstep·ΔV_exp``; DDP accepts any step from an infeasible iterate);
* ρ ← ρ/reg_decrease when ``α > th_stepdec``, ρ ← ρ·reg_increase when ``α ≤ th_stepinc``
  (or no step was accepted); ρ reaching ``reg_max`` ends the solve (``diverged``);
* stop when the accepted step started from a feasible iterate and Crocoddyl's stopping
  criterion ``|d₁ + ½d₂|`` (the expected cost decrease of a full step) is below ``th_stop``.

Trace entry per iteration (Crocoddyl's callback semantics, so it lines up with
``crocoddyl_fddp``): ``cost`` after the step, ``primal_residual`` = max gap ``‖f̄‖∞`` of the
iterate the direction was computed at, ``dual_residual`` = the stopping criterion,
``grad_u`` = ``‖∇_u L‖∞`` (the reduced gradient through the adjoint ``p_t = ℓ_x + f_xᵀ p_{t+1}``),
``alpha`` (the accepted step, 0 when none was), ``reg`` (= ``rho``, ρ after the update), ``dV``,
``dVexp``, ``newton_failures`` (trial steps rejected because a Newton solve failed).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np
from numba import njit

from problems.buffered import BufferedFunction
from problems.dynamics_solve import StageNewton
from problems.fused import fused_derivatives
from problems.ocp import OCP
from problems.spec import box_distance, term_schedule
from problems import validation as check
from solvers.base import Problem, Solver, SolverOptions
from solvers.iddp_kernels import cho_solve, cho_solve_inplace, cholesky_inplace
from solvers.result import Result

VARIANTS = ("fddp", "ddp")
HESSIANS = ("residual", "cost")
BACKENDS = ("numba", "numpy")


@dataclass
class DDPOptions(SolverOptions):
    """DDP / FDDP constants; defaults are Crocoddyl 3's."""

    solver_name = "ddp"

    variant: str = "fddp"  #: fddp (feasibility-driven, gaps kept open by 1−α) | ddp (classic, closes gaps)
    max_iter: int = 500  #: iteration cap (paper §IV: 500)
    th_stop: float = 1e-9  #: stop when |d₁ + ½d₂| < th_stop after a step from a feasible iterate
    reg_init: float | None = None  #: initial ρ; None = reg_min (Crocoddyl)
    reg_min: float = 1e-9  #: ρ never drops below this
    reg_max: float = 1e9  #: ρ reaching this ends the solve (diverged)
    reg_increase: float = 10.0  #: ρ factor after a failed Cholesky or a step α ≤ th_stepinc
    reg_decrease: float = 10.0  #: ρ divisor after a step α > th_stepdec
    reg_vxx: bool = True  #: add ρI to V_xx too (Crocoddyl), not only to Q_uu
    th_stepdec: float = 0.5  #: step length above which ρ decreases
    th_stepinc: float = 0.01  #: step length at or below which ρ increases
    th_acceptstep: float = 0.1  #: Armijo-like ratio ΔV / ΔV_exp to accept a descent step
    th_acceptnegstep: float = 2.0  #: FDDP: ratio accepting a step whose prediction is an ascent
    th_grad: float = 1e-12  #: |d₁| below this accepts any descent step (flat model)
    n_alphas: int = 10  #: line search α = 2^-i, i < n_alphas
    #: cost Hessian: residual (Gauss–Newton 2JᵀJ of the cost residuals, Crocoddyl's) | cost (exact ℓ'')
    hessian: str = "residual"
    newton_tol: float = 1e-10  #: implicit schemes: ‖F‖∞ tolerance of the per-stage Newton solve
    newton_max_iter: int = 50  #: implicit schemes: Newton iterations per stage (per attempt)
    backend: str = "numba"  #: backward pass: numba (compiled loops) | numpy (reference)
    verbose: bool = False
    print_every: int = 1
    penalty_weight: float = 600.0  #: the plug-in's transcription: w_g of the penalty w_g‖r‖² (eq. 32)
    compile: bool = False  #: the plug-in's transcription: C code generation of the stage functions
    cache_dir: str | None = None  #: where the compiled libraries go (None: the default cache)

    def validate(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"solver.variant must be one of {list(VARIANTS)}, got {self.variant!r}")
        if self.hessian not in HESSIANS:
            raise ValueError(f"solver.hessian must be one of {list(HESSIANS)}, got {self.hessian!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"solver.backend must be one of {list(BACKENDS)}, got {self.backend!r}")
        check.integer("solver.max_iter", self.max_iter, ge=0)
        check.integer("solver.n_alphas", self.n_alphas, ge=1)
        check.integer("solver.newton_max_iter", self.newton_max_iter, ge=0)
        check.integer("solver.print_every", self.print_every, ge=1)
        for key in ("reg_vxx", "verbose", "compile"):
            check.boolean(f"solver.{key}", getattr(self, key))
        check.real("solver.penalty_weight", self.penalty_weight, gt=0)
        check.real("solver.th_stop", self.th_stop, gt=0)
        check.real("solver.reg_min", self.reg_min, ge=0)
        check.real("solver.reg_max", self.reg_max, ge=self.reg_min)
        check.real("solver.reg_init", self.reg_init, ge=self.reg_min, le=self.reg_max, none=True)
        check.real("solver.reg_increase", self.reg_increase, gt=1)
        check.real("solver.reg_decrease", self.reg_decrease, gt=1)
        check.real("solver.th_stepdec", self.th_stepdec, gt=0, le=1)
        check.real("solver.th_stepinc", self.th_stepinc, ge=0, lt=1)
        check.real("solver.th_acceptstep", self.th_acceptstep, gt=0, lt=1)
        check.real("solver.th_acceptnegstep", self.th_acceptnegstep, gt=0)
        check.real("solver.th_grad", self.th_grad, ge=0)
        check.real("solver.newton_tol", self.newton_tol, gt=0)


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


# -- backward pass -------------------------------------------------------------------------
@dataclass
class BackwardPass:
    k: np.ndarray  # (N, nu)   Crocoddyl convention: u⁺ = u − αk − K δx
    K: np.ndarray  # (N, nu, ndx)
    Qu: np.ndarray  # (N, nu)
    Quuk: np.ndarray  # (N, nu)  (Q_uu + ρI) k
    Vx: np.ndarray  # (N + 1, ndx)
    Vxx: np.ndarray  # (N + 1, ndx, ndx)


def _empty_backward(N, ndx, nu) -> BackwardPass:
    return BackwardPass(np.empty((N, nu)), np.empty((N, nu, ndx)), np.empty((N, nu)), np.empty((N, nu)),
                        np.empty((N + 1, ndx)), np.empty((N + 1, ndx, ndx)))


def backward_pass(lin: Linearization, reg: float, use_gaps: bool, reg_vxx: bool = True) -> BackwardPass | None:
    """Riccati sweep (reference NumPy implementation); None when ``Q_uu + ρI`` is not
    positive definite or the value function is not finite."""
    N, ndx, nu = lin.fu.shape
    bp = _empty_backward(N, ndx, nu)
    rx = reg if reg_vxx else 0.0
    Vxx = lin.hxx + rx * np.eye(ndx)
    Vx = lin.hx + (Vxx @ lin.fs[N] if use_gaps else 0.0)
    bp.Vx[N], bp.Vxx[N] = Vx, Vxx
    for t in range(N - 1, -1, -1):
        A, B = lin.fx[t], lin.fu[t]
        VA, VB = Vxx @ A, Vxx @ B
        Qx, Qu = lin.lx[t] + A.T @ Vx, lin.lu[t] + B.T @ Vx
        Qxx, Qxu = lin.Lxx[t] + A.T @ VA, lin.Lxu[t] + A.T @ VB
        Quu = lin.Luu[t] + B.T @ VB + reg * np.eye(nu)
        try:
            L = np.linalg.cholesky(Quu)
        except np.linalg.LinAlgError:
            return None
        sol = cho_solve(L, np.concatenate([Qu[:, None], Qxu.T], axis=1))
        k, K = sol[:, 0], sol[:, 1:]
        Vx = Qx - K.T @ Qu
        Vxx = Qxx - Qxu @ K
        Vxx = 0.5 * (Vxx + Vxx.T) + rx * np.eye(ndx)
        if use_gaps:
            Vx = Vx + Vxx @ lin.fs[t]
        if not (np.all(np.isfinite(Vx)) and np.all(np.isfinite(Vxx))):
            return None
        bp.k[t], bp.K[t], bp.Qu[t], bp.Quuk[t] = k, K, Qu, Quu @ k
        bp.Vx[t], bp.Vxx[t] = Vx, Vxx
    return bp


@njit(cache=True, fastmath=False, inline="always")
def _mat_mul(X, Y, out):
    """out = X Y."""
    for i in range(X.shape[0]):
        for j in range(Y.shape[1]):
            s = 0.0
            for p in range(X.shape[1]):
                s += X[i, p] * Y[p, j]
            out[i, j] = s


@njit(cache=True, fastmath=False, inline="always")
def _add_at_b(C, X, Y, out):
    """out = C + Xᵀ Y."""
    for i in range(X.shape[1]):
        for j in range(Y.shape[1]):
            s = C[i, j]
            for p in range(X.shape[0]):
                s += X[p, i] * Y[p, j]
            out[i, j] = s


@njit(cache=True, fastmath=False, inline="always")
def _add_at_vec(c, X, y, out):
    """out = c + Xᵀ y."""
    for i in range(X.shape[1]):
        s = c[i]
        for p in range(X.shape[0]):
            s += X[p, i] * y[p]
        out[i] = s


@njit(cache=True, fastmath=False)
def _backward_kernel(lx, lu, Lxx, Lxu, Luu, hx, hxx, fx, fu, fs, reg, rx, use_gaps, k, K, Qu_out, Quuk, Vx_out,
                     Vxx_out):
    """`backward_pass` as compiled loops (numba), into preallocated buffers."""
    N, ndx, nu = fu.shape
    Vxx = Vxx_out[N]
    Vx = Vx_out[N]
    for i in range(ndx):
        for j in range(ndx):
            Vxx[i, j] = hxx[i, j]
        Vxx[i, i] += rx
    for i in range(ndx):
        s = hx[i]
        if use_gaps:
            for j in range(ndx):
                s += Vxx[i, j] * fs[N, j]
        Vx[i] = s
    VA = np.empty((ndx, ndx))
    VB = np.empty((ndx, nu))
    Qx = np.empty(ndx)
    Qu = np.empty(nu)
    Qxx = np.empty((ndx, ndx))
    Qxu = np.empty((ndx, nu))
    M = np.empty((nu, nu))
    Mc = np.empty((nu, nu))
    R = np.empty((nu, 1 + ndx))
    for t in range(N - 1, -1, -1):
        A, B = fx[t], fu[t]
        Vxx1, Vx1 = Vxx_out[t + 1], Vx_out[t + 1]
        _mat_mul(Vxx1, A, VA)
        _mat_mul(Vxx1, B, VB)
        _add_at_vec(lx[t], A, Vx1, Qx)  # Q_x = ℓ_x + Aᵀ V_x'
        _add_at_b(Lxx[t], A, VA, Qxx)  # Q_xx = ℓ_xx + Aᵀ V_xx' A
        _add_at_b(Lxu[t], A, VB, Qxu)
        _add_at_vec(lu[t], B, Vx1, Qu)
        _add_at_b(Luu[t], B, VB, M)
        for i in range(nu):
            M[i, i] += reg
        for i in range(nu):  # right-hand sides [Qu | Qux]
            R[i, 0] = Qu[i]
            for j in range(ndx):
                R[i, 1 + j] = Qxu[j, i]
        # (Q_uu + ρI) k: keep the unfactorized matrix for Quuk
        Mc[:, :] = M
        if not cholesky_inplace(M, nu):  # shared with IDDP's kernel
            return False
        cho_solve_inplace(M, R, nu, 1 + ndx)
        for i in range(nu):
            k[t, i] = R[i, 0]
            Qu_out[t, i] = Qu[i]
            for j in range(ndx):
                K[t, i, j] = R[i, 1 + j]
        for i in range(nu):
            s = 0.0
            for j in range(nu):
                s += Mc[i, j] * R[j, 0]
            Quuk[t, i] = s
        Vxx = Vxx_out[t]
        Vx = Vx_out[t]
        for i in range(ndx):
            s = Qx[i]
            for p in range(nu):
                s -= K[t, p, i] * Qu[p]
            Vx[i] = s
            for j in range(ndx):
                s = Qxx[i, j]
                for p in range(nu):
                    s -= Qxu[i, p] * K[t, p, j]
                Vxx[i, j] = s
        for i in range(ndx):
            for j in range(i):
                v = 0.5 * (Vxx[i, j] + Vxx[j, i])
                Vxx[i, j] = v
                Vxx[j, i] = v
            Vxx[i, i] += rx
        if use_gaps:
            for i in range(ndx):
                s = 0.0
                for j in range(ndx):
                    s += Vxx[i, j] * fs[t, j]
                Vx[i] += s
        for i in range(ndx):
            if not np.isfinite(Vx[i]):
                return False
            for j in range(ndx):
                if not np.isfinite(Vxx[i, j]):
                    return False
    return True


def backward_pass_compiled(lin: Linearization, reg: float, use_gaps: bool, reg_vxx: bool = True) -> BackwardPass | None:
    """`backward_pass` through the numba kernel."""
    N, ndx, nu = lin.fu.shape
    bp = _empty_backward(N, ndx, nu)
    ok = _backward_kernel(lin.lx, lin.lu, lin.Lxx, lin.Lxu, lin.Luu, lin.hx, lin.hxx, lin.fx, lin.fu, lin.fs, float(reg),
                           float(reg if reg_vxx else 0.0), bool(use_gaps), bp.k, bp.K, bp.Qu, bp.Quuk, bp.Vx,
                           bp.Vxx)
    return bp if ok else None


@njit(cache=True, fastmath=False)
def _reduced_gradient_kernel(lx, lu, hx, fx, fu, g):
    N, ndx, nu = fu.shape
    p = hx.copy()
    pn = np.empty(ndx)
    for t in range(N - 1, -1, -1):
        _add_at_vec(lu[t], fu[t], p, g[t])
        _add_at_vec(lx[t], fx[t], p, pn)
        p[:] = pn


def reduced_gradient(lin: Linearization) -> np.ndarray:
    """``∇_u`` of the Lagrangian with the adjoint ``p_N = h_x``, ``p_t = ℓ_x + f_xᵀ p_{t+1}``
    (the gradient of the total cost through the dynamics on a feasible trajectory)."""
    g = np.empty_like(lin.lu)
    _reduced_gradient_kernel(lin.lx, lin.lu, lin.hx, lin.fx, lin.fu, g)
    return g


# -- nonlinear rollouts ----------------------------------------------------------------------
class ExplicitRollout:
    """Forward pass through ``φ(x, u)``: the whole horizon in one CasADi ``mapaccum`` call.

    Per stage: ``x⁺_t = x_acc ⊕ g_t``, ``u⁺_t = u_t − αk_t − K_t (x⁺_t ⊖ x_t)``,
    ``x_acc ← φ(x⁺_t, u⁺_t)``; ``g_t = (α − 1) f̄_t`` for an FDDP step that keeps gaps, else 0.
    """

    def __init__(self, step: ca.Function, space, N: int, compile_fn: Callable | None = None):
        nx, ndx, nu = space.nx, space.ndx, int(step.size1_in(1))
        self.space, self.N, self.dims = space, N, (nx, ndx, nu)
        xa, x, u = ca.SX.sym("xa", nx), ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        g, ak, kv = ca.SX.sym("g", ndx), ca.SX.sym("ak", nu), ca.SX.sym("K", nu * ndx)
        xt = space.integrate_sym(xa, g)
        ut = u - ak - ca.mtimes(ca.reshape(kv, nu, ndx), space.difference_sym(x, xt))
        stage = ca.Function("ddp_stage", [xa, x, u, g, ak, kv], [step(xt, ut), xt, ut])
        if compile_fn is not None:
            stage = compile_fn(stage)
        roll = stage.mapaccum("ddp_rollout", N)
        ins = [ca.MX.sym("x0", nx), ca.MX.sym("X", nx, N), ca.MX.sym("U", nu, N), ca.MX.sym("G", ndx, N),
               ca.MX.sym("AK", nu, N), ca.MX.sym("KV", nu * ndx, N)]
        XN, XT, UT = roll(*ins)
        self.fn = BufferedFunction(ca.Function("ddp_rollout_flat", ins, [ca.vertcat(XN, XT, UT)]), N)

    def __call__(self, x0, xs, us, gaps, ak, K, lin=None):
        nx = self.dims[0]
        out = self.fn(x0, xs[:-1], us, gaps[:-1], ak, np.transpose(K, (0, 2, 1)))
        xs_try = np.empty_like(xs)
        xs_try[:-1] = out[:, nx:2 * nx]
        last = out[-1, :nx]
        xs_try[-1] = self.space.integrate(last, gaps[-1]) if np.any(gaps[-1]) else last
        return xs_try, out[:, 2 * nx:].copy(), 0


class NewtonRollout:
    """Forward pass of an implicit scheme: Newton–Raphson on ``F(x⁺_t, u⁺_t, y) = 0`` per stage
    (`problems.dynamics_solve.StageNewton`, on the OCP's dynamics rows). Warm start: the linear prediction of the current
    linearization, ``x_{t+1} ⊕ (f̄_{t+1} + f_x δx_t + f_u δu_t)``; if Newton fails from there,
    once more from the stepper's constant-velocity prediction. Returns None on failure."""

    def __init__(self, stepper, space, N: int):
        self.stepper, self.space, self.N = stepper, space, N

    def __call__(self, x0, xs, us, gaps, ak, K, lin: Linearization | None = None):
        sp = self.space
        N = self.N
        xs_try, us_try = np.empty_like(xs), np.empty_like(us)
        xa = np.asarray(x0, float)
        for t in range(N + 1):
            xt = sp.integrate(xa, gaps[t]) if np.any(gaps[t]) else xa
            xs_try[t] = xt
            if t == N:
                break
            dx = sp.difference(xs[t], xt)
            ut = us[t] - ak[t] - K[t] @ dx
            us_try[t] = ut
            y0 = xs[t + 1] if lin is None else sp.integrate(xs[t + 1], lin.fs[t + 1] + lin.fx[t] @ dx
                                                              + lin.fu[t] @ (ut - us[t]))
            y, converged, _, _ = self.stepper.step(t, xt, ut, y0=y0)
            if not converged:
                y, converged, _, _ = self.stepper.step(t, xt, ut)
            if not converged:
                return None, None, 1
            xa = y
        return xs_try, us_try, 0


def make_rollout(dynamics, space, N: int, compile_fn: Callable | None = None):
    """``dynamics``: a CasADi ``φ(x, u)`` (explicit) or a `StageNewton` (implicit);
    ``compile_fn`` compiles the explicit stage function (C code generation)."""
    if isinstance(dynamics, ca.Function):
        return ExplicitRollout(dynamics, space, N, compile_fn)
    if isinstance(dynamics, StageNewton):
        return NewtonRollout(dynamics, space, N)
    raise TypeError(f"dynamics must be a casadi.Function phi(x, u) or a StageNewton, got {type(dynamics).__name__}")


# -- the solver ------------------------------------------------------------------------------------
def solve(ocp: OCP, xs0: np.ndarray, us0: np.ndarray, dynamics, options: DDPOptions | dict | None = None,
          callback: Callable[[dict], None] | None = None, gn: ResidualGaussNewton | None = None) -> Result:
    """DDP / FDDP on ``ocp`` from ``(xs0, us0)``; ``dynamics`` as in `make_rollout`.

    ``gn``: the residual Gauss–Newton cost Hessian (needs the problem spec, see
    `ResidualGaussNewton`); required when ``options.hessian == "residual"``."""
    opt = options if isinstance(options, DDPOptions) else DDPOptions.from_dict(options)
    if ocp.nc != ocp.n_dynamics or ocp.nT != 0:
        raise ValueError(f"DDP handles dynamics only: the OCP {ocp.name!r} has {ocp.nc - ocp.n_dynamics} path and "
                         f"{ocp.nT} terminal constraint rows; transcribe it with hard_as_penalty=True")
    N, ndx = ocp.N, ocp.space.ndx
    xs, us = np.array(xs0, float), np.array(us0, float)
    if xs.shape != (N + 1, ocp.space.nx) or us.shape != (N, ocp.nu):
        raise ValueError(f"initial guess shapes {xs.shape}, {us.shape} do not match N={N}, "
                         f"nx={ocp.space.nx}, nu={ocp.nu}")
    if opt.hessian == "residual" and gn is None:
        raise ValueError("solver.hessian='residual' needs the residual model (gn=ResidualGaussNewton(spec, ocp, "
                         "dt, w_g)); use hessian='cost' for a bare OCP")
    if opt.hessian == "cost":
        gn = None
    rollout = make_rollout(dynamics, ocp.space, N, ocp.maybe_compiled if ocp.compile else None)
    backward = backward_pass_compiled if opt.backend == "numba" else backward_pass
    fddp = opt.variant == "fddp"
    alphas = [2.0 ** -i for i in range(opt.n_alphas)]
    zeros = np.zeros((N + 1, ndx))
    reg = opt.reg_min if opt.reg_init is None else float(opt.reg_init)
    is_feasible = was_feasible = False
    recalc = True
    trace: list[dict] = []
    status, message = "max_iter", ""
    total_failures = 0
    lin = bp = None
    d0 = d1 = 0.0
    for it in range(opt.max_iter):
        while True:  # direction: derivatives once per iterate, backward pass until Q_uu is PD
            if recalc:
                lin = linearize(ocp, xs, us, gn)
                cost = lin.cost
                if not math.isfinite(cost):
                    status, message = "diverged", f"non-finite cost at iteration {it}"
                    break
                ffeas = float(np.max(np.abs(lin.fs)))
                grad_u = float(np.max(np.abs(reduced_gradient(lin))))
            bp = backward(lin, reg, not is_feasible, opt.reg_vxx)
            if bp is not None:
                break
            recalc = False
            reg = min(reg * opt.reg_increase, opt.reg_max)
            if reg == opt.reg_max:
                status, message = "diverged", f"regularization reached reg_max={opt.reg_max:g} in the backward pass"
                break
        if status == "diverged":
            break
        # expected improvement, model part (Crocoddyl's updateExpectedImprovement)
        m0, m1 = float(np.sum(bp.Qu * bp.k)), -float(np.sum(bp.k * bp.Quuk))
        dg, dq = m0, m1
        if not is_feasible:
            fs = lin.fs
            dg -= float(np.sum(bp.Vx * fs))
            dq += float(np.einsum("ti,tij,tj->", fs, bp.Vxx, fs))
        if not fddp:
            d0, d1 = m0, m1
        recalc = False
        failures = 0
        accepted = False
        dV = dVexp = math.nan
        for alpha in alphas:
            keep_gaps = fddp and not is_feasible and alpha != 1.0
            gaps = (alpha - 1.0) * lin.fs if keep_gaps else zeros
            xs_try, us_try, failed = rollout(ocp.x0, xs, us, gaps, alpha * bp.k, bp.K, lin)
            if failed:
                failures += 1
                continue
            if not (np.all(np.isfinite(xs_try)) and np.all(np.isfinite(us_try))):
                continue
            cost_try = ocp.values(xs_try, us_try).total_cost
            if not math.isfinite(cost_try):
                continue
            dV = cost - cost_try
            if fddp:
                dv = 0.0
                if not is_feasible:
                    dx = ocp.space.difference(xs_try, xs)  # xs ⊖ xs_try, as Crocoddyl
                    dv = -float(np.einsum("ti,tij,tj->", lin.fs, bp.Vxx, dx))
                d0, d1 = dg + dv, dq - 2.0 * dv
            dVexp = alpha * (d0 + 0.5 * alpha * d1)
            if dVexp >= 0:
                ok = abs(d0) < opt.th_grad or dV > opt.th_acceptstep * dVexp or (not fddp and not is_feasible)
            else:
                ok = fddp and dV > opt.th_acceptnegstep * dVexp
            if ok:
                was_feasible = is_feasible
                is_feasible = (was_feasible or alpha == 1.0) if fddp else True
                xs, us, cost = xs_try, us_try, cost_try
                recalc = accepted = True
                break
        total_failures += failures
        steplength = alpha
        if steplength > opt.th_stepdec:
            reg = max(reg / opt.reg_decrease, opt.reg_min)
        if steplength <= opt.th_stepinc:
            reg = min(reg * opt.reg_increase, opt.reg_max)
            if reg == opt.reg_max:
                status = "diverged"
                message = (f"regularization reached reg_max={opt.reg_max:g} at iteration {it} "
                           f"(no acceptable step)")
        stop = abs(d0 + 0.5 * d1)
        entry = dict(iter=it, cost=float(cost), primal_residual=ffeas, dual_residual=stop, grad_u=grad_u,
                     mu=math.nan, alpha=float(alpha) if accepted else 0.0, reg=float(reg), rho=float(reg),
                     dV=float(dV), dVexp=float(dVexp), newton_failures=failures, merit=math.nan)
        if status == "diverged":
            break  # Crocoddyl returns before its callbacks here
        trace.append(entry)
        if callback is not None:
            callback(entry)
        if opt.verbose and it % opt.print_every == 0:
            print(f"[ddp:{opt.variant}] it={it:3d} cost={cost:.6e} gap={ffeas:.2e} stop={stop:.2e} "
                  f"|grad_u|={grad_u:.2e} alpha={entry['alpha']:.3g} reg={reg:.1e} newton_fail={failures}")
        if was_feasible and stop < opt.th_stop:
            status = "converged"
            break
    if total_failures:
        note = f"Newton rollout failed in {total_failures} trial step(s)"
        message = f"{message}; {note}" if message else note
    K = -bp.K if bp is not None else None
    return Result(status=status, xs=xs, us=us, iterations=len(trace), trace=trace, K=K, message=message,
                  solver="ddp")


class DDP(Solver):
    """Penalty-based DDP / FDDP (ours) on ``transcribe(..., hard_as_penalty=True)``; any integrator."""

    name = "ddp"
    penalty = True
    transcription = "penalty"
    Options = DDPOptions

    def transcribe_options(self) -> dict:
        return dict(compile=self.opt.compile, cache_dir=self.opt.cache_dir)

    def dynamics(self, ocp: OCP):
        """The OCP's step map ``φ`` (explicit schemes) or a Newton solve of its dynamics rows (implicit ones)."""
        if ocp.explicit_step is not None:
            return ocp.explicit_step
        return StageNewton(ocp, tol=self.opt.newton_tol, max_iter=self.opt.newton_max_iter)

    def prepare(self, problem: Problem, callback=None) -> None:
        ocp, xs, us = problem.ocp, problem.xs0, problem.us0
        self._gn = (ResidualGaussNewton(problem.spec, ocp, problem.dt, self.opt.penalty_weight)
                    if self.opt.hessian == "residual" else None)
        self._dynamics = self.dynamics(ocp)
        self._problem, self._callback = problem, callback
        # build (or load the compiled) evaluation functions, and the numba kernels from their disk cache
        ocp.values(xs, us)
        lin = linearize(ocp, xs, us, self._gn)
        reduced_gradient(lin)
        if self.opt.backend == "numba":
            backward_pass_compiled(lin, 1.0, True)

    def run(self) -> None:
        p = self._problem
        self._result = solve(p.ocp, p.xs0, p.us0, self._dynamics, self.opt, callback=self._callback, gn=self._gn)

    def result(self) -> Result:
        return self._result
