"""Fused, persistent evaluators for a solver's inner loop.

`OCP.derivatives` and `OCP.values` are general: fresh arrays every call, several
CasADi calls (stages, terminal, the manifold ⊕). Inside an iteration that Python
glue (binding outputs, splitting blobs, one call per kind) costs ~0.3 ms whatever
N is, which is what bends time-per-iteration away from linear at small N
(`make bench`). These evaluators wrap the same one-stage functions — compiled or
not, exactly as the OCP has them — into a single CasADi MX function per use, with
their NumPy memory bound once: one trigger per derivative evaluation, one per
line-search trial. Their outputs are overwritten by the next call.
"""
from __future__ import annotations

import ctypes

import casadi as ca
import numpy as np

from problems import lanes as lanes_module
from problems.buffered import BufferedFunction
from problems.ocp import OCP, StageDerivatives, StageValues, stage_derivatives


class _LanesStages:
    """The stage derivatives through the one-stage function's lanes library (`problems.lanes`; the same outputs as
    the scalar library): one ctypes call for all stages, on bound C-ordered arrays, stage t in row t."""

    def __init__(self, ocp: OCP, stage: ca.Function, library, work: int):
        sp, N = ocp.space, ocp.N
        self._lib = ctypes.CDLL(str(library))  # kept loaded as long as this object lives
        self._fn = getattr(self._lib, lanes_module.symbol(stage))
        self._fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
        self.xs, self.us = np.zeros((N + 1, sp.nx)), np.zeros((N, ocp.nu))
        self.lams, self.P = np.zeros((N, ocp.nc)), np.ascontiguousarray(ocp.stage_params, float)
        self.outs = [np.full((N, stage.nnz_out(j)), np.nan) for j in range(stage.n_out())]
        self._w = np.zeros(work)
        args = (self.xs, self.us, self.xs[1:], self.P, self.lams)
        self._argp = (ctypes.c_void_p * len(args))(*[a.ctypes.data for a in args])
        self._resp = (ctypes.c_void_p * len(self.outs))(*[o.ctypes.data for o in self.outs])
        self._N = N
        # the lanes function does not store its constant +0.0 outputs (`problems.lanes.constant_zeros`), and the
        # Python loop edits the returned arrays in place (row scaling, box rows): those entries are reset to +0.0
        # before every call. Which they are: the entries a first call leaves NaN (a computed NaN among them is
        # harmless, the call overwrites it)
        self._call()
        self._zeros = [np.isnan(o[0]) for o in self.outs]

    def _call(self) -> None:
        if self._fn(self._argp, self._resp, None, self._w.ctypes.data, self._N) != 0:
            raise RuntimeError("the lanes function of the stage derivatives failed")

    def __call__(self, xs, us, lams) -> None:
        self.xs[:] = xs
        self.us[:] = us
        self.lams[:] = lams
        for o, zero in zip(self.outs, self._zeros):
            o[:, zero] = 0.0
        self._call()


class FusedDerivatives:
    """All stage and terminal derivatives (as `OCP.derivatives`) in one call: one CasADi call, or, when the
    stage derivatives have a lanes library (`problems.lanes`, compiled OCPs), one call of it and one of the
    terminal function."""

    def __init__(self, ocp: OCP, exact_hessian: bool = True):
        sp, N = ocp.space, ocp.N
        nx, nu, nc, nT = sp.nx, ocp.nu, ocp.nc, ocp.nT
        stage, term = ocp.batched_derivatives.one_stage(exact_hessian)
        lanes = ocp.batched_derivatives.lanes_library(exact_hessian) if ocp.compile else None
        self._lanes = None
        if lanes is not None:
            self._lanes = _LanesStages(ocp, stage, *lanes)
            self.buf = BufferedFunction(term, None, persistent=True)
            self.buf.set_input(1, ocp.terminal_params)
            self.d = stage_derivatives(self._lanes.outs, self.buf.outs[0], ocp.batched_derivatives.dims, N)
            self._hT = self.buf.outs[0].reshape(-1)[:1]
            return
        XS, U = ca.MX.sym("xs", nx, N + 1), ca.MX.sym("us", nu, N)
        LAM, lamT = ca.MX.sym("lams", nc, N), ca.MX.sym("lamT", nT)
        P, pT = ca.MX.sym("P", ocp.stage_params.shape[1], N), ca.MX.sym("pT", len(ocp.terminal_params))
        outs = stage.map(N)(XS[:, :N], U, XS[:, 1:], P, LAM)
        fn = ca.Function("fused_derivatives", [XS, U, LAM, lamT, P, pT], [*outs, term(XS[:, N], pT, lamT)])
        self.buf = BufferedFunction(fn, None, persistent=True)
        self.buf.set_input(4, ocp.stage_params)
        self.buf.set_input(5, ocp.terminal_params)
        *stage_outs, terminal = self.buf.outs
        self.d = stage_derivatives(stage_outs, terminal, ocp.batched_derivatives.dims, N)  # views of the bound outputs
        self._hT = terminal.reshape(-1)[:1]

    def __call__(self, xs, us, lams, lamT) -> StageDerivatives:
        """The derivatives at ``(xs, us)`` with multipliers ``(lams, lamT)`` in the λ·c'' terms.
        The returned object and its arrays are the same at every call."""
        b = self.buf
        if self._lanes is not None:
            self._lanes(xs, us, lams)
            b.set_input(0, np.asarray(xs)[-1])
            b.set_input(2, lamT)
        else:
            b.set_input(0, xs)
            b.set_input(1, us)
            b.set_input(2, lams)
            b.set_input(3, lamT)
        b.run()
        self.d.terminal_cost = float(self._hT[0])
        return self.d


class TrialEvaluator:
    """A line-search trial ``(xs ⊕ αδx, us + αδu)`` and its stage values in one call.

    `set_direction` binds the iterate and the step once per iteration; each call
    then only sets α. Also returns ``x̄₀ ⊖ x₀(α)``, the initial-state residual there.
    """

    def __init__(self, ocp: OCP):
        sp, N = ocp.space, ocp.N
        nx, ndx, nu = sp.nx, sp.ndx, ocp.nu
        vals = ocp.batched_values
        XS, DX = ca.MX.sym("xs", nx, N + 1), ca.MX.sym("dxs", ndx, N + 1)
        U, DU, alpha = ca.MX.sym("us", nu, N), ca.MX.sym("dus", nu, N), ca.MX.sym("alpha")
        P, pT = ca.MX.sym("P", ocp.stage_params.shape[1], N), ca.MX.sym("pT", len(ocp.terminal_params))
        x0 = ca.MX.sym("x0", nx)
        XT = sp.integrate_fn.map(N + 1)(XS, alpha * DX)
        UT = U + alpha * DU
        V = vals.stage_fn.map(N)(XT[:, :N], UT, XT[:, 1:], P)
        TV = vals.term_fn(XT[:, N], pT)
        dx0 = sp.difference_fn(XT[:, 0], x0)
        fn = ca.Function("line_search_trial", [XS, DX, U, DU, alpha, P, pT, x0],
                         [XT, UT, V[0, :], V[1:, :], TV[0], TV[1:], dx0])
        self.buf = BufferedFunction(fn, None, persistent=True)
        for i, value in ((5, ocp.stage_params), (6, ocp.terminal_params), (7, ocp.x0)):
            self.buf.set_input(i, value)
        self.xt, self.ut, costs, c, self._h, cT, self._dx0 = self.buf.outs
        self.v = StageValues(costs=costs.reshape(-1), c=c, terminal_cost=float("nan"), cT=cT.reshape(-1))

    def set_direction(self, xs, dxs, us, dus) -> None:
        b = self.buf
        b.set_input(0, xs)
        b.set_input(1, dxs)
        b.set_input(2, us)
        b.set_input(3, dus)

    def __call__(self, alpha: float) -> StageValues:
        """Stage values at step ``alpha`` (the same object at every call)."""
        self.buf.ins[4][0] = alpha
        self.buf.run()
        self.v.terminal_cost = float(self._h[0, 0])
        return self.v

    def point(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of the last trial's ``(xs, us, x̄₀ ⊖ x₀)``."""
        return self.xt.copy(), self.ut.copy(), self._dx0.reshape(-1).copy()


def fused_derivatives(ocp: OCP, exact_hessian: bool = True) -> FusedDerivatives:
    """The OCP's `FusedDerivatives` (built once per OCP and Hessian variant, kept in ``ocp.evaluators``)."""
    key = ("derivatives", bool(exact_hessian))
    if key not in ocp.evaluators:
        ocp.evaluators[key] = FusedDerivatives(ocp, bool(exact_hessian))
    return ocp.evaluators[key]


def trial_evaluator(ocp: OCP) -> TrialEvaluator:
    """The OCP's `TrialEvaluator` (built once per OCP, kept in ``ocp.evaluators``)."""
    if "trial" not in ocp.evaluators:
        ocp.evaluators["trial"] = TrialEvaluator(ocp)
    return ocp.evaluators["trial"]
