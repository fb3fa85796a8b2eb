"""The NLP's functions and derivatives assembled from the OCP's one-stage functions.

Left to itself, ``casadi.nlpsol`` differentiates the NLP's MX graph (`solvers.nlp.build_nlp`) and
evaluates ``nlp_grad_f``, ``nlp_jac_g`` and ``nlp_hess_l`` on CasADi's virtual machine: measured at
N = 100 (UR5), ``nlp_hess_l`` and ``nlp_jac_g`` are 90 % of an IPOPT solve. The OCP already has one
function per stage that returns exactly the blocks these are made of — ``ℓ_z``, ``C_z`` and the
Hessian of ``ℓ + λᵀc`` over ``z = (x_t, u_t, y_t)`` (`problems.ocp.BatchedDerivatives`, compiled to C
with the OCP, the same functions IDDP's eq. (9) uses) — and one for the values ``[ℓ; c]``. This module
builds the NLP's functions as MX functions of one mapped call of those stage functions plus constant
sparse matrices that scatter the stage blocks into the NLP's layouts (the NLP's row signs, inactive
rows dropped, overlapping blocks at ``x_{t+1}`` summed). The sparsity is the structural one of the
stage functions, placed stage by stage.

Two uses: IPOPT takes ``grad_f``, ``jac_g`` and ``hess_lag`` as options (`NLPFunctions.ipopt_options`);
FATROP's interface takes no callbacks, so for it every function (``nlp``, ``nlp_f``, ``nlp_g``,
``nlp_grad_f``, ``nlp_jac_g``, ``nlp_hess_l``, ``nlp_grad``) goes into one compiled library that
``casadi.nlpsol`` loads (`NLPFunctions.library`). The library is built with the stage parameters, the
terminal parameters and ``x̄_0`` as the NLP's parameter ``p`` (``parametric=True``), so one library
serves every instance (seed) of a task structure, horizon and integrator.

The objective factor ``σ`` of the Lagrangian ``σ f + λ_gᵀ g`` (0 in IPOPT's restoration phase) is
applied through a second call with ``λ = 0``: ``H = H(λ) + (σ − 1) H(0)``, the stage function's
Hessian being ``ℓ'' + Σ λ_i c_i''``.
"""
from __future__ import annotations

import hashlib
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

#: per process: the parametric functions of every NLP structure built so far, by `NLPFunctions.identity`
_CORES: dict[str, dict] = {}

#: the functions ``casadi.nlpsol`` looks up in a library it is given (their names are its API)
LIBRARY_FUNCTIONS = ("nlp", "nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")


def _pattern(sp: ca.Sparsity) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = sp.get_triplet()
    return np.asarray(rows, int), np.asarray(cols, int)


def _scatter(nrow: int, ncol: int, rows, cols, sources, coefs, n_sources: int):
    """The CCS sparsity of the entries ``(rows, cols)`` (duplicates summed) and the constant matrix
    mapping the source vector onto its nonzeros: ``nz = A @ source``."""
    rows, cols = np.asarray(rows, int), np.asarray(cols, int)
    keys, where = np.unique(cols * nrow + rows, return_inverse=True)  # column-major order = CCS order
    colind = np.searchsorted(keys // nrow, np.arange(ncol + 1))
    sp = ca.Sparsity(nrow, ncol, colind.tolist(), (keys % nrow).tolist())
    A = ca.DM.triplet(where.tolist(), np.asarray(sources, int).tolist(), np.asarray(coefs, float).tolist(),
                      len(keys), n_sources)
    return sp, A


class NLPFunctions:
    """The functions of ``nlp = build_nlp(ocp)`` from the OCP's stage functions (module docstring).

    ``parametric``: the stage parameters, terminal parameters and ``x̄_0`` are the input ``p``
    (`parameters` gives its value for this OCP) instead of constants."""

    def __init__(self, ocp, nlp, parametric: bool = False):
        if ocp.space.nx != ocp.space.ndx:
            raise ValueError("the NLP's stage functions need a vector-space state (nx = ndx)")
        self.ocp, self.nlp, self.parametric = ocp, nlp, parametric

    @property
    def grad_f(self) -> ca.Function:
        return self._built["grad_f"]

    @property
    def jac_g(self) -> ca.Function:
        return self._built["jac_g"]

    @property
    def hess_lag(self) -> ca.Function:
        return self._built["hess_lag"]

    @cached_property
    def _built(self) -> dict[str, ca.Function]:
        """Every function, built on first use (a cached library needs none of them). Without
        ``parametric`` each is a call of the parametric function at this OCP's parameters, whose
        build this process shares across the instances (seeds) of a structure (`_CORES`)."""
        if self.parametric:
            return self._assemble()
        core = NLPFunctions(self.ocp, self.nlp, parametric=True)
        key = core.identity("")
        if key not in _CORES:
            _CORES[key] = core._built
        p_value = ca.DM(core.parameters())
        out = {}
        for name, fn in _CORES[key].items():
            ins = [ca.MX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
            ins[1] = ca.MX.sym("p", 0)
            outs = fn.call([ins[0], p_value, *ins[2:]])
            if name == "nlp_grad":  # ∇_p of a constant-parameter NLP is empty
                outs = [*outs[:3], ca.DM.zeros(0, 1)]
            out[name] = ca.Function(fn.name(), ins, outs, fn.name_in(), fn.name_out())
        return out

    def _assemble(self) -> dict[str, ca.Function]:
        ocp, nlp, parametric = self.ocp, self.nlp, self.parametric
        sp, N = ocp.space, ocp.N
        nx, nu, nc, nT = sp.nx, ocp.nu, ocp.nc, ocp.nT
        nz = 2 * nx + nu
        bd = ocp.batched_derivatives
        stage_der, term_der = bd.one_stage(True)
        Jc_sp, H_sp, JT_sp, HT_sp = bd.patterns[True]
        stage_val, term_val = ocp.batched_values.stage_fn, ocp.batched_values.term_fn
        ng, nw = int(nlp.g.numel()), int(nlp.w.numel())
        n_p, n_pT = ocp.stage_params.shape[1], len(ocp.terminal_params)
        w = ca.MX.sym("x", nw)
        if parametric:
            p = ca.MX.sym("p", n_p * N + n_pT + nx)
            P, pT, xbar0 = ca.reshape(p[:n_p * N], n_p, N), p[n_p * N:n_p * N + n_pT], p[n_p * N + n_pT:]
        else:
            p = ca.MX.sym("p", 0)
            P, pT, xbar0 = ca.DM(ocp.stage_params.T), ca.DM(ocp.terminal_params), ca.DM(ocp.x0)
        XS = ca.reshape(w[np.concatenate(nlp.x_index).tolist()], nx, N + 1)
        U = ca.reshape(w[np.concatenate(nlp.u_index).tolist()], nu, N)
        Y = ca.reshape(w[np.concatenate(nlp.y_index).tolist()], nx, N)
        der_map, val_map = stage_der.map(N), stage_val.map(N)

        def derivatives(LAM, lamT):
            return der_map(XS[:, :N], U, Y, P, LAM), term_der(XS[:, N], pT, lamT)

        # terminal blob [h, h_x, c_N, vec(C_Nᵀ), vec(h_xx)]
        o_hx, o_cN, o_CN = 1, 1 + nx, 1 + nx + nT
        o_HT = o_CN + nT * nx

        # -- λ_c of the OCP from the NLP's λ_g: λ_c[t, c_row] = sign · λ_g[g_row] (inactive rows: 0)
        lr, lc, lv = [], [], []
        for t, (c_rows, g_rows, signs) in enumerate(nlp.stage_rows):
            lr += list(c_rows + nc * t); lc += list(g_rows); lv += list(signs)
        lam_g, sigma = ca.MX.sym("lam_g", ng), ca.MX.sym("lam_f")
        LAM = ca.reshape(ca.mtimes(ca.DM.triplet(lr, lc, lv, nc * N, ng), lam_g), nc, N)
        lamT = lam_g[nlp.terminal_rows.tolist()]

        # -- f and g from the values [ℓ; c] (stage rows signed, c_N, the affine rows from w and x̄_0)
        gr, gs, gv = [], [], []
        for t, (c_rows, rows_g, signs) in enumerate(nlp.stage_rows):
            gr += rows_g.tolist(); gs += (c_rows + nc * t).tolist(); gv += signs.tolist()
        gr += nlp.terminal_rows.tolist(); gs += list(range(nc * N, nc * N + nT)); gv += [1.0] * nT
        S_g = ca.DM.triplet(gr, gs, gv, ng, nc * N + nT)
        lin_r, lin_c, lin_v = nlp.linear_entries
        L = ca.DM.triplet(lin_r.tolist(), lin_c.tolist(), lin_v.tolist(), ng, nw)
        S_x0 = ca.DM.triplet(nlp.x0_rows.tolist(), list(range(nx)), [-1.0] * nx, ng, nx)

        def constraints(c_all, cN):
            return ca.densify(ca.mtimes(S_g, ca.vertcat(ca.vec(c_all), cN)) + ca.mtimes(L, w) + ca.mtimes(S_x0, xbar0))

        V, VT = val_map(XS[:, :N], U, Y, P), term_val(XS[:, N], pT)
        f_val, g_val = ca.sum2(V[0, :]) + VT[0], constraints(V[1:, :], VT[1:])

        # -- the λ = 0 derivative call: ℓ_x, ℓ_u, C_z, c and ℓ''
        outs, outT = derivatives(ca.DM.zeros(nc, N), ca.DM.zeros(nT))
        l, lx, lu, c, Cx, Cu, Cy, H = outs
        at = np.concatenate([*nlp.x_index[:N], *nlp.u_index, nlp.x_index[N]])
        grad_sp, A_f = _scatter(nw, 1, at, np.zeros(len(at), int), np.arange(len(at)), np.ones(len(at)), len(at))
        grad = ca.densify(ca.MX(grad_sp, ca.mtimes(A_f, ca.vertcat(ca.vec(lx), ca.vec(lu), outT[o_hx:o_hx + nx]))))
        f_der = ca.sum2(l) + outT[0]

        # -- jac_g: the stage rows' C_x, C_u, C_y (signed), C_N, the affine rows' constant entries
        jr, jc_, js, jv = [], [], [], []
        o_Cu, o_Cy = nx * nc * N, (nx + nu) * nc * N
        o_CNs, o_one = (2 * nx + nu) * nc * N, (2 * nx + nu) * nc * N + nT * nx
        pr, pc = _pattern(Jc_sp)
        for t, (c_rows, rows_g, signs) in enumerate(nlp.stage_rows):
            zi = np.concatenate([nlp.x_index[t], nlp.u_index[t], nlp.y_index[t]])
            g_of = dict(zip(c_rows.tolist(), zip(rows_g.tolist(), signs.tolist())))
            for r, j in zip(pr, pc):
                if r not in g_of:
                    continue
                row, s = g_of[r]
                if j < nx:
                    source = j + nx * r + nx * nc * t
                elif j < nx + nu:
                    source = o_Cu + (j - nx) + nu * r + nu * nc * t
                else:
                    source = o_Cy + (j - nx - nu) + nx * r + nx * nc * t
                jr.append(row); jc_.append(zi[j]); js.append(source); jv.append(s)
        tr, tc = _pattern(JT_sp)
        jr += nlp.terminal_rows[tr].tolist(); jc_ += nlp.x_index[N][tc].tolist()
        js += (o_CNs + tr * nx + tc).tolist(); jv += [1.0] * len(tr)
        jr += lin_r.tolist(); jc_ += lin_c.tolist(); js += [o_one] * len(lin_r); jv += lin_v.tolist()
        jac_sp, A_j = _scatter(ng, nw, jr, jc_, js, jv, o_one + 1)
        jac = ca.MX(jac_sp, ca.mtimes(A_j, ca.vertcat(ca.vec(Cx), ca.vec(Cu), ca.vec(Cy), outT[o_CN:o_HT], 1)))
        g_der = constraints(c, outT[o_cN:o_CN])

        # -- the Hessian of σ ℓ + λᵀc: stage blocks over z, h_xx at x_N; upper triangle (IPOPT) or whole (FATROP)
        qr, qc = _pattern(H_sp)
        ar, ac = _pattern(HT_sp)
        outs_l, outT_l = derivatives(LAM, lamT)
        h_src = lambda H_all, blob: ca.vertcat(ca.vec(H_all), blob[o_HT:])  # noqa: E731
        src = h_src(outs_l[7], outT_l) + (sigma - 1) * h_src(H, outT)

        def hessian(upper: bool) -> ca.MX:
            # z's positions in w increase (x_t, u_t, y_t): a block's upper triangle maps to w's
            kq, ka = (qr <= qc, ar <= ac) if upper else (qr == qr, ar == ar)
            br, bc, tr_, tc_ = qr[kq], qc[kq], ar[ka], ac[ka]
            hr, hc, hs = [], [], []
            for t in range(N):
                zi = np.concatenate([nlp.x_index[t], nlp.u_index[t], nlp.y_index[t]])
                hr += zi[br].tolist(); hc += zi[bc].tolist(); hs += (br + nz * bc + nz * nz * t).tolist()
            hr += nlp.x_index[N][tr_].tolist(); hc += nlp.x_index[N][tc_].tolist()
            hs += (nz * nz * N + tr_ + nx * tc_).tolist()
            sp_, A_h = _scatter(nw, nw, hr, hc, hs, np.ones(len(hs)), nz * nz * N + nx * nx)
            return ca.MX(sp_, ca.mtimes(A_h, src))

        grad_l = sigma * grad + ca.mtimes(jac.T, lam_g)  # ∇_x(σ f + λᵀg)
        X = ["x", "p"]
        XL = ["x", "p", "lam_f", "lam_g"]
        return {
            "nlp": ca.Function("nlp", [w, p], [f_val, g_val], X, ["f", "g"]),
            "nlp_f": ca.Function("nlp_f", [w, p], [f_val], X, ["f"]),
            "nlp_g": ca.Function("nlp_g", [w, p], [g_val], X, ["g"]),
            "jac_g": ca.Function("nlp_jac_g", [w, p], [g_der, jac], X, ["g", "jac_g_x"]),
            # the signatures nlpsol asks each plug-in for (its API): IPOPT (f, ∇f) and triu(∇²L); FATROP ∇f
            # and (∇L, ∇²L)
            "grad_f": ca.Function("nlp_grad_f", [w, p], [f_der, grad], X, ["f", "grad_f_x"]),
            "hess_lag": ca.Function("nlp_hess_l", [w, p, sigma, lam_g], [hessian(upper=True)], XL,
                                    ["triu_hess_gamma_x_x"]),
            "fatrop_grad_f": ca.Function("nlp_grad_f", [w, p], [grad], X, ["grad_f_x"]),
            "fatrop_hess_l": ca.Function("nlp_hess_l", [w, p, sigma, lam_g], [grad_l, hessian(upper=False)], XL,
                                         ["grad_gamma_x", "hess_gamma_x_x"]),
            # ∇_p is not assembled (the stage functions' parameter derivatives are not compiled): NaN, never a
            # wrong number; the solvers are run with calc_lam_p off, so nothing reads it
            "nlp_grad": ca.Function("nlp_grad", [w, p, sigma, lam_g],
                                    [f_der, g_der, grad_l, ca.DM.nan(p.numel(), 1)], XL,
                                    ["f", "g", "grad_gamma_x", "grad_gamma_p"]),
        }

    def parameters(self) -> np.ndarray:
        """The value of ``p`` for this OCP (empty unless ``parametric``)."""
        ocp = self.ocp
        if not self.parametric:
            return np.zeros(0)
        return np.concatenate([ocp.stage_params.ravel(), np.asarray(ocp.terminal_params, float).ravel(),
                               np.asarray(ocp.x0, float).ravel()])

    def ipopt_options(self) -> dict:
        """The ``casadi.nlpsol('ipopt')`` options that install the derivative callbacks."""
        return {"grad_f": self.grad_f, "jac_g": self.jac_g, "hess_lag": self.hess_lag}

    def functions(self, plugin: str) -> list[ca.Function]:
        """Every function ``casadi.nlpsol(plugin)`` looks up in a library (`LIBRARY_FUNCTIONS`, in that order)."""
        b = self._built
        grad_f, hess_l = (b["fatrop_grad_f"], b["fatrop_hess_l"]) if plugin == "fatrop" else (b["grad_f"], b["hess_lag"])
        fns = [b["nlp"], b["nlp_f"], b["nlp_g"], grad_f, b["jac_g"], hess_l, b["nlp_grad"]]
        if tuple(f.name() for f in fns) != LIBRARY_FUNCTIONS:  # nlpsol finds them by these names
            raise RuntimeError(f"NLP library functions {[f.name() for f in fns]} != {list(LIBRARY_FUNCTIONS)}")
        return fns

    def identity(self, plugin: str) -> str:
        """sha256 of everything the library's functions are made of, without building them: the OCP's
        structure key (its stage functions), the NLP's layout (index maps, row maps, signs), the options
        and this module's source (the code that assembles them)."""
        nlp, ocp = self.nlp, self.ocp
        h = hashlib.sha256()
        h.update(f"{plugin}|{self.parametric}|{ocp.structure_key}|{nlp.w.numel()}|{nlp.g.numel()}|{nlp.lifted}|"
                 f"{ocp.stage_params.shape}|{len(ocp.terminal_params)}".encode())
        arrays = [*nlp.x_index, *nlp.u_index, *nlp.y_index, nlp.terminal_rows, nlp.x0_rows, *nlp.linear_entries]
        arrays += [a for rows in nlp.stage_rows for a in rows]
        if not self.parametric:  # the parameters are constants of the functions
            arrays += [ocp.stage_params, np.asarray(ocp.terminal_params, float), np.asarray(ocp.x0, float)]
        for a in arrays:
            a = np.ascontiguousarray(a)
            h.update(f"{a.dtype}{a.shape}".encode() + a.tobytes())
        h.update(Path(__file__).read_bytes())
        return h.hexdigest()

    def library(self, plugin: str, cache_dir: str | None = None) -> Path:
        """The functions compiled into one library (cached by `identity`, built only when it is missing;
        calls into the OCP's compiled stage functions)."""
        from problems.codegen import compiled_library

        ocp = self.ocp
        if not ocp.compile:
            raise ValueError("an NLP library calls the OCP's compiled stage functions: set solver.compile=true")
        ocp.batched_derivatives.one_stage(True)  # compiled (or loaded) and recorded in ocp.libraries
        ocp.batched_values  # noqa: B018 — likewise
        links = {k: ocp.libraries[k] for k in ("stage_der_exact", "term_der_exact", "stage_val", "term_val")}
        return compiled_library(f"nlp_{plugin}", lambda: self.functions(plugin), self.identity(plugin), links, cache_dir)
