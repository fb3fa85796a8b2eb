"""IDDP's whole solve loop in one compiled call (``solver.loop: compiled``).

`solvers.iddp.solve` runs each iteration as a sequence of calls from Python: the fused
derivative evaluation (CasADi), the numba backward pass and rollout, the line-search trials
(CasADi), the residual and merit kernels, the BCL bookkeeping. At small N that sequence
costs more than the work: about 0.1 ms of an iteration at N = 10 is the Python between the
calls (`make bench`'s breakdown). Here the same iteration runs inside one numba function,
which calls the OCP's compiled one-stage C functions (the ones the fused evaluators map
over) directly through their addresses, stage by stage, and the same numba kernels
(`solvers/iddp_kernels.py`) on the same arrays, in the same order. The iterates are those
of the Python loop bit for bit (tested); only the trace's ``cost`` entry is summed in another
order (it is a read-out, no decision uses it).

It covers the paper's method and the options that do not change the loop's structure: linear rollout
(eq. 13), AL or PDAL merit, BCL or every-step proximal centre, every ρ rule, exact or Gauss–Newton Hessian,
any integrator and state manifold, compiled stage functions (``compile: true``); with ``line_search:
filter`` (the default `solver=iddp`) `CompiledLoop.run` calls the filter SQP's loop,
`solvers/iddp_filter_loop.py`, on the same buffers. Everything else
(box rows, the feasible rollout, row scalings, estimated Hessian multipliers, the NumPy
backend, a phase clock, verbose printing) runs the Python loop (`unsupported` says why).
A callback gets every iteration's entry after the solve, in order. With ``threads`` > 1 the stage
derivatives are evaluated in that many contiguous blocks of stages on numba's threads, with the same
outputs (`_derivatives`).
"""
from __future__ import annotations

import ctypes
import math
from pathlib import Path

import numpy as np
from llvmlite import ir
import numba
from numba import njit, prange, types
from numba.extending import intrinsic

from problems import codegen
from problems.lanes import symbol as lanes_symbol
from problems.ocp import OCP
from solvers import iddp_kernels as kernels


#: trace columns, in the order the loop writes them
TRACE_KEYS = ("primal_residual", "dual_residual", "prox_residual", "mu", "rho", "alpha", "merit", "cost", "omega",
              "eta")
#: loop exit codes (RESTORATION_FAILED: the filter loop's, solvers/iddp_filter_loop.py)
MAX_ITER, CONVERGED, NON_FINITE, RHO_EXCEEDED, C_FAILED, RESTORATION_FAILED = 0, 1, 2, 3, 4, 5
RUNNING = -1  #: `iteration_head`: the iteration goes on
#: rules for ρ after an accepted step (``solver.rho_update``), as the loops' flag
RHO_RULES = {"always": 0, "unit_ratio": 1, "step_length": 2}

# The loops contain a parallel region (`_stage_derivatives_threaded`). numba launches its threading layer when it
# compiles one, not when it loads a function that calls one from its cache, and such a function then crashes at its
# first call (a segmentation fault, measured with numba 0.68): `get_num_threads` launches it (idle threads until a
# solve asks for more than one).
numba.get_num_threads()


def function_address(library, name: str) -> int:
    """The address of the compiled CasADi function ``name`` in a loaded ``library`` (kept loaded by its owner)."""
    return ctypes.cast(getattr(library, name), ctypes.c_void_p).value


def unsupported(ocp: OCP, opt, clock=None) -> str | None:
    """Why this solve runs the Python loop (``solver.loop: python``, or options the compiled loop does not
    have); None when it runs the compiled loop."""
    checks = (
        (opt.loop != "compiled", f"loop: {opt.loop}"),
        (not ocp.compile, "compile: false (no C functions to call)"),
        (opt.backend != "numba", f"backend: {opt.backend}"),
        (ocp.n_inequality > 0, "box rows (limits)"),
        (opt.rollout != "linear", f"rollout: {opt.rollout}"),
        (opt.mu_dynamics_factor != 1.0, "mu_dynamics_factor != 1"),
        (opt.dynamics_row_scaling != "none", f"dynamics_row_scaling: {opt.dynamics_row_scaling}"),
        (opt.hessian_multipliers != "current", f"hessian_multipliers: {opt.hessian_multipliers}"),
        (opt.multiplier_update != "newton", f"multiplier_update: {opt.multiplier_update}"),
        (opt.verbose, "verbose: true (prints while it iterates)"),
        (clock is not None, "a phase clock (make bench's breakdown)"),
    )
    return next((why for cond, why in checks if cond), None)


def filled(shape) -> np.ndarray:
    """An array of NaN for a loop's buffers: written once here, so its pages are mapped when it is made (before a
    timed solve; an ``np.empty`` array's are mapped at its first write, inside the solve: page faults on Solo's
    megabytes of gains and stage factors), and a read before any write shows as NaN."""
    return np.full(shape, np.nan)


def zeroed(shape) -> np.ndarray:
    """An array of +0.0 for the outputs of a lanes function (`problems.lanes`), which does not store the entries
    that are the constant +0.0 (`problems.lanes.constant_zeros`): they are written here, pages mapped as by
    `filled`."""
    return np.full(shape, 0.0)


class CFunctions:
    """Compiled CasADi functions as the compiled loops call them: their addresses in ``order``, and one set of
    pointer and work arrays that serves them all (they are called one after another). ``fns``/``paths``: the
    functions and their shared libraries by key; the state space's ⊕ and ⊖ are added as ``integrate`` and
    ``difference``. The libraries stay loaded as long as this object lives."""

    def __init__(self, space, cache_dir, fns: dict, paths: dict, order: tuple[str, ...],
                 stage_lanes: tuple[Path, int] | None = None, value_lanes: tuple[Path, int] | None = None):
        fns, paths = dict(fns), dict(paths)
        for key, fn in (("integrate", space.integrate_fn), ("difference", space.difference_fn)):
            paths[key] = codegen.compiled_path(fn, cache_dir)
            fns[key] = codegen._load(fn.name(), paths[key])
        lanes = {k: v for k, v in (("stage_der", stage_lanes), ("stage_val", value_lanes)) if v}
        libs = set(map(str, paths.values())) | {str(lib) for lib, _ in lanes.values()}
        self._libraries = {p: ctypes.CDLL(p) for p in libs}
        # the functions go to the loops as plain addresses: an integer argument costs numba's dispatcher nothing
        # to type, a first-class function object about 25 µs per call. The stage functions (derivatives and
        # values) as a pair: theirs and their lanes function's (`problems.lanes`: n stages per call; 0 for none)
        address = {k: function_address(self._libraries[str(paths[k])], fns[k].name()) for k in order}
        for k in ("stage_der", "stage_val"):
            if k in address:
                lane = lanes.get(k)
                address[k] = (address[k], function_address(self._libraries[str(lane[0])], lanes_symbol(fns[k]))
                              if lane else 0)
        self.addresses = tuple(address[k] for k in order)
        work = max([1] + [f.sz_w() for f in fns.values()] + [size for _, size in lanes.values()])
        #: the pointer and work arrays, in the loops' argument order: argp, resp, iw, w
        self.buffers = (np.zeros(max(f.sz_arg() for f in fns.values()), np.uintp),
                        np.zeros(max(f.sz_res() for f in fns.values()), np.uintp),
                        np.zeros(max(1, max(f.sz_iw() for f in fns.values())), np.int64),
                        np.zeros(work))
        self._pools: dict[int, tuple] = {}

    def pool(self, threads: int) -> tuple:
        """One set of pointer and work arrays per thread, as rows ``(argp, resp, iw, w)``: `_derivatives`
        evaluates the stages on ``threads`` threads when it has more than one row (kept per count); one thread
        is `buffers` itself."""
        if threads == 1:
            return tuple(b[None, :] for b in self.buffers)
        if threads not in self._pools:
            self._pools[threads] = tuple(np.zeros((threads, b.size), b.dtype) for b in self.buffers)
        return self._pools[threads]


class CompiledLoop:
    """The C functions and every buffer of the compiled loop for one OCP and Hessian variant
    (built once, kept in ``ocp.evaluators``)."""

    def __init__(self, ocp: OCP, exact_hessian: bool):
        sp, N = ocp.space, ocp.N
        nx, ndx, nu, nc, nT = sp.nx, sp.ndx, ocp.nu, ocp.nc, ocp.nT
        stage_der, term_der = ocp.batched_derivatives.one_stage(exact_hessian)
        vals = ocp.batched_values
        fns = {"stage_der": stage_der, "term_der": term_der, "stage_val": vals.stage_fn, "term_val": vals.term_fn}
        stage_lanes = ocp.batched_derivatives.lanes_library(exact_hessian)
        self.c = CFunctions(sp, ocp.cache_dir, fns, {k: ocp.libraries[f.name()] for k, f in fns.items()},
                            ("stage_der", "term_der", "stage_val", "term_val", "integrate", "difference"), stage_lanes,
                            vals.lanes)
        nz = 2 * ndx + nu
        e = filled
        self.problem = (np.ascontiguousarray(ocp.stage_params, float), np.ascontiguousarray(ocp.terminal_params, float),
                        np.ascontiguousarray(ocp.x0, float))
        # derivatives (eq. 9): ℓ, ℓ_x, ℓ_u, c, C_x, C_u, C_y, H per stage; the terminal blob [h, h_x, c_N, C_N, h_xx]
        blob = e(1 + ndx + nT + nT * ndx + ndx * ndx)
        _, hx, cT, CT, hxx = np.split(blob, np.cumsum([1, ndx, nT, nT * ndx]))
        # the stage arrays are the lanes function's outputs: +0.0 where it stores nothing
        z = zeroed
        self.derivs = (z(N), z((N, ndx)), z((N, nu)), z((N, nc)), z((N, nc, ndx)), z((N, nc, nu)), z((N, nc, ndx)),
                       z((N, nz, nz)), blob, hx, cT, CT.reshape(nT, ndx), hxx.reshape(ndx, ndx))
        # the backward pass's stage factors (`iddp_kernels.backward_pass_factors`), two sets: a pass writes the one
        # that does not hold the last accepted step's (``acc[0]``), whose K the solve reports (`outputs`); ξ_N, Ξ_N
        Ls2, Ys2 = kernels.factor_buffers(N, nu, ndx, e, sets=2)
        self.gains = (Ls2, Ys2, e(nT), e((nT, ndx)), np.zeros(1, np.int64))
        self.step = (e((N + 1, ndx)), e((N, nu)), e((N, nc)), e(nT))
        # a trial point and its values: x_t, u_t, [ℓ; c] per stage, ℓ and c apart, [h; c_N], c_N, α·δx_t
        self.trial = (e((N + 1, nx)), e((N, nu)), z((N, 1 + nc)), e(N), e((N, nc)), e(1 + nT), e(nT), e(ndx))
        self.shape = (N, nx, ndx, nu, nc, nT)
        self.filter_buffers = None  # the filter loop's (solvers/iddp_filter_loop.py:FilterBuffers), made at first use

    def inputs(self, xs, us, opt):
        """The arrays a loop starts from (the guess, zero multipliers) and writes into, and its options:
        ``(iterate, trace, restoration rows, reals, flags)``; `outputs` reads them back."""
        N, nx, ndx, nu, nc, nT = self.shape
        # xs, us, λ, λ_N, λᵏ, λᵏ_N, x̄₀ ⊖ x₀, K
        iterate = (np.array(xs, float), np.array(us, float), np.zeros((N, nc)), np.zeros(nT), np.zeros((N, nc)),
                   np.zeros(nT), np.empty(ndx), np.empty((N, nu, ndx)))
        trace = np.full((opt.max_iter + 1, len(TRACE_KEYS)), np.nan)
        restoration = np.zeros(opt.max_iter + 1, np.bool_)
        reals = np.array([opt.tol_primal, opt.tol_dual, opt.mu_init, opt.mu_factor, opt.mu_max, opt.eta0, opt.omega0,
                          opt.bcl_alpha, opt.bcl_beta, opt.rho_init, opt.rho_min, opt.rho_max, opt.rho_increase,
                          opt.rho_decrease, opt.rho_ratio_low, opt.rho_ratio_high, opt.armijo_c1, opt.ls_beta,
                          opt.alpha_min, opt.rho_alpha_low, opt.rho_alpha_high])
        flags = [opt.max_iter, opt.merit == "pdal", RHO_RULES[opt.rho_update], opt.proximal_center == "every_step"]
        return iterate, trace, restoration, reals, flags

    def outputs(self, out, iterate, trace, restoration):
        """``(code, iterations, trace, restoration rows, xs, us, λ, λ_N, K, final)`` from a loop's return value; K is
        the last accepted step's, from its stage factors (`iddp_kernels.feedback_gains`)."""
        xs, us, lams, lamT, _, _, _, K_last = iterate
        code, n_iter, accepted = int(out[0]), int(out[1]), bool(out[2])
        if accepted:
            Ls2, Ys2, acc = self.gains[0], self.gains[1], int(self.gains[4][0])
            kernels.feedback_gains(Ls2[acc], Ys2[acc], K_last)
        final = dict(zip(("primal_residual", "dual_residual", "mu", "rho", "cost", "omega", "eta"), out[3:]))
        return (code, n_iter, trace[:n_iter], restoration[:n_iter], xs, us, lams, lamT, (K_last if accepted else None),
                final)

    def run(self, xs, us, opt):
        """Solve from ``(xs, us)`` with zero multipliers (Armijo on the merit; the filter's loop is
        `solvers/iddp_filter_loop.py:run`): `outputs`."""
        iterate, trace, restoration, reals, flags = self.inputs(xs, us, opt)
        out = solve_loop(*self.c.addresses, *self.c.buffers, self.c.pool(opt.threads), *self.problem, *iterate,
                         *self.derivs, *self.gains, *self.step, *self.trial, reals, np.array(flags, np.int64), trace)
        return self.outputs(out, iterate, trace, restoration)


def compiled_loop(ocp: OCP, exact_hessian: bool) -> CompiledLoop:
    """The OCP's `CompiledLoop` (built once per OCP and Hessian variant, kept in ``ocp.evaluators``)."""
    key = ("compiled_loop", bool(exact_hessian))
    if key not in ocp.evaluators:
        ocp.evaluators[key] = CompiledLoop(ocp, bool(exact_hessian))
    return ocp.evaluators[key]


# ----------------------------------------------------------------------------------------------------------------
# the loop (numba). Every comparison and min/max below is written the way `solvers/iddp.py` evaluates it in
# Python (``max(a, b)`` keeps ``a`` unless ``b > a``), so that the two loops take the same branches.

@intrinsic
def _casadi_call(typingctx, address, arg, res, iw, w):
    """``((int (*)(const double**, double**, casadi_int*, double*, int)) address)(arg, res, iw, w, 0)``: CasADi's
    generated C signature, every pointer given as an address."""
    if not all(isinstance(t, types.Integer) for t in (address, arg, res, iw, w)):
        return None
    sig = types.int32(address, arg, res, iw, w)

    def codegen(context, builder, signature, args):
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.IntType(32), [i8p, i8p, i8p, i8p, ir.IntType(32)])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        ptrs = [builder.inttoptr(a, i8p) for a in args[1:]]
        return builder.call(fn, [*ptrs, ir.Constant(ir.IntType(32), 0)])

    return sig, codegen


@njit(cache=True)
def _call(fn, argp, resp, iw, w) -> bool:
    """Call the compiled CasADi function at address ``fn`` on the pointer arrays; True when it returns 0."""
    return _casadi_call(fn, argp.ctypes.data, resp.ctypes.data, iw.ctypes.data, w.ctypes.data) == 0


@njit(cache=True)
def _pymax(a, b):
    return b if b > a else a


@njit(cache=True)
def _pymin(a, b):
    return b if b < a else a


@intrinsic
def _casadi_call_n(typingctx, address, arg, res, iw, w, n):
    """`_casadi_call` with ``n`` as the last argument: a lanes function (`problems.lanes`) on ``n`` stages."""
    if not all(isinstance(t, types.Integer) for t in (address, arg, res, iw, w, n)):
        return None
    sig = types.int32(address, arg, res, iw, w, n)

    def codegen(context, builder, signature, args):
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.IntType(32), [i8p, i8p, i8p, i8p, ir.IntType(32)])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        ptrs = [builder.inttoptr(a, i8p) for a in args[1:5]]
        return builder.call(fn, [*ptrs, builder.trunc(args[5], ir.IntType(32))])

    return sig, codegen


@njit(cache=True)
def _packed(P, xs, us, lams, costs, lx, lu, c, Cx, Cu, Cy, H) -> bool:
    """Whether every array is C-contiguous: stage t's row at t times the row length, as a lanes function reads."""
    return (P.flags.c_contiguous and xs.flags.c_contiguous and us.flags.c_contiguous and lams.flags.c_contiguous
            and costs.flags.c_contiguous and lx.flags.c_contiguous and lu.flags.c_contiguous and c.flags.c_contiguous
            and Cx.flags.c_contiguous and Cu.flags.c_contiguous and Cy.flags.c_contiguous and H.flags.c_contiguous)


@njit(cache=True)
def _stage_derivatives(f_sd, argp, resp, iw, w, P, xs, us, lams, costs, lx, lu, c, Cx, Cu, Cy, H, lo, hi) -> bool:
    """The one-stage derivative function at stages ``lo … hi-1``, on one set of pointer and work arrays: ``f_sd``
    is (its address, its lanes function's), one call of the lanes function (`problems.lanes`, the same outputs)
    when there is one (nonzero), else one call per stage."""
    f_one, f_lanes = f_sd
    if hi <= lo:
        return True
    if f_lanes != 0 and _packed(P, xs, us, lams, costs, lx, lu, c, Cx, Cu, Cy, H):
        _point_at_stage(lo, argp, resp, P, xs, us, lams, costs, lx, lu, c, Cx, Cu, Cy, H)
        return _casadi_call_n(f_lanes, argp.ctypes.data, resp.ctypes.data, iw.ctypes.data, w.ctypes.data, hi - lo) == 0
    ok = True
    for t in range(lo, hi):
        _point_at_stage(t, argp, resp, P, xs, us, lams, costs, lx, lu, c, Cx, Cu, Cy, H)
        ok = _call(f_one, argp, resp, iw, w) and ok
    return ok


@njit(cache=True)
def _point_at_stage(t, argp, resp, P, xs, us, lams, costs, lx, lu, c, Cx, Cu, Cy, H) -> None:
    """The stage derivative function's argument and result pointers at stage t (the first of a lanes call's)."""
    argp[0], argp[1], argp[2] = xs[t].ctypes.data, us[t].ctypes.data, xs[t + 1].ctypes.data
    argp[3], argp[4] = P[t].ctypes.data, lams[t].ctypes.data
    resp[0], resp[1], resp[2], resp[3] = costs[t:].ctypes.data, lx[t].ctypes.data, lu[t].ctypes.data, c[t].ctypes.data
    resp[4], resp[5], resp[6], resp[7] = Cx[t].ctypes.data, Cu[t].ctypes.data, Cy[t].ctypes.data, H[t].ctypes.data


@njit(cache=True, parallel=True)
def _stage_derivatives_threaded(f_sd, pool, P, xs, us, lams, costs, lx, lu, c, Cx, Cu, Cy, H) -> bool:
    """`_stage_derivatives` with the stages cut into one contiguous block per row of ``pool``, the blocks on
    numba's threads. A stage's outputs depend on its inputs only, so they are the one-thread outputs bit for bit."""
    ARG, RES, IW, W = pool
    n, N = ARG.shape[0], us.shape[0]
    oks = np.ones(n, np.bool_)
    for j in prange(n):
        oks[j] = _stage_derivatives(f_sd, ARG[j], RES[j], IW[j], W[j], P, xs, us, lams, costs, lx, lu, c, Cx, Cu,
                                    Cy, H, (N * j) // n, (N * (j + 1)) // n)
    return oks.all()


@njit(cache=True)
def _derivatives(f_sd, f_td, argp, resp, iw, w, pool, P, pT, xs, us, lams, lamT,
                 costs, lx, lu, c, Cx, Cu, Cy, H, blob) -> bool:
    """`problems/fused.py:FusedDerivatives`: the one-stage derivative function at every stage (on as many threads
    as ``pool`` has rows, `CFunctions.pool`), then the terminal one."""
    if pool[0].shape[0] > 1:
        ok = _stage_derivatives_threaded(f_sd, pool, P, xs, us, lams, costs, lx, lu, c, Cx, Cu, Cy, H)
    else:
        ok = _stage_derivatives(f_sd, argp, resp, iw, w, P, xs, us, lams, costs, lx, lu, c, Cx, Cu, Cy, H, 0,
                                us.shape[0])
    argp[0], argp[1], argp[2] = xs[us.shape[0]].ctypes.data, pT.ctypes.data, lamT.ctypes.data
    resp[0] = blob.ctypes.data
    return _call(f_td, argp, resp, iw, w) and ok


@njit(cache=True)
def _trial(f_sv, f_tv, f_int, argp, resp, iw, w, P, pT, alpha, xs, dxs, us, dus,
           xt, ut, vals, tcosts, tc, tvals, tcT, adx) -> bool:
    """`problems/fused.py:TrialEvaluator`: ``(xs ⊕ αδx, us + αδu)`` and its stage and terminal values."""
    N = us.shape[0]
    ok = True
    for t in range(N + 1):
        for j in range(adx.shape[0]):
            adx[j] = alpha * dxs[t, j]
        argp[0], argp[1], resp[0] = xs[t].ctypes.data, adx.ctypes.data, xt[t].ctypes.data
        ok = _call(f_int, argp, resp, iw, w) and ok
    for t in range(N):
        for j in range(us.shape[1]):
            ut[t, j] = us[t, j] + alpha * dus[t, j]
    f_val, f_val_lanes = f_sv  # the stage values' function and its lanes function (0: none)
    if f_val_lanes != 0 and xt.flags.c_contiguous and ut.flags.c_contiguous and P.flags.c_contiguous \
            and vals.flags.c_contiguous:
        _point_at_values(0, argp, resp, P, xt, ut, vals)
        ok = _casadi_call_n(f_val_lanes, argp.ctypes.data, resp.ctypes.data, iw.ctypes.data, w.ctypes.data, N) == 0 and ok
    else:
        for t in range(N):
            _point_at_values(t, argp, resp, P, xt, ut, vals)
            ok = _call(f_val, argp, resp, iw, w) and ok
    for t in range(N):
        tcosts[t] = vals[t, 0]
        for i in range(tc.shape[1]):
            tc[t, i] = vals[t, 1 + i]
    argp[0], argp[1], resp[0] = xt[N].ctypes.data, pT.ctypes.data, tvals.ctypes.data
    ok = _call(f_tv, argp, resp, iw, w) and ok
    for i in range(tcT.shape[0]):
        tcT[i] = tvals[1 + i]
    return ok


@njit(cache=True)
def _point_at_values(t, argp, resp, P, xt, ut, vals) -> None:
    """The stage value function's argument and result pointers at stage t (the first of a lanes call's)."""
    argp[0], argp[1], argp[2], argp[3] = xt[t].ctypes.data, ut[t].ctypes.data, xt[t + 1].ctypes.data, P[t].ctypes.data
    resp[0] = vals[t].ctypes.data


@njit(cache=True)
def armijo_search(f_sv, f_tv, f_int, argp, resp, iw, w, P, pT, xs, dxs, us, dus, trial, v0, slope, lam_k, lamT_k, mu,
                  pd, lams, lamT, dlams, dlamT, c1, ls_beta, alpha_min):
    """Armijo backtracking on the merit, eq. (23) (solvers/iddp.py:_armijo): ``(ok, α, r)`` with α = −1 when no
    step in [alpha_min, 1] decreases it enough (the last trial's point is in ``trial``), r the full step's
    actual/predicted decrease; ``ok`` False when a C function failed."""
    xt, ut, vals, tcosts, tc, tvals, tcT, adx = trial
    trial_alpha = 1.0
    slack = 1e-13 * _pymax(1.0, abs(v0))
    bound = c1 * _pymin(slope, 0.0)
    ratio = _full_step_ratio(v0, math.inf, slope)
    while trial_alpha >= alpha_min:
        if not _trial(f_sv, f_tv, f_int, argp, resp, iw, w, P, pT, trial_alpha, xs, dxs, us, dus,
                      xt, ut, vals, tcosts, tc, tvals, tcT, adx):
            return False, -1.0, ratio
        val = kernels.merit_value(tcosts, tvals[0], tc, tcT, lam_k, lamT_k, mu, pd, lams, lamT, dlams, dlamT,
                                  trial_alpha)
        if trial_alpha == 1.0 and math.isfinite(val):
            ratio = _full_step_ratio(v0, val, slope)
        if math.isfinite(val) and val <= v0 + trial_alpha * bound + slack:
            return True, trial_alpha, ratio
        trial_alpha *= ls_beta
    return True, -1.0, ratio


@njit(cache=True)
def step_constants(reals):
    """The loops' ``reals`` (`CompiledLoop.inputs`) that the step and ρ read:
    ``(ρ₀, ρ_min, ρ_max, ρ×, ρ÷, ratio_low, ratio_high, c₁, β, α_min, α_low, α_high)``."""
    return (reals[9], reals[10], reals[11], reals[12], reals[13], reals[14], reals[15], reals[16], reals[17],
            reals[18], reals[19], reals[20])


@njit(cache=True)
def bcl_start(reals):
    """μ₀, η₀, ω₀ (solvers/bcl.py:bcl_initial) from the loops' ``reals``."""
    tol_p, tol_d, mu0, eta0, omega0, bcl_alpha = reals[0], reals[1], reals[2], reals[5], reals[6], reals[7]
    return mu0, _pymax(eta0 / mu0 ** bcl_alpha, tol_p), _pymax(omega0 / mu0, tol_d)


@njit(cache=True)
def iteration_head(f_sd, f_td, argp, resp, iw, w, pool, P, pT, xs, us, lams, lamT, lam_k, lamT_k, dx0,
                   costs, lx, lu, c, Cx, Cu, Cy, H, blob, hx, cT, CT, every_step, mu, eta, omega, reals):
    """What both loops do first in an iteration: the derivatives at the iterate (eq. 9), the stopping test on
    ‖c‖∞ and ‖∇L‖∞ (eq. 21), then `proximal_center`. ``(code, h, cost, primal, dual, μ, η, ω, prox)``, code
    `RUNNING` when the iteration goes on to a step."""
    if not _derivatives(f_sd, f_td, argp, resp, iw, w, pool, P, pT, xs, us, lams, lamT, costs, lx, lu, c, Cx, Cu, Cy,
                        H, blob):
        return C_FAILED, np.nan, np.nan, np.nan, np.nan, mu, eta, omega, np.nan
    h = blob[0]
    cost = kernels.total_cost(costs, h)
    primal = kernels.primal_inf(c, cT, dx0)
    dual = kernels.lagrangian_gradient_inf(lx, lu, Cx, Cu, Cy, hx, CT, lams, lamT)
    if not (math.isfinite(primal) and math.isfinite(dual)):
        return NON_FINITE, h, cost, primal, dual, mu, eta, omega, np.nan
    if primal <= reals[0] and dual <= reals[1]:
        return CONVERGED, h, cost, primal, dual, mu, eta, omega, np.nan
    mu, eta, omega, prox = proximal_center(every_step, c, cT, lams, lam_k, lamT, lamT_k, primal, dual, mu, eta, omega,
                                           reals)
    return RUNNING, h, cost, primal, dual, mu, eta, omega, prox


@njit(cache=True)
def proximal_center(every_step, c, cT, lams, lam_k, lamT, lamT_k, primal, dual, mu, eta, omega, reals):
    """λᵏ and μ, η, ω after the stopping test: λᵏ ← λ at every step (μ fixed), or the BCL outer update when
    the inner (proximal) problem is solved to ω_k, eq. (19) (solvers/bcl.py:bcl_update). ``(μ, η, ω, prox)``."""
    if every_step:
        lam_k[:, :] = lams
        lamT_k[:] = lamT
        return mu, eta, omega, 0.0
    tol_p, tol_d, mu_factor, mu_max, eta0, omega0, bcl_alpha, bcl_beta = (
        reals[0], reals[1], reals[3], reals[4], reals[5], reals[6], reals[7], reals[8])
    prox = np.nan
    for _ in range(20):
        prox = kernels.prox_inf(c, cT, lams, lam_k, lamT, lamT_k, mu)
        if _pymax(dual, prox) > omega:
            break
        if primal <= eta:
            eta = _pymax(eta / mu ** bcl_beta, tol_p)
            omega = _pymax(omega / mu, tol_d)
            lam_k[:, :] = lams
            lamT_k[:] = lamT
        else:
            mu = _pymin(mu * mu_factor, mu_max)
            eta = _pymax(eta0 / mu ** bcl_alpha, tol_p)
            omega = _pymax(omega0 / mu, tol_d)
    return mu, eta, omega, prox


@njit(cache=True)
def step_multipliers(lams, lamT, alpha, dlams, dlamT):
    """λ ← λ + αδλ, λ_N ← λ_N + αδλ_N (eq. 13), in place."""
    for t in range(lams.shape[0]):
        for i in range(lams.shape[1]):
            lams[t, i] = lams[t, i] + alpha * dlams[t, i]
    for i in range(lamT.shape[0]):
        lamT[i] = lamT[i] + alpha * dlamT[i]


@njit(cache=True)
def write_row(row, primal, dual, prox, mu, rho, alpha, merit, cost, omega, eta):
    """One iteration's trace entry, in `TRACE_KEYS` order."""
    row[0], row[1], row[2], row[3], row[4] = primal, dual, prox, mu, rho
    row[5], row[6], row[7], row[8], row[9] = alpha, merit, cost, omega, eta


@njit(cache=True)
def rho_after_step(rule, rho, alpha, ratio, rho_min, rho_max, rho_inc, rho_dec, ratio_low, ratio_high, alpha_low,
                   alpha_high):
    """ρ after a step accepted at ``alpha`` (`RHO_RULES`): `solvers/iddp.py:rho_from_ratio`,
    `rho_from_step_length`, or the paper's ×rho_decrease."""
    if rule == 1:
        if alpha < 1.0 and ratio < ratio_low:
            return _pymin(rho_max, rho * rho_inc)
        if alpha == 1.0 or ratio > ratio_high:
            return _pymax(rho_min, rho * rho_dec)
        return rho
    if rule == 2:
        if alpha <= alpha_low:
            return _pymin(rho_max, rho * rho_inc)
        if alpha >= alpha_high:
            return _pymax(rho_min, rho * rho_dec)
        return rho
    return _pymax(rho_min, rho * rho_dec)


@njit(cache=True)
def _full_step_ratio(v0, unit_merit, slope):
    """`solvers/iddp.py:full_step_ratio`."""
    predicted = -0.5 * slope
    if predicted <= 1e-13 * _pymax(1.0, abs(v0)):
        return 1.0
    return (v0 - unit_merit) / predicted


@njit(cache=True)
def solve_loop(f_sd, f_td, f_sv, f_tv, f_int, f_diff, argp, resp, iw, w, pool, P, pT, x0,
               xs, us, lams, lamT, lam_k, lamT_k, dx0, K_last,
               costs, lx, lu, c, Cx, Cu, Cy, H, blob, hx, cT, CT, hxx,
               Ls2, Ys2, xiT, XiT, acc,
               dxs, dus, dlams, dlamT,
               xt, ut, vals, tcosts, tc, tvals, tcT, adx,
               reals, flags, trace):
    """`solvers/iddp.py:solve` for the options `unsupported` admits; arrays are updated in place.
    Returns ``(code, iterations, accepted, primal, dual, μ, ρ, cost, ω, η)`` (the final entry's values)."""
    (rho, rho_min, rho_max, rho_inc, rho_dec, ratio_low, ratio_high, c1, ls_beta, alpha_min, alpha_low,
     alpha_high) = step_constants(reals)
    max_iter, pd, rho_rule, every_step = flags[0], flags[1] != 0, flags[2], flags[3] != 0
    # x̄₀ ⊖ x₀ of the guess
    argp[0], argp[1], resp[0] = xs[0].ctypes.data, x0.ctypes.data, dx0.ctypes.data
    if not _call(f_diff, argp, resp, iw, w):
        return C_FAILED, 0, False, np.nan, np.nan, reals[2], rho, np.nan, np.nan, np.nan
    mu, eta, omega = bcl_start(reals)
    code, n_iter, accepted = MAX_ITER, 0, False
    primal, dual, cost, prox = np.nan, np.nan, np.nan, np.nan
    for it in range(max_iter + 1):
        code, h, cost, primal, dual, mu, eta, omega, prox = iteration_head(
            f_sd, f_td, argp, resp, iw, w, pool, P, pT, xs, us, lams, lamT, lam_k, lamT_k, dx0,
            costs, lx, lu, c, Cx, Cu, Cy, H, blob, hx, cT, CT, every_step, mu, eta, omega, reals)
        if code != RUNNING:
            break
        if it == max_iter:
            code = MAX_ITER
            break
        v0 = kernels.merit_value(costs, h, c, cT, lam_k, lamT_k, mu, pd, lams, lamT, lams, lamT, 0.0)
        alpha, ratio = -1.0, 1.0
        ws = 1 - acc[0]  # the factor set this iteration's passes write
        Ls, Ys = Ls2[ws], Ys2[ws]
        while rho <= rho_max:
            if not kernels.backward_pass_factors(H, lx, lu, c, Cx, Cu, Cy, hx, hxx, cT, CT, lams, lam_k, lamT, lamT_k,
                                                 mu, rho, xiT, XiT, Ls, Ys):
                rho *= rho_inc
                continue
            kernels.factor_rollout_kernel(Ls, Ys, Ys, c, lams, lam_k, mu, Cx, Cu, Cy, xiT, XiT, dx0, dxs, dus, dlams,
                                          dlamT)
            slope = kernels.merit_slope_kernel(lx, lu, Cx, Cu, Cy, hx, CT, c, cT, lam_k, lamT_k, mu, dxs, dus, pd,
                                               lams, lamT, dlams, dlamT)
            ok, alpha, ratio = armijo_search(f_sv, f_tv, f_int, argp, resp, iw, w, P, pT, xs, dxs, us, dus,
                                             (xt, ut, vals, tcosts, tc, tvals, tcT, adx), v0, slope, lam_k, lamT_k, mu,
                                             pd, lams, lamT, dlams, dlamT, c1, ls_beta, alpha_min)
            if not ok:
                return C_FAILED, it, accepted, primal, dual, mu, rho, cost, omega, eta
            if alpha >= 0.0:
                break
            rho *= rho_inc
        if alpha < 0.0:
            code = RHO_EXCEEDED
            n_iter = it
            break
        # the accepted trial point (xs ⊕ αδx, us + αδu), its x̄₀ ⊖ x₀, and λ + αδλ (eq. 13)
        xs[:, :] = xt
        us[:, :] = ut
        argp[0], argp[1], resp[0] = xt[0].ctypes.data, x0.ctypes.data, dx0.ctypes.data
        if not _call(f_diff, argp, resp, iw, w):
            code = C_FAILED
            break
        step_multipliers(lams, lamT, alpha, dlams, dlamT)
        acc[0] = ws  # K_last: these factors' (`CompiledLoop.outputs`)
        accepted = True
        write_row(trace[it], primal, dual, prox, mu, rho, alpha, v0, cost, omega, eta)
        n_iter = it + 1
        rho = rho_after_step(rho_rule, rho, alpha, ratio, rho_min, rho_max, rho_inc, rho_dec, ratio_low, ratio_high,
                             alpha_low, alpha_high)
    return code, n_iter, accepted, primal, dual, mu, rho, cost, omega, eta
