"""The transcribed optimal control problem every solver consumes (paper eq. 3).

    min  Σ_t ℓ_t(x_t, u_t) + h(x_N)
    s.t. c_t(x_t, u_t, x_{t+1}) = [F(x_t, u_t, x_{t+1}); g_t(x_t, u_t)] = 0,  t < N
         lower_t ≤ b_t(x_t, u_t) ≤ upper_t   (the last rows of c_t, when the task has bounds)
         c_N(x_N) = 0,   x_0 = x̄_0

One CasADi function per kind (stage cost, stage constraint, terminal cost,
terminal constraint) is shared by all stages; what varies along the horizon
(targets, weights, which term is active at which stage) is a per-stage parameter
vector. That makes every stage evaluation of an iteration one batched call
(`Function.map`), compiled once per problem structure.

Derivatives are taken in tangent coordinates: ``∂/∂δx f(x ⊕ δx)`` at ``δx = 0``,
so Jacobians and Hessians are on the state manifold.
"""
from __future__ import annotations

import hashlib
import sys
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from problems.buffered import BufferedFunction
from problems import codegen, lanes
from problems.state_space import StateSpace


@dataclass
class StageValues:
    """Zeroth-order quantities along a trajectory."""

    costs: np.ndarray  # (N,)  ℓ_t
    c: np.ndarray  # (N, nc)  stage constraints, dynamics rows first
    terminal_cost: float
    cT: np.ndarray  # (nT,)

    @property
    def total_cost(self) -> float:
        return float(self.costs.sum() + self.terminal_cost)


@dataclass
class StageDerivatives(StageValues):
    """First and second derivatives of all stages (tangent coordinates).

    ``H`` blocks are the Hessian of the stage Lagrangian ``ℓ + λᵀc`` (eq. 9) over
    ``(δx, δu, δy)``; with a Gauss–Newton approximation they hold ``ℓ''`` only.
    """

    lx: np.ndarray = field(default=None)  # (N, ndx)
    lu: np.ndarray = field(default=None)  # (N, nu)
    Cx: np.ndarray = field(default=None)  # (N, nc, ndx)
    Cu: np.ndarray = field(default=None)  # (N, nc, nu)
    Cy: np.ndarray = field(default=None)  # (N, nc, ndx)
    H: np.ndarray = field(default=None)  # (N, nz, nz), z = (δx, δu, δy)
    hx: np.ndarray = field(default=None)  # (ndx,)
    hxx: np.ndarray = field(default=None)  # (ndx, ndx)  includes λ_N·c_N''
    CT: np.ndarray = field(default=None)  # (nT, ndx)


@dataclass
class OCP:
    """Implicit-dynamics OCP: CasADi stage functions + per-stage parameters."""

    space: StateSpace
    nu: int
    dt: float
    x0: np.ndarray
    stage_cost: ca.Function  # (x, u, p) -> ℓ
    stage_constraint: ca.Function  # (x, u, y, p) -> c, rows [:n_dynamics] are F(x,u,y)
    terminal_cost: ca.Function  # (x, p) -> h
    terminal_constraint: ca.Function  # (x, p) -> c_N
    stage_params: np.ndarray  # (N, n_p)
    terminal_params: np.ndarray  # (n_pT,)
    n_dynamics: int
    constraint_labels: list[str]  # one per stage-constraint row
    terminal_labels: list[str]
    name: str = "ocp"
    #: the last ``n_inequality`` stage rows are boxes ``stage_lower[t] ≤ c_t ≤ stage_upper[t]``
    #: (the other rows are equalities ``c_t = 0``)
    n_inequality: int = 0
    #: ``φ(x, u)`` with ``F = φ(x, u) ⊖ y`` when the integrator is explicit (a shooting solver's step map),
    #: None for an implicit one (solve ``F = 0``: problems/dynamics_solve.py)
    explicit_step: ca.Function | None = None
    stage_lower: np.ndarray | None = None  # (N, n_inequality)
    stage_upper: np.ndarray | None = None  # (N, n_inequality)
    compile: bool = False  # C code generation of the derivative functions
    cache_dir: str | None = None

    @property
    def N(self) -> int:
        return int(self.stage_params.shape[0])

    @property
    def nc(self) -> int:
        return int(self.stage_constraint.size1_out(0))

    def __post_init__(self):
        if self.n_inequality:
            shape = (self.N, self.n_inequality)
            for key in ("stage_lower", "stage_upper"):
                if getattr(self, key) is None or np.shape(getattr(self, key)) != shape:
                    raise ValueError(f"OCP.{key} must have shape {shape}")

    @property
    def inequality_rows(self) -> slice:
        """The box rows of ``c_t`` (empty when the task has none)."""
        return slice(self.nc - self.n_inequality, self.nc)

    @property
    def nT(self) -> int:
        return int(self.terminal_constraint.size1_out(0))

    @cached_property
    def batched_values(self) -> "BatchedValues":
        """The zeroth-order evaluator of all stages (one mapped call); built on first use."""
        return BatchedValues(self)

    @cached_property
    def batched_derivatives(self) -> "BatchedDerivatives":
        """The first/second-order evaluator of all stages (one mapped call per kind); built on first use."""
        return BatchedDerivatives(self)

    def values(self, xs: np.ndarray, us: np.ndarray) -> StageValues:
        """Costs and constraint residuals along ``(xs, us)`` (one batched call)."""
        return self.batched_values(xs, us)

    def derivatives(self, xs: np.ndarray, us: np.ndarray, lams: np.ndarray, lamT: np.ndarray,
                    exact_hessian: bool = True) -> StageDerivatives:
        """All stage derivatives of one iteration (one batched call per kind); built on first use."""
        return self.batched_derivatives(xs, us, lams, lamT, exact_hessian)

    @cached_property
    def evaluators(self) -> dict:
        """Store of the evaluators solvers' backends build on this OCP (problems/fused.py,
        problems/dynamics_solve.py), so that a warm-up and the timed solve share them."""
        return {}

    def maybe_compiled(self, fn: ca.Function) -> ca.Function:
        """``fn`` compiled to C (cached on disk) when this OCP is compiled, else ``fn`` itself."""
        if not self.compile:
            return fn
        self.libraries[fn.name()] = path = codegen.compiled_path(fn, self.cache_dir)
        return codegen._load(fn.name(), path)

    @cached_property
    def structure_key(self) -> str:
        """sha256 of what the stage functions' derivatives are built from: the serialized stage and terminal
        functions and the state space's ⊕ (not the per-stage parameters: seeds and Δt share a structure)."""
        sp = self.space
        x, dx = ca.SX.sym("x", sp.nx), ca.SX.sym("dx", sp.ndx)
        integrate = ca.Function("integrate", [x, dx], [sp.integrate_sym(x, dx)])
        h = hashlib.sha256()
        for fn in (self.stage_cost, self.stage_constraint, self.terminal_cost, self.terminal_constraint, integrate):
            h.update(fn.serialize().encode() + b"\0")
        return h.hexdigest()

    @cached_property
    def libraries(self) -> dict:
        """The shared library of every function `maybe_compiled` compiled, by function name (what a
        library calling into them links against: `problems.codegen.compiled_library`)."""
        return {}


def _symbols(ocp: OCP) -> dict:
    sp = ocp.space
    return dict(x=ca.SX.sym("x", sp.nx), y=ca.SX.sym("y", sp.nx), u=ca.SX.sym("u", ocp.nu),
                p=ca.SX.sym("p", ocp.stage_params.shape[1]), pT=ca.SX.sym("pT", len(ocp.terminal_params)),
                lam=ca.SX.sym("lam", ocp.nc), lamT=ca.SX.sym("lamT", ocp.nT))


class BatchedValues:
    """Zeroth-order evaluation of all stages: one mapped call."""

    def __init__(self, ocp: OCP):
        s = _symbols(ocp)
        x, y, u, p, pT = s["x"], s["y"], s["u"], s["p"], s["pT"]
        stage = ca.Function("stage_val", [x, u, y, p],
                            [ca.densify(ca.vertcat(ocp.stage_cost(x, u, p), ocp.stage_constraint(x, u, y, p)))])
        term = ca.Function("term_val", [x, pT],
                           [ca.densify(ca.vertcat(ocp.terminal_cost(x, pT), ocp.terminal_constraint(x, pT)))])
        #: one-stage functions (compiled when the OCP is): (x, u, y, p) -> [ℓ; c], (x, pT) -> [h; c_N]
        self.stage_fn, self.term_fn = ocp.maybe_compiled(stage), ocp.maybe_compiled(term)
        self._stage_sym, self._compile, self._cache_dir = stage, ocp.compile, ocp.cache_dir
        self.stage = BufferedFunction(self.stage_fn.map(ocp.N), ocp.N)
        self.term = BufferedFunction(self.term_fn)
        self.P, self.pT = ocp.stage_params, ocp.terminal_params

    @cached_property
    def lanes(self) -> tuple[Path, int] | None:
        """``(library, work size)`` of the stage function's lanes form (`problems.lanes`), for the compiled loop's
        line-search trials (built on first use); None when there is none."""
        lib = lanes.stage_library(self._stage_sym, self._cache_dir)[0] if self._compile else None
        return None if lib is None else (lib, lanes.work_size(self._stage_sym))

    def __call__(self, xs, us) -> StageValues:
        xs, us = np.asarray(xs, float), np.asarray(us, float)
        out = self.stage(xs[:-1], us, xs[1:], self.P)
        outT = self.term(xs[-1], self.pT).ravel()
        return StageValues(costs=out[:, 0].copy(), c=out[:, 1:].copy(), terminal_cost=float(outT[0]), cT=outT[1:].copy())


def stage_derivatives(stage_outs: list[np.ndarray], terminal: np.ndarray, dims: tuple, N: int) -> StageDerivatives:
    """`StageDerivatives` viewing the outputs of a derivative evaluation: the eight per-stage
    arrays ``(ℓ, ℓ_x, ℓ_u, c, C_x, C_u, C_y, H)`` and the terminal blob ``[h, h_x, c_N, C_N, h_xx]``."""
    nx, ndx, nu, nc, nT = dims
    l, lx, lu, c, Cx, Cu, Cy, H = stage_outs
    hT, hx, cT, CT, hxx = np.split(terminal.reshape(-1), np.cumsum([1, ndx, nT, nT * ndx]))
    nz = 2 * ndx + nu
    return StageDerivatives(
        costs=l[:, 0], c=c, terminal_cost=float(hT[0]), cT=cT, lx=lx, lu=lu,
        Cx=Cx.reshape(N, nc, ndx), Cu=Cu.reshape(N, nc, nu), Cy=Cy.reshape(N, nc, ndx), H=H.reshape(N, nz, nz),
        hx=hx, hxx=hxx.reshape(ndx, ndx), CT=CT.reshape(nT, ndx))


#: the one-stage derivative functions (compiled when the OCP is) of every OCP structure this process has
#: built, by `OCP.structure_key`: a sweep worker derives, hashes and loads each structure once, not once
#: per run (deriving and serializing the UR5's exact Hessian costs ~0.1-0.2 s a run); each entry is
#: ``(stage, term, patterns, libraries, pending)``, ``pending`` the functions whose background-built library is
#: still awaited (`_load_published`)
_ONE_STAGE: dict[tuple, tuple] = {}


#: the lanes library (`problems.lanes.stage_library`) of each `_ONE_STAGE` entry's stage derivative function, by the
#: same key: ``(library or None, its key inputs or None, its work size)``
_LANES: dict[tuple, tuple] = {}


def forget_one_stage_functions() -> None:
    """Empty `_ONE_STAGE`: the next OCP of each structure derives its one-stage functions again and loads the
    library `problems.codegen.compiled_path` then names (`make bench`, after a background build)."""
    _ONE_STAGE.clear()
    _LANES.clear()


def _load_published(key: tuple) -> None:
    """Swap a `_ONE_STAGE` entry's `-O0` library for its `-O2` one (`codegen.BACKGROUND_FLAGS`) once a background
    build has published it, so that a long-lived process (a sweep worker) does not keep the slower library for all its runs. Both libraries
    compile the same C without fast-math: bit-equal outputs, the same iterates."""
    stage, term, patterns, libraries, pending = _ONE_STAGE[key]
    for name in pending:
        lib = codegen.faster_library(libraries[name])
        if lib is None:
            continue
        fn = codegen._load(name, lib)
        stage, term = (fn if f.name() == name else f for f in (stage, term))
        libraries = {**libraries, name: lib}
        pending = tuple(k for k in pending if k != name)
        print(f"[codegen] {name}: loaded the {codegen.BACKGROUND_FLAGS} library (built in the background) -> {lib}",
              file=sys.stderr, flush=True)
    _ONE_STAGE[key] = (stage, term, patterns, libraries, pending)


class BatchedDerivatives:
    """First and second derivatives of all stages in tangent coordinates: one mapped call."""

    def __init__(self, ocp: OCP):
        self.ocp = ocp
        sp = ocp.space
        self.dims = (sp.nx, sp.ndx, ocp.nu, ocp.nc, ocp.nT)
        self._ready: dict[bool, tuple] = {}
        self._compiled: dict[bool, tuple] = {}
        #: structural sparsity of (C_z, H, C_N, h_xx) before densifying, per Hessian variant (set by `one_stage`)
        self.patterns: dict[bool, tuple[ca.Sparsity, ...]] = {}
        self.P, self.pT = ocp.stage_params, ocp.terminal_params

    @cached_property
    def _sym(self) -> dict:
        """The symbolic pieces; each Hessian variant (exact / Gauss–Newton) is built from them on first use."""
        ocp, sp = self.ocp, self.ocp.space
        ndx, nu = sp.ndx, ocp.nu
        s = _symbols(ocp)
        x, y, u, p, pT, lam, lamT = (s[k] for k in ("x", "y", "u", "p", "pT", "lam", "lamT"))
        dx, du, dy = ca.SX.sym("dx", ndx), ca.SX.sym("du", nu), ca.SX.sym("dy", ndx)
        z = ca.vertcat(dx, du, dy)
        xe, ue, ye = sp.integrate_sym(x, dx), u + du, sp.integrate_sym(y, dy)
        le = ocp.stage_cost(xe, ue, p)
        ce = ocp.stage_constraint(xe, ue, ye, p)
        xT = sp.integrate_sym(x, dx)
        return dict(x=x, y=y, u=u, p=p, pT=pT, lam=lam, lamT=lamT, dx=dx, z=z, le=le, ce=ce,
                    Jc=ca.jacobian(ce, z), gl=ca.gradient(le, z),
                    hT=ocp.terminal_cost(xT, pT), cTe=ocp.terminal_constraint(xT, pT))

    def symbolic(self, exact: bool) -> tuple[ca.Function, ca.Function]:
        """The one-stage ``(x, u, y, p, λ) -> (ℓ, ℓ_x, ℓ_u, c, C_x, C_u, C_y, H)`` and terminal
        ``(x, p_T, λ_N) -> [h, h_x, c_N, C_N, h_xx]`` functions (H: exact λ·c'' or Gauss–Newton)."""
        S = self._sym
        ndx, nu = self.dims[1], self.dims[2]
        z, le, ce, Jc, gl, dx, hT, cTe = (S[k] for k in ("z", "le", "ce", "Jc", "gl", "dx", "hT", "cTe"))
        tag = "exact" if exact else "gn"
        Hz = ca.hessian(le + ca.dot(S["lam"], ce) if exact else le, z)[0]
        # one output per quantity: each lands in its own contiguous array (views, no copies)
        outs = [le, gl[:ndx], gl[ndx:ndx + nu], ce, ca.vec(Jc[:, :ndx].T), ca.vec(Jc[:, ndx:ndx + nu].T),
                ca.vec(Jc[:, ndx + nu:].T), ca.vec(Hz)]
        outs = [ca.densify(o) for o in ca.substitute(outs, [z], [ca.DM.zeros(z.shape)])]
        # common subexpressions merged (the same operations on the same values: bit-equal outputs): the exact
        # Hessian repeats many; 26 % fewer instructions on Solo-8 (318 669 -> 234 744), 18 % on the UR5
        outs = ca.cse(outs)
        stage = ca.Function(f"stage_der_{tag}", [S["x"], S["u"], S["y"], S["p"], S["lam"]], outs)
        HT = ca.hessian(hT + ca.dot(S["lamT"], cTe) if exact else hT, dx)[0]
        outT = ca.vertcat(hT, ca.gradient(hT, dx), cTe, ca.vec(ca.jacobian(cTe, dx).T), ca.vec(HT))
        outT = ca.cse(ca.densify(ca.substitute(outT, dx, ca.DM.zeros(ndx))))
        term = ca.Function(f"term_der_{tag}", [S["x"], S["pT"], S["lamT"]], [outT])
        self.patterns[exact] = (Jc.sparsity(), Hz.sparsity(), ca.jacobian(cTe, dx).sparsity(), HT.sparsity())
        return stage, term

    def _memo_key(self, exact: bool) -> tuple:
        """The `_ONE_STAGE` (and `_LANES`) key of this OCP's one-stage functions."""
        ocp = self.ocp
        return bool(exact), ocp.compile, ocp.cache_dir, ocp.structure_key

    def one_stage(self, exact: bool) -> tuple[ca.Function, ca.Function]:
        """`symbolic`, compiled when the OCP is (only the variant that is actually used); shared by every
        OCP of the same structure in this process (`_ONE_STAGE`)."""
        if exact not in self._compiled:
            ocp = self.ocp
            key = self._memo_key(exact)
            if key not in _ONE_STAGE:
                symbolic = self.symbolic(exact)
                # the lanes library first: a large function's background build of it then starts before the
                # scalar library's build (it is what the compiled loop runs)
                lib, inputs = lanes.stage_library(symbolic[0], ocp.cache_dir) if ocp.compile else (None, None)
                stage, term = (ocp.maybe_compiled(f) for f in symbolic)
                libraries = {f.name(): ocp.libraries[f.name()] for f in (stage, term) if f.name() in ocp.libraries}
                # the large functions this process holds at -O0 while their -O2 library is awaited
                pending = tuple(k for k, lib in libraries.items() if codegen.awaits_faster(lib))
                _ONE_STAGE[key] = (stage, term, self.patterns[exact], libraries, pending)
                _LANES[key] = (lib, inputs, lanes.work_size(symbolic[0]))
            else:
                _load_published(key)
            stage, term, self.patterns[exact], libraries, _ = _ONE_STAGE[key]
            ocp.libraries.update(libraries)
            self._compiled[exact] = (stage, term)
        return self._compiled[exact]

    def lanes_library(self, exact: bool) -> tuple[Path, int] | None:
        """``(library, work size)`` of the lanes form (`problems.lanes`: four stages per operation, the same
        outputs) of the compiled one-stage derivative function, when there is one: built with it, or published
        since by a background build; None otherwise (``compile: false``, lanes off, or not yet built)."""
        self.one_stage(exact)
        key = self._memo_key(exact)
        lib, inputs, work = _LANES.get(key, (None, None, 0))
        if lib is None and inputs is not None:
            lib = lanes.published(inputs, self.ocp.cache_dir)
            if lib is not None:
                _LANES[key] = (lib, inputs, work)
                print(f"[lanes] {inputs['name']}: loaded the library built in the background -> {lib}",
                      file=sys.stderr, flush=True)
        return None if lib is None else (lib, work)

    def _functions(self, exact: bool):
        if exact not in self._ready:
            stage, term = self.one_stage(exact)
            self._ready[exact] = (BufferedFunction(stage.map(self.ocp.N), self.ocp.N), BufferedFunction(term))
        return self._ready[exact]

    def __call__(self, xs, us, lams, lamT, exact_hessian) -> StageDerivatives:
        stage, term = self._functions(bool(exact_hessian))
        xs, us = np.asarray(xs, float), np.asarray(us, float)
        outs = stage.call_all(xs[:-1], us, xs[1:], self.P, lams)
        return stage_derivatives(outs, term(xs[-1], self.pT, lamT), self.dims, self.ocp.N)
