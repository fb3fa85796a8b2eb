"""IPOPT's derivative callbacks assembled from the OCP's one-stage derivative functions.

Left to itself, ``casadi.nlpsol`` differentiates the NLP's MX graph (`solvers.nlp.build_nlp`) and
evaluates ``nlp_grad_f``, ``nlp_jac_g`` and ``nlp_hess_l`` on CasADi's virtual machine: measured at
N = 100 (UR5), ``nlp_hess_l`` and ``nlp_jac_g`` are 90 % of an IPOPT solve. The OCP already has one
function per stage that returns exactly the blocks these callbacks are made of — ``ℓ_z``, ``C_z`` and the
Hessian of ``ℓ + λᵀc`` over ``z = (x_t, u_t, y_t)`` (`problems.ocp.BatchedDerivatives`, compiled to C
with the OCP, the same functions IDDP's eq. (9) uses). This module builds the three callbacks as MX
functions of one mapped call of that stage function plus constant sparse matrices that scatter the
stage blocks into IPOPT's layouts (the NLP's row signs, inactive rows dropped, overlapping blocks at
``x_{t+1}`` summed). The sparsity is the structural one of the stage functions, placed stage by stage.

The objective factor ``σ`` of IPOPT's Lagrangian ``σ f + λ_gᵀ g`` (0 in its restoration phase) is
applied through a second call with ``λ = 0``: ``H = H(λ) + (σ − 1) H(0)``, the stage function's
Hessian being ``ℓ'' + Σ λ_i c_i''``.
"""
from __future__ import annotations

import casadi as ca
import numpy as np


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


class StageDerivativeCallbacks:
    """``grad_f``, ``jac_g`` and ``hess_lag`` for ``casadi.nlpsol('ipopt')`` on ``nlp = build_nlp(ocp)``."""

    def __init__(self, ocp, nlp):
        sp, N = ocp.space, ocp.N
        if sp.nx != sp.ndx:
            raise ValueError("stage derivative callbacks need a vector-space state (nx = ndx)")
        nx, nu, nc, nT = sp.nx, ocp.nu, ocp.nc, ocp.nT
        nz = 2 * nx + nu
        bd = ocp.batched_derivatives
        stage, term = bd.one_stage(True)
        Jc_sp, H_sp, JT_sp, HT_sp = bd.patterns[True]
        w = ca.MX.sym("x", nlp.w.numel())
        p = ca.MX.sym("p", 0)
        ng, nw = int(nlp.g.numel()), int(nlp.w.numel())
        xi = np.concatenate(nlp.x_index)
        XS = ca.reshape(w[xi.tolist()], nx, N + 1)
        U = ca.reshape(w[np.concatenate(nlp.u_index).tolist()], nu, N)
        Y = ca.reshape(w[np.concatenate(nlp.y_index).tolist()], nx, N)
        P, pT = ca.DM(ocp.stage_params.T), ca.DM(ocp.terminal_params)
        mapped = stage.map(N)

        def evaluate(LAM, lamT):
            return mapped(XS[:, :N], U, Y, P, LAM), term(XS[:, N], pT, lamT)

        # terminal blob [h, h_x, c_N, vec(C_Nᵀ), vec(h_xx)]
        o_hx, o_cN, o_CN = 1, 1 + nx, 1 + nx + nT
        o_HT = o_CN + nT * nx

        # -- λ_c of the OCP from IPOPT's λ_g: λ_c[t, c_row] = sign · λ_g[g_row] (inactive rows: 0)
        lr, lc, lv = [], [], []
        for t, (c_rows, g_rows, signs) in enumerate(nlp.stage_rows):
            lr += list(c_rows + nc * t); lc += list(g_rows); lv += list(signs)
        S_lam = ca.DM.triplet(lr, lc, lv, nc * N, ng)
        lam_g = ca.MX.sym("lam_g", ng)
        LAM = ca.reshape(ca.mtimes(S_lam, lam_g), nc, N)
        lamT = lam_g[nlp.terminal_rows.tolist()]

        # -- grad_f: ℓ_x, ℓ_u per stage, h_x (the λ = 0 call also gives C_z, c and ℓ'' below)
        outs, outT = evaluate(ca.DM.zeros(nc, N), ca.DM.zeros(nT))
        l, lx, lu, c, Cx, Cu, Cy, H = outs
        src = ca.vertcat(ca.vec(lx), ca.vec(lu), outT[o_hx:o_hx + nx])
        at = np.concatenate([*nlp.x_index[:N], *nlp.u_index, nlp.x_index[N]])
        grad_sp, A_f = _scatter(nw, 1, at, np.zeros(len(at), int), np.arange(len(at)), np.ones(len(at)), len(at))
        grad = ca.densify(ca.MX(grad_sp, ca.mtimes(A_f, src)))
        self.grad_f = ca.Function("nlp_grad_f", [w, p], [ca.sum2(l) + outT[0], grad], ["x", "p"], ["f", "grad_f_x"])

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
        lin_r, lin_c, lin_v = nlp.linear_entries
        jr += lin_r.tolist(); jc_ += lin_c.tolist(); js += [o_one] * len(lin_r); jv += lin_v.tolist()
        jac_sp, A_j = _scatter(ng, nw, jr, jc_, js, jv, o_one + 1)
        src = ca.vertcat(ca.vec(Cx), ca.vec(Cu), ca.vec(Cy), outT[o_CN:o_HT], 1)
        # g: the stage rows (signed) and c_N from the same call, the affine rows from w
        gr, gs, gv = [], [], []
        for t, (c_rows, rows_g, signs) in enumerate(nlp.stage_rows):
            gr += rows_g.tolist(); gs += (c_rows + nc * t).tolist(); gv += signs.tolist()
        gr += nlp.terminal_rows.tolist(); gs += list(range(nc * N, nc * N + nT)); gv += [1.0] * nT
        S_g = ca.DM.triplet(gr, gs, gv, ng, nc * N + nT)
        L = ca.DM.triplet(lin_r.tolist(), lin_c.tolist(), lin_v.tolist(), ng, nw)
        g = ca.densify(ca.mtimes(S_g, ca.vertcat(ca.vec(c), outT[o_cN:o_CN])) + ca.mtimes(L, w)
                       + ca.DM(nlp.linear_const))
        self.jac_g = ca.Function("nlp_jac_g", [w, p], [g, ca.MX(jac_sp, ca.mtimes(A_j, src))],
                                 ["x", "p"], ["g", "jac_g_x"])

        # -- hess_lag: upper triangle of σ ℓ'' + Σ λ c'' (stage blocks over z, h_xx at x_N)
        hr, hc, hs = [], [], []
        qr, qc = _pattern(H_sp)
        keep = qr <= qc  # z's positions in w increase (x_t, u_t, y_t): the block's upper triangle maps to w's
        qr, qc = qr[keep], qc[keep]
        for t in range(N):
            zi = np.concatenate([nlp.x_index[t], nlp.u_index[t], nlp.y_index[t]])
            hr += zi[qr].tolist(); hc += zi[qc].tolist(); hs += (qr + nz * qc + nz * nz * t).tolist()
        ar, ac = _pattern(HT_sp)
        keep = ar <= ac
        ar, ac = ar[keep], ac[keep]
        hr += nlp.x_index[N][ar].tolist(); hc += nlp.x_index[N][ac].tolist()
        hs += (nz * nz * N + ar + nx * ac).tolist()
        hess_sp, A_h = _scatter(nw, nw, hr, hc, hs, np.ones(len(hs)), nz * nz * N + nx * nx)
        sigma = ca.MX.sym("lam_f")
        outs_l, outT_l = evaluate(LAM, lamT)
        h_src = lambda H_all, blob: ca.vertcat(ca.vec(H_all), blob[o_HT:])  # noqa: E731
        hess = ca.mtimes(A_h, h_src(outs_l[7], outT_l) + (sigma - 1) * h_src(H, outT))
        self.hess_lag = ca.Function("nlp_hess_l", [w, p, sigma, lam_g], [ca.MX(hess_sp, hess)],
                                    ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])

    def options(self) -> dict:
        """The ``casadi.nlpsol('ipopt')`` options that install the three callbacks."""
        return {"grad_f": self.grad_f, "jac_g": self.jac_g, "hess_lag": self.hess_lag}
