"""The default IDDP's solve loop in one compiled call: the filter SQP (``solver.line_search: filter``).

`solvers/iddp_loop.py` runs the paper's method (Armijo on the merit, eq. 23) inside one numba function;
this module is the same for the default `solver=iddp` of `solvers/iddp.py:solve`: the same backward pass
(eq. 17) and linear rollout (eq. 13), then IPOPT's filter line search with its second-order corrections and
reset heuristic (`solvers/filter_line_search.py`), the merit's Armijo test as fallback, and the feasibility
restoration phase (`solvers/feasibility_restoration.py`), under either proximal centre (BCL or every step)
and any ρ rule. It calls the OCP's compiled one-stage C functions and the numba kernels of
`solvers/iddp_kernels.py` on the same inputs and in the same order as the Python loop, and every decision
reads the same kernel-computed measures (θ, φ, ∇φᵀd, ½‖c‖², ‖λ‖∞), so the iterates are the Python
loop's bit for bit (tests/solvers/test_iddp_loop.py). The filter's and restoration's constants are read from their
Python classes, which stay the one place they are written.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from solvers import iddp_kernels as kernels
from solvers.feasibility_restoration import FeasibilityRestoration
from solvers.filter_line_search import FilterLineSearch
from solvers.iddp_loop import (C_FAILED, CONVERGED, MAX_ITER, NON_FINITE, RESTORATION_FAILED, RHO_EXCEEDED, _call,
                               _derivatives,
                               _full_step_ratio, _pymax, _pymin, _trial, rho_after_step)



def filter_constants(opt) -> np.ndarray:
    """The filter's and restoration's constants, in the order `solve_loop` unpacks them."""
    f, r = FilterLineSearch, FeasibilityRestoration
    return np.array([f.gamma_theta, f.gamma_phi, f.eta_phi, f.delta, f.s_theta, f.s_phi, f.theta_min_factor,
                     f.kappa_soc, opt.filter_theta_max_factor, r.kappa, r.armijo, r.zeta_decrease, r.zeta_increase,
                     r().zeta_init, r().zeta_min, r().zeta_max, opt.filter_restoration_multiplier_max])


def run(loop, xs, us, opt):
    """`iddp_loop.CompiledLoop.run` for ``line_search: filter``: the same inputs and outputs, this module's loop."""
    iterate, trace, restoration, reals, flags = loop.inputs(xs, us, opt)
    if loop.filter_buffers is None or loop.filter_buffers.entries.shape[0] < opt.max_iter + 2:
        loop.filter_buffers = FilterBuffers(loop.shape, loop.derivs[7].shape[1], opt.max_iter)
    b = loop.filter_buffers
    flags += [opt.filter_theta_norm == "l2", opt.soc_max, opt.filter_fallback, opt.filter_restoration,
              opt.filter_restoration_hessian == "exact", opt.filter_max_resets, opt.filter_reset_trigger]
    out = solve_loop(*loop.fns, loop.argp, loop.resp, loop.iw, loop.w, loop.problem, iterate, loop.derivs, loop.gains,
                     loop.step, loop.trial, b.soc_gains, b.soc_step, b.resto, b.tdx0, b.entries, reals,
                     filter_constants(opt), np.array(flags, np.int64), trace, restoration)
    return loop.outputs(out, iterate, trace, restoration)


class FilterBuffers:
    """What the filter loop needs beyond `iddp_loop.CompiledLoop`'s buffers: the second-order correction's
    gains, step and constraint values, restoration's Hessian and zero arrays, the filter's entries."""

    def __init__(self, shape, nz: int, max_iter: int):
        N, nx, ndx, nu, nc, nT = shape
        e, z = np.empty, np.zeros
        self.soc_gains = (e((N, nu)), e((N, nu, ndx)), e((N, ndx)), e((N, ndx, ndx)), e((N, nc)), e((N, nc, ndx)),
                          e(nT), e((nT, ndx)))
        self.soc_step = (e((N + 1, ndx)), e((N, nu)), e((N, nc)), e(nT), e((N, nc)), e(nT))
        # restoration: H₀, h_xx₀ (at λ = 0), the multiplier copy λ = c, zero gradients and multipliers
        self.resto = (e((N, nz, nz)), e((ndx, ndx)), e((N, nc)), e(nT), z((N, ndx)), z((N, nu)), z(ndx), z((N, nc)),
                      z(nT))
        self.tdx0 = e(ndx)
        self.entries = e((max_iter + 2, 2))


# ----------------------------------------------------------------------------------------------------------------
# the filter (solvers/filter_line_search.py). Its state: fi = [entries, resets, last rejection was the filter's,
# successive such iterations], fr = [θ_max, θ_min, set]; every comparison as the Python class writes it.

@njit(cache=True)
def _admissible(theta, phi, fr, entries, fi):
    """`FilterLineSearch.admissible`."""
    if not (math.isfinite(theta) and math.isfinite(phi) and theta <= fr[0]):
        return False
    for e in range(fi[0]):
        if theta >= entries[e, 0] and phi >= entries[e, 1]:
            return False
    return True


@njit(cache=True)
def _acceptable(theta, phi, theta0, phi0, slope_phi, alpha, fc, fr, entries, fi, max_resets, reset_trigger):
    """`FilterLineSearch.acceptable`, with the reset heuristic at an acceptance."""
    gamma_theta, gamma_phi, eta_phi, delta, s_theta, s_phi = fc[0], fc[1], fc[2], fc[3], fc[4], fc[5]
    if not (math.isfinite(theta) and math.isfinite(phi) and theta <= fr[0]):
        return False
    switching = slope_phi < 0.0 and alpha * (-slope_phi) ** s_phi > delta * theta0 ** s_theta
    f_type = theta0 <= fr[1] and switching
    if f_type:
        ok = phi <= phi0 + eta_phi * alpha * slope_phi + 1e-13 * _pymax(1.0, abs(phi0))
    else:
        ok = theta <= (1.0 - gamma_theta) * theta0 or phi <= phi0 - gamma_phi * theta0
    if not ok:
        fi[2] = 0
        return False
    if not _admissible(theta, phi, fr, entries, fi):
        fi[2] = 1
        return False
    if fi[1] < max_resets:
        if fi[2] != 0:
            fi[3] += 1
            if fi[3] >= reset_trigger:
                fi[0] = 0
                fi[3] = 0
                fi[1] += 1
        else:
            fi[3] = 0
    fi[2] = 0
    if not f_type:
        entries[fi[0], 0] = (1.0 - gamma_theta) * theta0
        entries[fi[0], 1] = phi0 - gamma_phi * theta0
        fi[0] += 1
    return True


@njit(cache=True)
def _trial_measures(f_sv, f_tv, f_int, f_diff, bufs, problem, alpha, xs, dxs, us, dus, trial, tdx0, l2):
    """The trial point at ``alpha``, its x̄₀ ⊖ x₀ and its (θ, φ); ``ok`` False when a C function failed."""
    argp, resp, iw, w = bufs
    P, pT, x0 = problem
    xt, ut, vals, tcosts, tc, tvals, tcT, adx = trial
    if not _trial(f_sv, f_tv, f_int, argp, resp, iw, w, P, pT, alpha, xs, dxs, us, dus,
                  xt, ut, vals, tcosts, tc, tvals, tcT, adx):
        return False, np.nan, np.nan
    argp[0], argp[1], resp[0] = xt[0].ctypes.data, x0.ctypes.data, tdx0.ctypes.data
    if not _call(f_diff, argp, resp, iw, w):
        return False, np.nan, np.nan
    return True, kernels.infeasibility(tc, tcT, tdx0, l2), kernels.total_cost(tcosts, tvals[0])


# ----------------------------------------------------------------------------------------------------------------

@njit(cache=True)
def solve_loop(f_sd, f_td, f_sv, f_tv, f_int, f_diff, argp, resp, iw, w, problem, iterate, derivs, gains, step, trial,
               soc_gains, soc_step, resto, tdx0, entries, reals, fc, flags, trace, restoration_rows):
    """`solvers/iddp.py:solve` with ``line_search: filter`` for the options `iddp_loop.unsupported` admits;
    arrays are updated in place. Returns ``(code, iterations, accepted, primal, dual, μ, ρ, cost, ω, η)``."""
    P, pT, x0 = problem
    bufs = (argp, resp, iw, w)
    xs, us, lams, lamT, lam_k, lamT_k, dx0, K_last = iterate
    costs, lx, lu, c, Cx, Cu, Cy, H, blob, hx, cT, CT, hxx = derivs
    k, K, a, A, xi, Xi, xiT, XiT = gains
    dxs, dus, dlams, dlamT = step
    xt, ut, vals, tcosts, tc, tvals, tcT, adx = trial
    k2, K2, a2, A2, xi2, Xi2, xiT2, XiT2 = soc_gains
    sdxs, sdus, sdlams, sdlamT, c_soc, cT_soc = soc_step
    H0, hxx0, cm, cTm, zlx, zlu, zhx, zl, zT = resto
    (tol_p, tol_d, mu0, mu_factor, mu_max, eta0, omega0, bcl_alpha, bcl_beta, rho, rho_min, rho_max, rho_inc,
     rho_dec, ratio_low, ratio_high, c1, ls_beta, alpha_min, alpha_low, alpha_high) = (
        reals[0], reals[1], reals[2], reals[3], reals[4], reals[5], reals[6], reals[7], reals[8], reals[9],
        reals[10], reals[11], reals[12], reals[13], reals[14], reals[15], reals[16], reals[17], reals[18],
        reals[19], reals[20])
    rho_init = rho
    theta_min_factor, kappa_soc, theta_max_factor = fc[6], fc[7], fc[8]
    kappa_R, armijo_R, zeta_dec, zeta_inc, zeta_init, zeta_min, zeta_max, mult_max = (
        fc[9], fc[10], fc[11], fc[12], fc[13], fc[14], fc[15], fc[16])
    max_iter, pd, rho_rule, every_step = flags[0], flags[1] != 0, flags[2], flags[3] != 0
    l2, soc_max, fallback, resto_on = flags[4] != 0, flags[5], flags[6] != 0, flags[7] != 0
    exact_resto, max_resets, reset_trigger = flags[8] != 0, flags[9], flags[10]
    N = us.shape[0]
    fi = np.zeros(4, np.int64)
    fr = np.array([np.nan, np.nan, 0.0])
    argp[0], argp[1], resp[0] = xs[0].ctypes.data, x0.ctypes.data, dx0.ctypes.data
    if not _call(f_diff, argp, resp, iw, w):
        return C_FAILED, 0, False, np.nan, np.nan, mu0, rho, np.nan, np.nan, np.nan
    mu = mu0
    eta = _pymax(eta0 / mu0 ** bcl_alpha, tol_p)
    omega = _pymax(omega0 / mu0, tol_d)
    resto_active, theta_R, zeta = False, np.nan, zeta_init
    code, n_iter, accepted = MAX_ITER, 0, False
    primal, dual, cost, prox = np.nan, np.nan, np.nan, np.nan
    for it in range(max_iter + 1):
        if not _derivatives(f_sd, f_td, argp, resp, iw, w, P, pT, xs, us, lams, lamT,
                            costs, lx, lu, c, Cx, Cu, Cy, H, blob):
            code = C_FAILED
            break
        h = blob[0]
        cost = kernels.total_cost(costs, h)
        primal = kernels.primal_inf(c, cT, dx0)
        dual = kernels.lagrangian_gradient_inf(lx, lu, Cx, Cu, Cy, hx, CT, lams, lamT)
        if not (math.isfinite(primal) and math.isfinite(dual)):
            code = NON_FINITE
            break
        if primal <= tol_p and dual <= tol_d:
            code = CONVERGED
            break
        if every_step:  # the proximal centre follows the iterate: no inner problem, μ fixed
            lam_k[:, :] = lams
            lamT_k[:] = lamT
            prox = 0.0
        else:  # BCL outer update, eq. (19) (solvers/bcl.py:bcl_update)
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
        if it == max_iter:
            break
        v0 = kernels.merit_value(costs, h, c, cT, lam_k, lamT_k, mu, pd, lams, lamT, lams, lamT, 0.0)
        alpha, ratio, soc_used = -1.0, 1.0, False
        restorable = False
        theta_k = np.nan
        if resto_on:
            theta_k = kernels.infeasibility(c, cT, dx0, l2)
            restorable = not resto_active and (fr[2] == 0.0 or theta_k > fr[1])
            if restorable and mult_max > 0 and kernels.largest_multiplier(lams, lamT) > mult_max:
                entries[fi[0], 0], entries[fi[0], 1] = theta_k, cost
                fi[0] += 1
                resto_active, theta_R, zeta = True, theta_k, zeta_init
        while rho <= rho_max and not resto_active:
            if not kernels.backward_pass_kernel(H, lx, lu, c, Cx, Cu, Cy, hx, hxx, cT, CT, lams, lam_k, lamT, lamT_k,
                                                mu, rho, k, K, a, A, xi, Xi, xiT, XiT):
                rho *= rho_inc
                continue
            kernels.linear_rollout_kernel(k, K, a, A, xi, Xi, xiT, XiT, dx0, dxs, dus, dlams, dlamT)
            slope = kernels.merit_slope_kernel(lx, lu, Cx, Cu, Cy, hx, CT, c, cT, lam_k, lamT_k, mu, dxs, dus, pd,
                                               lams, lamT, dlams, dlamT)
            ratio = 1.0
            # ---- FilterLineSearch.search
            theta0, phi0 = kernels.infeasibility(c, cT, dx0, l2), cost
            if fr[2] == 0.0:
                fr[0] = theta_max_factor * _pymax(1.0, theta0)
                fr[1] = theta_min_factor * _pymax(1.0, theta0)
                fr[2] = 1.0
            slope_phi = kernels.cost_slope(lx, lu, hx, dxs, dus)
            trial_alpha = 1.0
            while trial_alpha >= alpha_min:
                ok, theta, phi = _trial_measures(f_sv, f_tv, f_int, f_diff, bufs, problem, trial_alpha, xs, dxs, us,
                                                 dus, trial, tdx0, l2)
                if not ok:
                    return C_FAILED, it, accepted, primal, dual, mu, rho, cost, omega, eta
                if _acceptable(theta, phi, theta0, phi0, slope_phi, trial_alpha, fc, fr, entries, fi, max_resets,
                               reset_trigger):
                    alpha = trial_alpha
                    break
                if trial_alpha == 1.0 and soc_max > 0 and theta >= theta0:
                    # ---- FilterLineSearch._second_order_correction: eq. (17) from c_soc ← c_soc + c(x + d_soc)
                    for t in range(N):
                        for i in range(c.shape[1]):
                            c_soc[t, i] = c[t, i] + tc[t, i]
                    for i in range(cT.shape[0]):
                        cT_soc[i] = cT[i] + tcT[i]
                    theta_prev = theta
                    for _ in range(soc_max):
                        if not kernels.backward_pass_kernel(H, lx, lu, c_soc, Cx, Cu, Cy, hx, hxx, cT_soc, CT, lams,
                                                            lam_k, lamT, lamT_k, mu, rho,
                                                            k2, K2, a2, A2, xi2, Xi2, xiT2, XiT2):
                            break
                        kernels.linear_rollout_kernel(k2, K2, a2, A2, xi2, Xi2, xiT2, XiT2, dx0, sdxs, sdus, sdlams,
                                                      sdlamT)
                        ok, theta_soc, phi_soc = _trial_measures(f_sv, f_tv, f_int, f_diff, bufs, problem, 1.0, xs,
                                                                 sdxs, us, sdus, trial, tdx0, l2)
                        if not ok:
                            return C_FAILED, it, accepted, primal, dual, mu, rho, cost, omega, eta
                        if _acceptable(theta_soc, phi_soc, theta0, phi0, slope_phi, 1.0, fc, fr, entries, fi,
                                       max_resets, reset_trigger):
                            soc_used = True
                            break
                        if not theta_soc <= kappa_soc * theta_prev:
                            break
                        for t in range(N):
                            for i in range(c.shape[1]):
                                c_soc[t, i] = c_soc[t, i] + tc[t, i]
                        for i in range(cT.shape[0]):
                            cT_soc[i] = cT_soc[i] + tcT[i]
                        theta_prev = theta_soc
                    if soc_used:
                        alpha = 1.0
                        break
                trial_alpha *= ls_beta
            if alpha < 0.0 and fallback:
                # ---- the merit's Armijo test decides (solvers/iddp.py:_armijo), then the filter restarts
                trial_alpha = 1.0
                slack = 1e-13 * _pymax(1.0, abs(v0))
                bound = c1 * _pymin(slope, 0.0)
                ratio = _full_step_ratio(v0, math.inf, slope)
                while trial_alpha >= alpha_min:
                    ok, theta, phi = _trial_measures(f_sv, f_tv, f_int, f_diff, bufs, problem, trial_alpha, xs, dxs,
                                                     us, dus, trial, tdx0, l2)
                    if not ok:
                        return C_FAILED, it, accepted, primal, dual, mu, rho, cost, omega, eta
                    val = kernels.merit_value(tcosts, tvals[0], tc, tcT, lam_k, lamT_k, mu, pd, lams, lamT, dlams,
                                              dlamT, trial_alpha)
                    if trial_alpha == 1.0 and math.isfinite(val):
                        ratio = _full_step_ratio(v0, val, slope)
                    if math.isfinite(val) and val <= v0 + trial_alpha * bound + slack:
                        alpha = trial_alpha
                        break
                    trial_alpha *= ls_beta
                if alpha >= 0.0:
                    fi[0] = 0
            if alpha >= 0.0:
                break
            if restorable:
                break  # a rejected step goes to restoration, not to a larger ρ
            rho *= rho_inc
        if alpha < 0.0 and restorable and not resto_active:
            entries[fi[0], 0], entries[fi[0], 1] = theta_k, cost
            fi[0] += 1
            resto_active, theta_R, zeta = True, theta_k, zeta_init
        if resto_active:
            # ---- FeasibilityRestoration.step: a Levenberg–Marquardt step on ½‖c‖²
            cm[:, :] = c
            cTm[:] = cT
            if exact_resto:  # Σᵢ cᵢ∇²cᵢ = H(λ = c) − H(λ = 0)
                if not _derivatives(f_sd, f_td, argp, resp, iw, w, P, pT, xs, us, zl, zT,
                                    costs, lx, lu, c, Cx, Cu, Cy, H, blob):
                    return C_FAILED, it, accepted, primal, dual, mu, rho, cost, omega, eta
                H0[:, :, :] = H
                hxx0[:, :] = hxx
                if not _derivatives(f_sd, f_td, argp, resp, iw, w, P, pT, xs, us, cm, cTm,
                                    costs, lx, lu, c, Cx, Cu, Cy, H, blob):
                    return C_FAILED, it, accepted, primal, dual, mu, rho, cost, omega, eta
                for t in range(N):
                    for i in range(H.shape[1]):
                        for j in range(H.shape[2]):
                            H0[t, i, j] = H[t, i, j] - H0[t, i, j]
                for i in range(hxx.shape[0]):
                    for j in range(hxx.shape[1]):
                        hxx0[i, j] = hxx[i, j] - hxx0[i, j]
            else:
                H0[:, :, :] = 0.0
                hxx0[:, :] = 0.0
            phi_R0 = 0.5 * kernels.squared_infeasibility(c, cT, dx0)
            alpha = -1.0
            while zeta <= zeta_max:
                if not kernels.backward_pass_kernel(H0, zlx, zlu, c, Cx, Cu, Cy, zhx, hxx0, cT, CT, zl, zl, zT, zT,
                                                    1.0, zeta, k, K, a, A, xi, Xi, xiT, XiT):
                    zeta *= zeta_inc
                    continue
                kernels.linear_rollout_kernel(k, K, a, A, xi, Xi, xiT, XiT, dx0, dxs, dus, dlams, dlamT)
                slope = (kernels.merit_slope_kernel(zlx, zlu, Cx, Cu, Cy, zhx, CT, c, cT, zl, zT, 1.0, dxs, dus, False,
                                                    zl, zT, zl, zT) - kernels.sum_of_squares(dx0))
                trial_alpha = 1.0
                while trial_alpha >= alpha_min and slope < 0.0:
                    ok, _, _ = _trial_measures(f_sv, f_tv, f_int, f_diff, bufs, problem, trial_alpha, xs, dxs, us,
                                               dus, trial, tdx0, l2)
                    if not ok:
                        return C_FAILED, it, accepted, primal, dual, mu, rho, cost, omega, eta
                    phi_R = 0.5 * kernels.squared_infeasibility(tc, tcT, tdx0)
                    if math.isfinite(phi_R) and phi_R <= phi_R0 + armijo_R * trial_alpha * slope:
                        zeta = _pymax(zeta_min, zeta * zeta_dec) if trial_alpha == 1.0 else zeta * zeta_inc
                        alpha = trial_alpha
                        break
                    trial_alpha *= ls_beta
                if alpha >= 0.0:
                    break
                zeta *= zeta_inc
            if alpha < 0.0:
                code = RESTORATION_FAILED
                break
            xs[:, :] = xt
            us[:, :] = ut
            dx0[:] = tdx0
            theta_new = kernels.infeasibility(tc, tcT, tdx0, l2)
            if theta_new <= kappa_R * theta_R and _admissible(theta_new, kernels.total_cost(tcosts, tvals[0]), fr,
                                                               entries, fi):
                resto_active = False
                lams[:, :] = 0.0
                lamT[:] = 0.0
                rho = rho_init
            row = trace[it]
            row[0], row[1], row[2], row[3], row[4] = primal, dual, prox, mu, zeta
            row[5], row[6], row[7], row[8], row[9] = alpha, np.nan, cost, omega, eta
            restoration_rows[it] = True
            n_iter = it + 1
            continue
        if alpha < 0.0:
            code = RHO_EXCEEDED
            n_iter = it
            break
        # the accepted trial point (xs ⊕ αδx, us + αδu), its x̄₀ ⊖ x₀, and λ + αδλ (eq. 13)
        xs[:, :] = xt
        us[:, :] = ut
        dx0[:] = tdx0
        if soc_used:
            for t in range(N):
                for i in range(lams.shape[1]):
                    lams[t, i] = lams[t, i] + alpha * sdlams[t, i]
            for i in range(lamT.shape[0]):
                lamT[i] = lamT[i] + alpha * sdlamT[i]
        else:
            for t in range(N):
                for i in range(lams.shape[1]):
                    lams[t, i] = lams[t, i] + alpha * dlams[t, i]
            for i in range(lamT.shape[0]):
                lamT[i] = lamT[i] + alpha * dlamT[i]
        K_last[:, :, :] = K
        accepted = True
        row = trace[it]
        row[0], row[1], row[2], row[3], row[4] = primal, dual, prox, mu, rho
        row[5], row[6], row[7], row[8], row[9] = alpha, v0, cost, omega, eta
        n_iter = it + 1
        rho = rho_after_step(rho_rule, rho, alpha, ratio, rho_min, rho_max, rho_inc, rho_dec, ratio_low, ratio_high,
                             alpha_low, alpha_high)
    return code, n_iter, accepted, primal, dual, mu, rho, cost, omega, eta
