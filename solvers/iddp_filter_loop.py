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
from solvers.iddp_loop import (C_FAILED, MAX_ITER, RESTORATION_FAILED, RHO_EXCEEDED, RUNNING, _call,
                               _derivatives, _pymax, _trial, armijo_search, bcl_start, filled, iteration_head,
                               proximal_center, rho_after_step, step_constants, step_multipliers, write_row)



def filter_constants(opt) -> np.ndarray:
    """The filter's and restoration's constants, in the order `solve_loop` unpacks them."""
    f, r = FilterLineSearch, FeasibilityRestoration()
    return np.array([f.gamma_theta, f.gamma_phi, f.eta_phi, f.delta, f.s_theta, f.s_phi, f.theta_min_factor,
                     f.kappa_soc, opt.filter_theta_max_factor, r.kappa, r.armijo, r.zeta_decrease, r.zeta_increase,
                     r.zeta_init, r.zeta_min, r.zeta_max, opt.filter_restoration_multiplier_max])


def buffers(loop, max_iter: int) -> "FilterBuffers":
    """The loop's `FilterBuffers` for solves of up to ``max_iter`` iterations (made once, kept by ``loop``)."""
    if loop.filter_buffers is None or loop.filter_buffers.entries.shape[0] < max_iter + 2:
        loop.filter_buffers = FilterBuffers(loop.shape, loop.derivs[7].shape[1], max_iter)
    return loop.filter_buffers


def run(loop, xs, us, opt):
    """`iddp_loop.CompiledLoop.run` for ``line_search: filter``: the same inputs and outputs, this module's loop."""
    iterate, trace, restoration, reals, flags = loop.inputs(xs, us, opt)
    b = buffers(loop, opt.max_iter)
    flags += [opt.filter_theta_norm == "l2", opt.soc_max, opt.filter_fallback, opt.filter_restoration,
              opt.filter_restoration_hessian == "exact", opt.filter_max_resets, opt.filter_reset_trigger]
    out = solve_loop(*loop.c.addresses, *loop.c.buffers, loop.c.pool(opt.threads), loop.problem, iterate,
                     loop.derivs, loop.gains, loop.step, loop.trial, b.soc_gains, b.soc_step, b.resto, b.tdx0,
                     b.entries, reals, filter_constants(opt), np.array(flags, np.int64), trace, restoration)
    return loop.outputs(out, iterate, trace, restoration)


class FilterBuffers:
    """What the filter loop needs beyond `iddp_loop.CompiledLoop`'s buffers: the second-order correction's
    gain vectors and the factors they reuse, its step and constraint values, restoration's Hessian and zero arrays,
    the filter's entries."""

    def __init__(self, shape, nz: int, max_iter: int):
        N, nx, ndx, nu, nc, nT = shape
        e, z = filled, np.zeros
        # a correction's y₀ = L⁻¹ m_w and ξ_N (its L, Y_x and Ξ_N are the step's: `iddp_kernels.backward_vector_pass`)
        self.soc_gains = (e((N, nu + ndx, 1)), e(nT))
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
        _filter_add(entries, fi, (1.0 - gamma_theta) * theta0, phi0 - gamma_phi * theta0)
    return True


@njit(cache=True)
def _filter_add(entries, fi, theta, phi):
    """A filter entry (θ, φ)."""
    entries[fi[0], 0], entries[fi[0], 1] = theta, phi
    fi[0] += 1


@njit(cache=True)
def _trial_point(f_sv, f_tv, f_int, f_diff, bufs, problem, alpha, xs, dxs, us, dus, trial, tdx0):
    """The trial point at ``alpha``, its stage values and its x̄₀ ⊖ x₀; False when a C function failed."""
    argp, resp, iw, w = bufs
    P, pT, x0 = problem
    xt, ut, vals, tcosts, tc, tvals, tcT, adx = trial
    if not _trial(f_sv, f_tv, f_int, argp, resp, iw, w, P, pT, alpha, xs, dxs, us, dus,
                  xt, ut, vals, tcosts, tc, tvals, tcT, adx):
        return False
    argp[0], argp[1], resp[0] = xt[0].ctypes.data, x0.ctypes.data, tdx0.ctypes.data
    return _call(f_diff, argp, resp, iw, w)


@njit(cache=True)
def _trial_measures(f_sv, f_tv, f_int, f_diff, bufs, problem, alpha, xs, dxs, us, dus, trial, tdx0, l2):
    """`_trial_point` and the trial's (θ, φ); ``ok`` False when a C function failed."""
    if not _trial_point(f_sv, f_tv, f_int, f_diff, bufs, problem, alpha, xs, dxs, us, dus, trial, tdx0):
        return False, np.nan, np.nan
    xt, ut, vals, tcosts, tc, tvals, tcT, adx = trial
    return True, kernels.infeasibility(tc, tcT, tdx0, l2), kernels.total_cost(tcosts, tvals[0])


@njit(cache=True)
def _add(c, cT, dc, dcT, out, outT):
    """``out = c + dc``, ``outT = c_N + dc_N`` (the second-order correction's constraint values, §2.4)."""
    for t in range(c.shape[0]):
        for i in range(c.shape[1]):
            out[t, i] = c[t, i] + dc[t, i]
    for i in range(cT.shape[0]):
        outT[i] = cT[i] + dcT[i]


@njit(cache=True)
def _filter_search(f_sv, f_tv, f_int, f_diff, bufs, problem, xs, us, dx0, derivs, lams, lam_k, lamT, lamT_k, mu, rho,
                   gains, step, soc_gains, soc_step, trial, tdx0, theta0, phi0, fc, fr, entries, fi, flags, ls_beta,
                   alpha_min):
    """`FilterLineSearch.search` along ``step`` from the iterate of ``derivs`` (measures ``theta0``, ``phi0``), with its
    second-order corrections of a rejected full step (`_second_order_correction`, eq. (17) from
    ``c_soc ← c_soc + c(x + d_soc)``): ``(ok, α, corrected)``, α = −1 when no step length is accepted; the
    accepted point is in ``trial`` and ``tdx0``, a corrected step in ``soc_step``. A correction changes c only, so
    its backward pass is `iddp_kernels.backward_vector_pass` on the step's stage factors (``gains``: L, Y, Ξ_N), its
    y₀ and ξ_N in ``soc_gains``: the full pass's values, bit for bit."""
    costs, lx, lu, c, Cx, Cu, Cy, H, blob, hx, cT, CT, hxx = derivs
    dxs, dus, dlams, dlamT = step
    Ls, Ys, XiT = gains
    y0s, xiT2 = soc_gains
    sdxs, sdus, sdlams, sdlamT, c_soc, cT_soc = soc_step
    xt, ut, vals, tcosts, tc, tvals, tcT, adx = trial
    theta_min_factor, kappa_soc, theta_max_factor = fc[6], fc[7], fc[8]
    l2, soc_max, max_resets, reset_trigger = flags[4] != 0, flags[5], flags[9], flags[10]
    if fr[2] == 0.0:  # θ_max and θ_min from the first iterate's θ
        fr[0] = theta_max_factor * _pymax(1.0, theta0)
        fr[1] = theta_min_factor * _pymax(1.0, theta0)
        fr[2] = 1.0
    slope_phi = kernels.cost_slope(lx, lu, hx, dxs, dus)
    alpha = 1.0
    while alpha >= alpha_min:
        ok, theta, phi = _trial_measures(f_sv, f_tv, f_int, f_diff, bufs, problem, alpha, xs, dxs, us, dus, trial,
                                         tdx0, l2)
        if not ok:
            return False, -1.0, False
        if _acceptable(theta, phi, theta0, phi0, slope_phi, alpha, fc, fr, entries, fi, max_resets, reset_trigger):
            return True, alpha, False
        if alpha == 1.0 and soc_max > 0 and theta >= theta0:
            _add(c, cT, tc, tcT, c_soc, cT_soc)
            theta_prev = theta
            for _ in range(soc_max):
                kernels.backward_vector_pass(lx, lu, c_soc, Cx, Cu, Cy, hx, cT_soc, CT, lams, lam_k, lamT, lamT_k, mu,
                                             Ls, Ys, y0s, xiT2)
                kernels.factor_rollout_kernel(Ls, Ys, y0s, c_soc, lams, lam_k, mu, Cx, Cu, Cy, xiT2, XiT, dx0, sdxs,
                                              sdus, sdlams, sdlamT)
                ok, theta_soc, phi_soc = _trial_measures(f_sv, f_tv, f_int, f_diff, bufs, problem, 1.0, xs, sdxs, us,
                                                         sdus, trial, tdx0, l2)
                if not ok:
                    return False, -1.0, False
                if _acceptable(theta_soc, phi_soc, theta0, phi0, slope_phi, 1.0, fc, fr, entries, fi, max_resets,
                               reset_trigger):
                    return True, 1.0, True
                if not theta_soc <= kappa_soc * theta_prev:
                    break
                _add(c_soc, cT_soc, tc, tcT, c_soc, cT_soc)
                theta_prev = theta_soc
        alpha *= ls_beta
    return True, -1.0, False


@njit(cache=True)
def _restoration_step(f_sd, f_td, f_sv, f_tv, f_int, f_diff, bufs, pool, problem, xs, us, dx0, derivs, gains, step,
                      trial, tdx0, resto, zeta, fc, exact, ls_beta, alpha_min):
    """`FeasibilityRestoration.step` from the iterate whose derivatives ``derivs`` holds: ``(ok, α, ζ)``, α = −1
    when no ζ ≤ zeta_max gives a decrease of ½‖c‖² (the accepted point is in ``trial`` and ``tdx0``)."""
    argp, resp, iw, w = bufs
    P, pT, x0 = problem
    costs, lx, lu, c, Cx, Cu, Cy, H, blob, hx, cT, CT, hxx = derivs
    Ls, Ys, xiT, XiT = gains
    dxs, dus, dlams, dlamT = step
    xt, ut, vals, tcosts, tc, tvals, tcT, adx = trial
    Hr, hxxr, cm, cTm, zlx, zlu, zhx, zl, zT = resto
    armijo_R, zeta_dec, zeta_inc, zeta_min, zeta_max = fc[10], fc[11], fc[12], fc[14], fc[15]
    cm[:, :] = c
    cTm[:] = cT
    if exact:  # Σᵢ cᵢ∇²cᵢ = H(λ = c) − H(λ = 0): derivatives at λ = 0 and λ = c, in the iterate's buffers
        if not _derivatives(f_sd, f_td, argp, resp, iw, w, pool, P, pT, xs, us, zl, zT, costs, lx, lu, c, Cx, Cu, Cy,
                            H, blob):
            return False, -1.0, zeta
        Hr[:, :, :] = H
        hxxr[:, :] = hxx
        if not _derivatives(f_sd, f_td, argp, resp, iw, w, pool, P, pT, xs, us, cm, cTm, costs, lx, lu, c, Cx, Cu, Cy,
                            H, blob):
            return False, -1.0, zeta
        for t in range(H.shape[0]):
            for i in range(H.shape[1]):
                for j in range(H.shape[2]):
                    Hr[t, i, j] = H[t, i, j] - Hr[t, i, j]
        for i in range(hxx.shape[0]):
            for j in range(hxx.shape[1]):
                hxxr[i, j] = hxx[i, j] - hxxr[i, j]
    else:
        Hr[:, :, :] = 0.0
        hxxr[:, :] = 0.0
    phi0 = 0.5 * kernels.squared_infeasibility(c, cT, dx0)
    while zeta <= zeta_max:
        if not kernels.backward_pass_factors(Hr, zlx, zlu, c, Cx, Cu, Cy, zhx, hxxr, cT, CT, zl, zl, zT, zT, 1.0, zeta,
                                             xiT, XiT, Ls, Ys):
            zeta *= zeta_inc
            continue
        kernels.factor_rollout_kernel(Ls, Ys, Ys, c, zl, zl, 1.0, Cx, Cu, Cy, xiT, XiT, dx0, dxs, dus, dlams, dlamT)
        # the slope of ½‖c‖²: the merit's with no cost, λᵏ = 0, μ = 1; x̄₀ ⊖ x₀ = −δx₀ closes with the step
        slope = (kernels.merit_slope_kernel(zlx, zlu, Cx, Cu, Cy, zhx, CT, c, cT, zl, zT, 1.0, dxs, dus, False,
                                            zl, zT, zl, zT) - kernels.sum_of_squares(dx0))
        alpha = 1.0
        while alpha >= alpha_min and slope < 0.0:
            if not _trial_point(f_sv, f_tv, f_int, f_diff, bufs, problem, alpha, xs, dxs, us, dus, trial, tdx0):
                return False, -1.0, zeta
            phi = 0.5 * kernels.squared_infeasibility(tc, tcT, tdx0)
            if math.isfinite(phi) and phi <= phi0 + armijo_R * alpha * slope:
                return True, alpha, (_pymax(zeta_min, zeta * zeta_dec) if alpha == 1.0 else zeta * zeta_inc)
            alpha *= ls_beta
        zeta *= zeta_inc
    return True, -1.0, zeta


# ----------------------------------------------------------------------------------------------------------------

@njit(cache=True)
def solve_loop(f_sd, f_td, f_sv, f_tv, f_int, f_diff, argp, resp, iw, w, pool, problem, iterate, derivs, gains, step,
               trial, soc_gains, soc_step, resto, tdx0, entries, reals, fc, flags, trace, restoration_rows):
    """`solvers/iddp.py:solve` with ``line_search: filter`` for the options `iddp_loop.unsupported` admits;
    arrays are updated in place. Returns ``(code, iterations, accepted, primal, dual, μ, ρ, cost, ω, η)``."""
    P, pT, x0 = problem
    bufs = (argp, resp, iw, w)
    xs, us, lams, lamT, lam_k, lamT_k, dx0, K_last = iterate
    costs, lx, lu, c, Cx, Cu, Cy, H, blob, hx, cT, CT, hxx = derivs
    Ls2, Ys2, xiT, XiT, acc = gains
    dxs, dus, dlams, dlamT = step
    xt, ut, vals, tcosts, tc, tvals, tcT, adx = trial
    sdlams, sdlamT = soc_step[2], soc_step[3]
    (rho, rho_min, rho_max, rho_inc, rho_dec, ratio_low, ratio_high, c1, ls_beta, alpha_min, alpha_low,
     alpha_high) = step_constants(reals)
    rho_init = rho
    kappa_R, zeta_init, mult_max = fc[9], fc[13], fc[16]
    max_iter, pd, rho_rule, every_step = flags[0], flags[1] != 0, flags[2], flags[3] != 0
    l2, fallback, resto_on, exact_resto = flags[4] != 0, flags[6] != 0, flags[7] != 0, flags[8] != 0
    fi = np.zeros(4, np.int64)
    fr = np.array([np.nan, np.nan, 0.0])
    argp[0], argp[1], resp[0] = xs[0].ctypes.data, x0.ctypes.data, dx0.ctypes.data
    if not _call(f_diff, argp, resp, iw, w):
        return C_FAILED, 0, False, np.nan, np.nan, reals[2], rho, np.nan, np.nan, np.nan
    mu, eta, omega = bcl_start(reals)
    resto_active, theta_R, zeta = False, np.nan, zeta_init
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
        alpha, ratio, soc_used = -1.0, 1.0, False
        restorable = False
        theta_k = kernels.infeasibility(c, cT, dx0, l2)  # the iterate's θ: restoration's test and the search's θ₀
        if resto_on:
            restorable = not resto_active and (fr[2] == 0.0 or theta_k > fr[1])
            if restorable and mult_max > 0 and kernels.largest_multiplier(lams, lamT) > mult_max:
                _filter_add(entries, fi, theta_k, cost)  # FeasibilityRestoration.begin
                resto_active, theta_R, zeta = True, theta_k, zeta_init
        # this iteration's passes (and restoration's) write the factor set that does not hold the last accepted
        # step's (its K is the solve's, `iddp_loop.CompiledLoop.outputs`)
        ws = 1 - acc[0]
        Ls, Ys = Ls2[ws], Ys2[ws]
        while rho <= rho_max and not resto_active:
            if not kernels.backward_pass_factors(H, lx, lu, c, Cx, Cu, Cy, hx, hxx, cT, CT, lams, lam_k, lamT,
                                                 lamT_k, mu, rho, xiT, XiT, Ls, Ys):
                rho *= rho_inc
                continue
            kernels.factor_rollout_kernel(Ls, Ys, Ys, c, lams, lam_k, mu, Cx, Cu, Cy, xiT, XiT, dx0, dxs, dus, dlams,
                                          dlamT)
            ratio = 1.0
            ok, alpha, soc_used = _filter_search(f_sv, f_tv, f_int, f_diff, bufs, problem, xs, us, dx0, derivs, lams,
                                                 lam_k, lamT, lamT_k, mu, rho, (Ls, Ys, XiT), step, soc_gains, soc_step,
                                                 trial, tdx0, theta_k, cost, fc, fr, entries, fi, flags, ls_beta,
                                                 alpha_min)
            if not ok:
                return C_FAILED, it, accepted, primal, dual, mu, rho, cost, omega, eta
            if alpha < 0.0 and fallback:
                # ---- the merit's Armijo test decides (solvers/iddp.py:_armijo), then the filter restarts; the
                # merit's slope only here (Solo-8: 80 µs, 1.6 % of an iteration the filter decides alone)
                slope = kernels.merit_slope_kernel(lx, lu, Cx, Cu, Cy, hx, CT, c, cT, lam_k, lamT_k, mu, dxs, dus, pd,
                                                   lams, lamT, dlams, dlamT)
                ok, alpha, ratio = armijo_search(f_sv, f_tv, f_int, argp, resp, iw, w, P, pT, xs, dxs, us, dus, trial,
                                                 v0, slope, lam_k, lamT_k, mu, pd, lams, lamT, dlams, dlamT, c1,
                                                 ls_beta, alpha_min)
                argp[0], argp[1], resp[0] = xt[0].ctypes.data, x0.ctypes.data, tdx0.ctypes.data
                if not (ok and _call(f_diff, argp, resp, iw, w)):
                    return C_FAILED, it, accepted, primal, dual, mu, rho, cost, omega, eta
                if alpha >= 0.0:
                    fi[0] = 0
            if alpha >= 0.0:
                break
            if restorable:
                break  # a rejected step goes to restoration, not to a larger ρ
            rho *= rho_inc
        if alpha < 0.0 and restorable and not resto_active:
            _filter_add(entries, fi, theta_k, cost)  # FeasibilityRestoration.begin
            resto_active, theta_R, zeta = True, theta_k, zeta_init
        if resto_active:
            # ---- FeasibilityRestoration.step: a Levenberg–Marquardt step on ½‖c‖²
            ok, alpha, zeta = _restoration_step(f_sd, f_td, f_sv, f_tv, f_int, f_diff, bufs, pool, problem, xs, us, dx0,
                                                derivs, (Ls, Ys, xiT, XiT), step, trial, tdx0, resto, zeta, fc,
                                                exact_resto, ls_beta, alpha_min)
            if not ok:
                return C_FAILED, it, accepted, primal, dual, mu, rho, cost, omega, eta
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
            write_row(trace[it], primal, dual, prox, mu, zeta, alpha, np.nan, cost, omega, eta)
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
        if soc_used:  # the corrected step's multipliers (FilterLineSearch.soc_step)
            step_multipliers(lams, lamT, alpha, sdlams, sdlamT)
        else:
            step_multipliers(lams, lamT, alpha, dlams, dlamT)
        acc[0] = ws  # K_last: these factors' (`iddp_loop.CompiledLoop.outputs`)
        accepted = True
        write_row(trace[it], primal, dual, prox, mu, rho, alpha, v0, cost, omega, eta)
        n_iter = it + 1
        rho = rho_after_step(rho_rule, rho, alpha, ratio, rho_min, rho_max, rho_inc, rho_dec, ratio_low, ratio_high,
                             alpha_low, alpha_high)
    return code, n_iter, accepted, primal, dual, mu, rho, cost, omega, eta
