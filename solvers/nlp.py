"""General NLP solvers on the implicit transcription: CasADi's IPOPT and FATROP.

The OCP of ``transcribe(spec, integrator, dt)`` (the one IDDP solves, hard
constraints) becomes one NLP over ``w = (x_0, u_0, x_1, u_1, …, x_N)``::

    min  Σ_t ℓ_t(x_t, u_t) + h(x_N)
    s.t. −F(x_t, u_t, x_{t+1}) = 0,  g_t(x_t, u_t) = 0   (t < N; x_0 − x̄_0 = 0 with stage 0)
         c_N(x_N) = 0

built from the OCP's own CasADi functions with each stage's numeric parameters
substituted, so rows of path terms that are inactive at a stage vanish
symbolically and are dropped. Rows are ordered stage by stage (dynamics first,
then that stage's path constraints), which is the layout FATROP's automatic
structure detection needs: its gap-closing rows must read ``x_{k+1} − φ(x_k, u_k)``,
hence the sign flip of ``F = φ ⊖ y`` (the multipliers reported in ``Result.lams``
are converted back to the OCP's sign convention ``ℓ + λᵀc``).

Implicit schemes (the OCP has no ``explicit_step``, e.g. the variational
integrator) have no ``x_{k+1} − φ(x_k, u_k)`` form; for FATROP the next state is then
*lifted*: stage ``k`` gets the extra control ``w_k``, the gap-closing row is
``x_{k+1} − w_k = 0`` and ``F(x_k, u_k, w_k) = 0`` becomes a path constraint. IPOPT
takes the implicit rows as they are.

Derivatives (option ``derivatives``, `solvers.nlp_derivatives`): ``stage`` (IPOPT's default) installs
IPOPT's gradient, Jacobian and Hessian-of-the-Lagrangian callbacks, MX functions of one mapped call of
the OCP's one-stage derivative function (compiled to C with ``compile: true``: the same cached libraries
IDDP uses); ``library`` (FATROP's default: its CasADi interface takes no callbacks) compiles every NLP
function of that kind into one library ``casadi.nlpsol`` loads, with the stage parameters as the NLP's
parameter so one library (cached, linked against the stage functions' libraries, built in 2–3 s) serves
every seed of a task structure, horizon and integrator; ``casadi`` lets nlpsol differentiate the graph
and evaluate the derivatives on CasADi's virtual machine. Same solvers, same iterates up to round-off;
measured (UR5, N = 100; run time, casadi → stage/library, iterations equal): IPOPT Euler seed 0, paper
cost 8.3 → 1.07 s (65 iterations, 128 → 16.5 ms each), variational 3.9 → 0.29 s (22), the limited task
(N = 150) 9.5 → 2.2 s (40); FATROP regularized task Euler seed 0 3.98 → 0.35 s (29), variational
2.24 → 0.22 s (17).

Graph (option ``graph``): ``mx`` (default) calls the OCP's stage functions once per
stage — fast to set up (UR5, RK4, N = 20: 0.8 s) but CasADi's MX Hessian of the
Lagrangian evaluates ≈1.7× slower than ``sx``, which inlines every stage into one
scalar graph whose setup grows with N (same problem: 9.5 s). Measured again with IPOPT and
``derivatives: casadi`` (UR5 seed 0, paper cost; setup + run): at N = 100 about equal (Euler 9.4 s mx /
9.2 s sx, variational 6.9 / 7.5 s; per iteration 130 / 42 and 230 / 36 ms, `nlp_hess_l` and `nlp_jac_g`
are 90 % of an mx solve), at N = 20 sx is faster (1.7 / 1.4 s, 3.6 / 1.8 s). The iterates
differ by round-off (Euler, N = 100: 65 / 61 iterations, another local minimum); ``mx`` stays the
default; the harness times ``run()``.

States must live in a vector space (UR5, acrobot: ``nq = nv``); a robot with a
free-flyer or continuous joints raises (optimizing tangent increments is not
implemented).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from problems import validation as check
from solvers.base import Problem, Solver, SolverOptions, UnsupportedProblem
from solvers.nlp_derivatives import NLPFunctions
from solvers.result import Result


@dataclass
class NLP:
    """One NLP and the maps back to the OCP layout."""

    w: ca.SX | ca.MX
    f: ca.SX | ca.MX
    g: ca.SX | ca.MX
    N: int
    nx: int
    nu: int
    x_index: list[np.ndarray]  # positions of x_t in w
    u_index: list[np.ndarray]  # positions of u_t in w
    stage_rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)
    # per stage t: (rows of c_t, rows of g, sign); c_t row r ↔ sign · g[row]
    terminal_rows: np.ndarray | None = None  # rows of g holding c_N (same order)
    y_index: list[np.ndarray] = field(default_factory=list)  # positions of stage t's y (x_{t+1}, or w_t lifted)
    #: the rows of g that are affine in w (x_0 − x̄_0, lifted gap rows): g[row] = Σ coef · w[col] + const[row]
    linear_entries: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (rows, cols, coefs)
    linear_const: np.ndarray | None = None  # (ng,), zero off the affine rows
    x0_rows: np.ndarray | None = None  # the rows x_0 − x̄_0 of g (in x's order)
    lifted: bool = False
    lbg: np.ndarray | None = None  # bounds of g: 0 on equality rows, the OCP's box on its inequality rows
    ubg: np.ndarray | None = None

    def pack(self, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
        w = np.zeros(self.w.numel())
        for t in range(self.N + 1):
            w[self.x_index[t]] = xs[t]
        for t in range(self.N):
            w[self.u_index[t]] = us[t]
        if self.lifted:  # w_t = x_{t+1}
            for t in range(self.N):
                w[self.u_index[t][-1] + 1:self.x_index[t + 1][0]] = xs[t + 1]
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = np.asarray(w, float).ravel()
        xs = np.array([w[i] for i in self.x_index])
        us = np.array([w[i] for i in self.u_index])
        return xs, us


def build_nlp(ocp, lift: bool = False, graph: str = "mx") -> NLP:
    """The NLP of ``ocp`` with variables ordered ``x_0, u_0, x_1, u_1, …, x_N``
    (``lift``: ``x_0, (u_0, w_0), x_1, …`` with ``x_{k+1} = w_k``).

    ``graph``: ``mx`` calls the OCP's stage functions once per stage (CasADi derives
    each stage function once: fast to build, fast Hessians); ``sx`` inlines every stage
    into one scalar graph (slow to build beyond a few stages).
    """
    if graph not in ("mx", "sx"):
        raise ValueError(f"graph must be 'mx' or 'sx', got {graph!r}")
    sp = ocp.space
    if sp.nx != sp.ndx:
        raise UnsupportedProblem(f"the NLP solvers need a vector-space state (nx = ndx); problem {ocp.name!r} "
                                  f"has nx={sp.nx}, ndx={sp.ndx} (free-flyer or continuous joints)")
    N, nx, nu, nd = ocp.N, sp.nx, ocp.nu, ocp.n_dynamics
    Sym = ca.MX if graph == "mx" else ca.SX
    X = [Sym.sym(f"x{t}", nx) for t in range(N + 1)]
    U = [Sym.sym(f"u{t}", nu) for t in range(N)]
    Wl = [Sym.sym(f"w{t}", nx) for t in range(N)] if lift else []
    xs_, us_, ys_ = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("y", nx)
    parts, x_index, u_index, w_index, off = [], [], [], [], 0
    for t in range(N + 1):
        parts.append(X[t])
        x_index.append(np.arange(off, off + nx))
        off += nx
        if t < N:
            parts.append(U[t])
            u_index.append(np.arange(off, off + nu))
            off += nu
            if lift:
                parts.append(Wl[t])
                w_index.append(np.arange(off, off + nx))
                off += nx
    y_index = w_index if lift else x_index[1:]
    lin_rows, lin_cols, lin_coefs, lin_const = [], [], [], {}
    w = ca.vertcat(*parts)
    f = 0
    g, stage_rows, n = [], [], 0
    first_box = ocp.nc - ocp.n_inequality
    box_bounds = {}  # row of g -> (lower, upper) for the OCP's box rows
    for t in range(N):
        p = ca.DM(ocp.stage_params[t])
        f = f + ocp.stage_cost(X[t], U[t], p)
        y = Wl[t] if lift else X[t + 1]
        c = ocp.stage_constraint(X[t], U[t], y, p)
        # path rows of terms inactive at this stage are symbolically zero once p is numeric
        c_probe = c if graph == "sx" else ocp.stage_constraint(xs_, us_, ys_, p)
        active = [i for i in range(nd, c.shape[0]) if not c_probe[i].is_zero()]
        c_rows, g_rows, signs = [], [], []
        if lift:
            g.append(X[t + 1] - Wl[t])  # gap-closing x_{k+1} − w_k (no OCP row)
            rows = list(range(n, n + nx))
            lin_rows += rows * 2; lin_cols += list(x_index[t + 1]) + list(w_index[t]); lin_coefs += [1.0] * nx + [-1.0] * nx
            n += nx
            dyn = c[:nd]
            g.append(dyn)
            c_rows += list(range(nd)); g_rows += list(range(n, n + nd)); signs += [1.0] * nd
            n += nd
        else:
            g.append(-c[:nd])  # x_{k+1} − φ(x_k, u_k)
            c_rows += list(range(nd)); g_rows += list(range(n, n + nd)); signs += [-1.0] * nd
            n += nd
        if t == 0:
            g.append(X[0] - ca.DM(ocp.x0))
            lin_rows += list(range(n, n + nx)); lin_cols += list(x_index[0]); lin_coefs += [1.0] * nx
            lin_const.update(zip(range(n, n + nx), -np.asarray(ocp.x0, float)))
            n += nx
        if active:
            g.append(c[active])
            for j, i in enumerate(active):
                if i >= first_box:
                    box_bounds[n + j] = (ocp.stage_lower[t, i - first_box], ocp.stage_upper[t, i - first_box])
            c_rows += active; g_rows += list(range(n, n + len(active))); signs += [1.0] * len(active)
            n += len(active)
        stage_rows.append((np.array(c_rows, int), np.array(g_rows, int), np.array(signs)))
    pT = ca.DM(ocp.terminal_params)
    f = f + ocp.terminal_cost(X[N], pT)
    cT = ocp.terminal_constraint(X[N], pT)
    g.append(cT)
    terminal_rows = np.arange(n, n + cT.shape[0])
    g = ca.vertcat(*g)
    lbg, ubg = np.zeros(g.numel()), np.zeros(g.numel())
    for row, (lo, up) in box_bounds.items():
        lbg[row], ubg[row] = lo, up
    const = np.zeros(g.numel())
    const[list(lin_const)] = list(lin_const.values())
    return NLP(w=w, f=f, g=g, N=N, nx=nx, nu=nu, x_index=x_index, u_index=u_index,
               stage_rows=stage_rows, terminal_rows=terminal_rows, y_index=y_index,
               linear_entries=(np.array(lin_rows, int), np.array(lin_cols, int), np.array(lin_coefs)),
               linear_const=const, x0_rows=np.array(sorted(lin_const), int), lifted=lift, lbg=lbg, ubg=ubg)


#: how each plug-in may get its derivatives: ``casadi`` (nlpsol differentiates the graph, evaluated on
#: CasADi's virtual machine), ``stage`` (IPOPT's callbacks assembled from the OCP's one-stage functions,
#: `solvers.nlp_derivatives`) or ``library`` (every NLP function from those, compiled into one library
#: nlpsol loads: FATROP's interface takes no callbacks)
DERIVATIVES = {"ipopt": ("casadi", "stage", "library"), "fatrop": ("casadi", "library")}

#: casadi return_status values that mean "stopped at the iteration limit"
_MAX_ITER_STATUSES = {"Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded", "max_iter"}


class NLPRun:
    """One ``casadi.nlpsol(plugin)`` solve of ``ocp`` from the guess ``(xs0, us0)``: `__init__` builds the
    NLP and the solver object (untimed), `run` solves, `result` maps the solution back to the OCP layout.

    The trace comes from ``stats()["iterations"]`` after the solve (IPOPT: objective,
    ``inf_pr``, ``inf_du``, barrier μ, step lengths, regularization per iteration), so
    ``callback`` is replayed on it afterwards; FATROP records none and gets one final entry.
    """

    def __init__(self, ocp, xs0, us0, plugin: str = "ipopt", *, lift: bool = False, graph: str = "mx",
                 derivatives: str = "casadi", max_iter: int = 500, tol: float = 1e-8,
                 solver_options: dict | None = None, casadi_options: dict | None = None, callback=None,
                 name: str | None = None, cache_dir: str | None = None):
        if derivatives not in DERIVATIVES.get(plugin, ("casadi",)):
            raise ValueError(f"solver.derivatives must be one of {list(DERIVATIVES.get(plugin, ('casadi',)))} "
                             f"for {plugin}, got {derivatives!r}")
        nlp = build_nlp(ocp, lift=lift, graph=graph)
        opts = {"print_time": False}
        oracle, self.p = {"x": nlp.w, "f": nlp.f, "g": nlp.g}, np.zeros(0)
        if derivatives == "stage":  # IPOPT's gradient, Jacobian and Hessian from the OCP's stage functions
            opts.update(NLPFunctions(ocp, nlp).ipopt_options())
        elif derivatives == "library":  # every NLP function compiled into one library nlpsol loads
            fns = NLPFunctions(ocp, nlp, parametric=True)
            oracle, self.p = str(fns.library(plugin, cache_dir)), fns.parameters()
            opts["calc_lam_p"] = False  # the library has no parameter derivatives (solvers/nlp_derivatives.py)
        if plugin == "ipopt":
            inner = {"max_iter": int(max_iter), "tol": float(tol), "print_level": 0, "sb": "yes"}
            inner.update(solver_options or {})
            opts["ipopt"] = inner
        elif plugin == "fatrop":
            inner = {"max_iter": int(max_iter), "tol": float(tol), "print_level": 0}
            inner.update(solver_options or {})
            opts.update({"structure_detection": "auto", "equality": [bool(e) for e in nlp.lbg == nlp.ubg],
                         "fatrop": inner})
        else:
            raise ValueError(f"NLP plug-in must be 'ipopt' or 'fatrop', got {plugin!r}")
        opts.update(casadi_options or {})
        self.solver = ca.nlpsol(name or plugin, plugin, oracle, opts)
        self.nlp, self.ocp, self.plugin, self.name, self.callback = nlp, ocp, plugin, name or plugin, callback
        self.max_iter = int(max_iter)
        self.xs0, self.us0 = np.asarray(xs0, float), np.asarray(us0, float)
        self.w0 = nlp.pack(self.xs0, self.us0)
        self.sol, self.error = None, None

    def run(self) -> None:
        try:
            self.sol = self.solver(x0=self.w0, p=self.p, lbg=self.nlp.lbg, ubg=self.nlp.ubg)
        except RuntimeError as exc:  # a solver failure is a record, not a crash
            self.error = exc

    def result(self) -> Result:
        if self.error is not None:
            return Result(status="error", xs=self.xs0, us=self.us0, iterations=0,
                          message=f"{type(self.error).__name__}: {self.error}", solver=self.name)
        nlp, ocp, sol = self.nlp, self.ocp, self.sol
        stats = self.solver.stats()
        xs, us = nlp.unpack(np.asarray(sol["x"]))
        lam_g = np.asarray(sol["lam_g"]).ravel()
        lams = np.zeros((ocp.N, ocp.nc))
        for t, (c_rows, g_rows, signs) in enumerate(nlp.stage_rows):
            lams[t, c_rows] = signs * lam_g[g_rows]
        lamT = lam_g[nlp.terminal_rows].copy()
        trace = _trace(stats)
        if not trace:  # FATROP keeps no per-iteration record: one entry for the final point
            trace = [dict(iter=int(stats.get("iter_count", 0)), cost=float(sol["f"]),
                          primal_residual=_violation(np.asarray(sol["g"]).ravel(), nlp.lbg, nlp.ubg),
                          dual_residual=math.nan, mu=math.nan, alpha=math.nan, rho=math.nan)]
        if self.callback is not None:
            for entry in trace:
                self.callback(entry)
        status_text = f"{self.plugin}: {stats.get('return_status', '')}"
        iterations = int(stats.get("iter_count", len(trace)))
        if stats.get("success", False):
            status = "converged"
        elif str(stats.get("return_status", "")) in _MAX_ITER_STATUSES or iterations >= self.max_iter:
            status = "max_iter"
        else:
            status = "diverged"
        return Result(status=status, xs=xs, us=us, iterations=iterations, trace=trace, lams=lams, lamT=lamT,
                      message=status_text, solver=self.name)


def solve_nlp(ocp, xs0, us0, plugin: str = "ipopt", **kwargs) -> Result:
    """`NLPRun` in one call (build, solve, result), untimed (the plug-ins are timed by the harness)."""
    job = NLPRun(ocp, xs0, us0, plugin, **kwargs)
    job.run()
    return job.result()


def _violation(g: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> float:
    """``max(g − ubg, lbg − g, 0)``: ``|g|∞`` on the equality rows."""
    return float(np.max(np.maximum(g - ubg, lbg - g), initial=0.0))


def _trace(stats: dict) -> list[dict]:
    """Per-iteration entries from ``stats()["iterations"]`` (IPOPT; empty where absent)."""
    it = stats.get("iterations") or {}
    if not it or "inf_pr" not in it:
        return []
    n = len(it["inf_pr"])
    col = lambda key: list(it.get(key, [math.nan] * n))  # noqa: E731
    obj, pr, du, mu = col("obj"), col("inf_pr"), col("inf_du"), col("mu")
    apr, adu, reg = col("alpha_pr"), col("alpha_du"), col("regularization_size")
    return [dict(iter=k, cost=float(obj[k]), primal_residual=float(pr[k]), dual_residual=float(du[k]),
                 mu=float(mu[k]), alpha=float(apr[k]), alpha_dual=float(adu[k]), rho=float(reg[k]))
            for k in range(n)]


@dataclass
class NLPOptions(SolverOptions):
    """`configs/solver/ipopt.yaml`, `configs/solver/fatrop.yaml`."""

    solver_name = "nlp"

    max_iter: int = 500
    tol: float = 1e-8
    graph: str = "mx"  #: mx (one call per stage) | sx (inlined scalar graph)
    derivatives: str = "casadi"  #: casadi (nlpsol differentiates the graph) | stage (IPOPT: the OCP's stage functions)
    compile: bool = False  #: C code generation of the OCP's stage functions (cached on disk, as IDDP's)
    cache_dir: str | None = None  #: where compiled functions are cached (None: IDDP_BENCH_CACHE or ~/.cache/iddp-bench/casadi)
    options: dict = field(default_factory=dict)  #: the plug-in's own options (IPOPT's, FATROP's)

    def validate(self) -> None:
        if self.graph not in ("mx", "sx"):
            raise ValueError(f"solver.graph must be 'mx' or 'sx', got {self.graph!r}")
        check.choice("solver.derivatives", self.derivatives, sorted({d for ds in DERIVATIVES.values() for d in ds}))
        check.boolean("solver.compile", self.compile)
        check.optional_path("solver.cache_dir", self.cache_dir)
        check.integer("solver.max_iter", self.max_iter, ge=0)
        check.real("solver.tol", self.tol, gt=0)
        check.mapping("solver.options", self.options)
        self.options = dict(self.options or {})


class _NLPSolver(Solver):
    """Shared plug-in body: implicit transcription with hard constraints, any integrator."""

    plugin: str = ""
    #: FATROP needs x_{k+1} − φ(x_k, u_k) rows: lift implicit schemes
    lift_implicit: bool = False
    Options = NLPOptions

    def transcribe_options(self) -> dict:
        return dict(compile=self.opt.compile, cache_dir=self.opt.cache_dir)

    def prepare(self, problem: Problem, callback=None) -> None:
        o, ocp = self.opt, problem.ocp
        self._job = NLPRun(ocp, problem.xs0, problem.us0, self.plugin, lift=self.lift_implicit and ocp.explicit_step is None,
                           graph=o.graph, derivatives=o.derivatives, max_iter=o.max_iter, tol=o.tol,
                           solver_options=o.options, callback=callback, name=self.name, cache_dir=o.cache_dir)

    def run(self) -> None:
        self._job.run()

    def result(self) -> Result:
        return self._job.result()


@dataclass
class IpoptOptions(NLPOptions):
    """`configs/solver/ipopt.yaml`: IPOPT's derivatives from the OCP's compiled stage functions by default."""

    derivatives: str = "stage"
    compile: bool = True


class Ipopt(_NLPSolver):
    name = "ipopt"
    plugin = "ipopt"
    Options = IpoptOptions


@dataclass
class FatropOptions(NLPOptions):
    """`configs/solver/fatrop.yaml`: FATROP's functions from a library compiled from the OCP's stage functions."""

    derivatives: str = "library"
    compile: bool = True


class Fatrop(_NLPSolver):
    name = "fatrop"
    plugin = "fatrop"
    lift_implicit = True
    Options = FatropOptions
