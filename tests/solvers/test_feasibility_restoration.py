"""The filter's feasibility restoration (`solvers/feasibility_restoration.py`, ``solver.filter_restoration``):
its step is the Levenberg–Marquardt step of ½‖c‖² on the stage-wise structure, its exit is IPOPT's, and a
solve that is forced into it still converges."""
import numpy as np
import pytest

from integrators.euler import SemiImplicitEulerInverseDynamics
from integrators.variational import VariationalIntegrator
from problems import acrobot
from problems.lq import lq_ocp, random_lq
from problems.spec import initial_guess, transcribe
from solvers import iddp
from solvers.feasibility_restoration import FeasibilityRestoration, multipliers_exceed
from solvers.filter_line_search import FilterLineSearch


def _assembled_jacobian(d, nu, ndx) -> np.ndarray:
    """The stage and terminal rows' Jacobian in ``z = (δu₀, δx₁, …, δu_{N−1}, δx_N)`` (δx₀ is not a variable)."""
    N, nc = d.c.shape
    J = np.zeros((N * nc + d.CT.shape[0], N * (nu + ndx)))
    for t in range(N):
        rows, col = slice(t * nc, (t + 1) * nc), t * (nu + ndx)
        J[rows, col:col + nu], J[rows, col + nu:col + nu + ndx] = d.Cu[t], d.Cy[t]
        if t > 0:
            J[rows, col - ndx:col] = d.Cx[t]
    J[N * nc:, -ndx:] = d.CT
    return J


def _dense_lm_step(d, dx0, zeta):
    """``z = −(JᵀJ + ζI)⁻¹Jᵀr₀`` over ``z = (δu₀, δx₁, …, δu_{N−1}, δx_N)`` with ``δx₀ = dx0`` fixed:
    the same linear least-squares problem, assembled densely."""
    nu, ndx = d.Cu.shape[2], d.Cx.shape[2]
    J = _assembled_jacobian(d, nu, ndx)
    r0 = np.concatenate([d.c.ravel(), d.cT])
    r0[:d.c.shape[1]] += d.Cx[0] @ dx0  # the fixed δx₀ enters stage 0's rows
    G = J.T @ J + zeta * np.eye(J.shape[1])
    z = -np.linalg.solve(G, J.T @ r0)
    return z, np.linalg.cond(G)


@pytest.mark.parametrize("seed", [0, 1])
def test_restoration_step_is_the_levenberg_marquardt_step(seed):
    """On an LQ problem the constraints are linear, so the full step of the backward pass with no cost and no
    multipliers (μ = 1, ρ = ζ) must be the dense LM step, to round-off of the condition number of JᵀJ + ζI."""
    ocp = lq_ocp(random_lq(seed=seed))
    rng = np.random.default_rng(seed)
    xs = rng.standard_normal((ocp.N + 1, ocp.space.nx))
    us = rng.standard_normal((ocp.N, ocp.nu))
    opt = iddp.IDDPOptions(compile=False)
    be = iddp.ReferenceBackend(ocp, opt)
    d = be.derivatives(xs, us, np.zeros((ocp.N, ocp.nc)), np.zeros(ocp.nT))
    dx0 = ocp.space.difference(xs[0], ocp.x0)
    resto = FeasibilityRestoration()
    zeta = resto.zeta
    v, alpha = resto.step(be, d, dx0, xs, us, alpha_min=1e-6, beta=0.5)
    assert alpha == 1.0  # the LM step of a linear residual decreases ½‖c‖² by far more than Armijo's fraction
    assert resto.zeta == pytest.approx(zeta * resto.zeta_decrease)
    xt, ut, dx0_t = be.accepted()
    z, cond = _dense_lm_step(d, dx0, zeta)
    step = np.concatenate([np.concatenate([ut[t] - us[t], xt[t + 1] - xs[t + 1]]) for t in range(ocp.N)])
    tol = 100 * cond * np.finfo(float).eps * np.abs(z).max()
    np.testing.assert_allclose(step, z, rtol=0, atol=tol)
    np.testing.assert_allclose(xt[0], ocp.x0, rtol=0, atol=1e-14)  # the rollout closes x̄₀ ⊖ x₀
    before = 0.5 * (np.vdot(d.c, d.c) + np.vdot(d.cT, d.cT) + np.vdot(dx0, dx0))
    after = 0.5 * (np.vdot(v.c, v.c) + np.vdot(v.cT, v.cT))
    assert after < 1e-3 * before


def test_exact_restoration_step_is_newtons_step_on_the_squared_infeasibility():
    """``hessian="exact"``: on the acrobot (nonlinear rows) the step must solve (JᵀJ + Σcᵢ∇²cᵢ + ζI)z = −Jᵀc, with
    Σcᵢ∇²cᵢ = ∂(J(z)ᵀc₀)/∂z taken here by central differences of the assembled Jacobian (independent of the
    λ·c'' evaluation the solver uses). Tolerance: cond(G) × the differences' error, estimated by Richardson
    (h against 2h), plus round-off."""
    spec = acrobot.build()
    ocp = transcribe(spec, SemiImplicitEulerInverseDynamics(), 0.1, compile=False)
    xs, us = initial_guess(spec, ocp)
    rng = np.random.default_rng(3)
    xs = xs + 0.3 * rng.standard_normal(xs.shape)
    xs[0] = ocp.x0  # δx₀ = 0: no cross term with the initial state in the model
    us = us + rng.standard_normal(us.shape)
    be = iddp.ReferenceBackend(ocp, iddp.IDDPOptions(compile=False))
    N, nu, ndx = ocp.N, ocp.nu, ocp.space.ndx
    zeros, zerosT = np.zeros((N, ocp.nc)), np.zeros(ocp.nT)
    d = be.derivatives(xs, us, zeros, zerosT)
    c0, J = np.concatenate([d.c.ravel(), d.cT]), _assembled_jacobian(d, nu, ndx)

    def jtc(z):  # J(z)ᵀc₀ at the point z (δx₀ = 0)
        steps = z.reshape(N, nu + ndx)
        xz, uz = xs.copy(), us + steps[:, :nu]
        xz[1:] += steps[:, nu:]
        return _assembled_jacobian(be.derivatives(xz, uz, zeros, zerosT), nu, ndx).T @ c0

    nz = J.shape[1]
    def fd(h):
        return np.column_stack([(jtc(h * e) - jtc(-h * e)) / (2 * h) for e in np.eye(nz)])
    S_h, S_2h = fd(1e-4), fd(2e-4)
    S = 0.5 * (S_h + S_h.T)
    zeta = 1e-2
    G = J.T @ J + S + zeta * np.eye(nz)
    assert np.linalg.eigvalsh(G).min() > 0  # the model is convex here: no ζ increase in the step
    z = -np.linalg.solve(G, J.T @ c0)
    resto = FeasibilityRestoration("exact", zeta_init=zeta)
    resto.zeta = zeta
    out = resto.step(be, d, np.zeros(ndx), xs, us, alpha_min=1e-6, beta=0.5)
    # the full step at the first ζ was accepted (ζ then falls): the accepted point is that step
    assert out is not None and out[1] == 1.0 and resto.zeta == pytest.approx(zeta * resto.zeta_decrease)
    xt, ut, _ = be.accepted()
    step = np.concatenate([np.concatenate([ut[t] - us[t], xt[t + 1] - xs[t + 1]]) for t in range(N)])
    fd_err = np.abs(S_h - S_2h).max() / 3  # Richardson: the error of S_h is about (S_2h − S_h)/3
    tol = np.linalg.cond(G) * (fd_err / np.abs(G).max() + 100 * np.finfo(float).eps) * np.abs(z).max()
    assert np.abs(S).max() > 1e3 * fd_err  # the curvature term is there, well above the differences' error
    np.testing.assert_allclose(step, z, rtol=0, atol=tol)
    gn = np.linalg.solve(J.T @ J + zeta * np.eye(nz), -J.T @ c0)
    assert np.abs(gn - z).max() > 1e3 * tol  # and it changes the step: the Gauss–Newton step is another one


def test_restoration_ends_where_ipopt_ends_it():
    """θ ≤ κ_R·θ_R at a point no filter entry dominates; the entry of the iterate where restoration began is
    in the filter."""
    f = FilterLineSearch()
    f.theta_max = 1e4
    f.entries.append((0.5, 1.0))
    resto = FeasibilityRestoration()
    resto.begin(2.0, 3.0, f)
    assert resto.active and (2.0, 3.0) in f.entries
    assert not resto.done(1.9, 0.0, f)  # not a κ_R reduction
    assert not resto.done(1.0, 3.5, f)  # dominated by the entry of the restoration's start
    assert not resto.done(0.6, 1.5, f)  # dominated by an earlier entry
    assert resto.active
    assert resto.done(0.4, 5.0, f)  # less infeasible than every entry
    assert not resto.active
    # restoration is entered only above θ_min: at a nearly feasible point there is nothing to restore
    f.theta_min = 1e-4
    assert f.infeasible(2e-4) and not f.infeasible(1e-4)


def test_restoration_option_is_checked():
    with pytest.raises(ValueError, match="solver.filter_restoration_hessian"):
        iddp.IDDPOptions(line_search="filter", filter_restoration=True, filter_restoration_hessian="bfgs").validate()
    with pytest.raises(ValueError, match="solver.filter_restoration_hessian"):
        FeasibilityRestoration("newton")
    with pytest.raises(ValueError, match="solver.filter_restoration"):
        iddp.IDDPOptions(filter_restoration=True).validate()  # line_search=armijo
    with pytest.raises(ValueError, match="solver.filter_restoration"):
        iddp.IDDPOptions(line_search="filter", filter_restoration="yes").validate()


@pytest.mark.parametrize("integrator, dt", [(SemiImplicitEulerInverseDynamics(), 0.05), (VariationalIntegrator(), 0.1)],
                         ids=["euler_inverse", "variational"])
def test_a_solve_forced_into_restoration_converges(integrator, dt):
    """The acrobot swing-up with step lengths below 0.1 refused and no fallback: a rejected step has to go to
    restoration (measured: 2 to 33 restoration steps, as the BLAS kernels' round-off moves the path), and the
    solve must still reach a point that meets the constraints and the stopping test (with the defaults, lengths down to 10⁻⁶ and the fallback, it needs no
    restoration: 66 and 110 iterations)."""
    spec = acrobot.build()
    ocp = transcribe(spec, integrator, dt, compile=False)
    opt = iddp.IDDPOptions(line_search="filter", proximal_center="every_step", mu_init=1e6, filter_restoration=True,
                           filter_fallback=False, alpha_min=0.1, compile=False)
    res = iddp.solve(ocp, *initial_guess(spec, ocp), opt)
    assert res.status == "converged"
    assert sum(1 for e in res.trace if e.get("restoration")) >= 1
    v = ocp.values(res.xs, res.us)
    assert max(np.abs(v.c).max(), np.abs(v.cT).max()) <= opt.tol_primal


def test_the_multiplier_bound_of_restoration():
    """``filter_restoration_multiplier_max``: ‖(λ, λ_N)‖∞ strictly above the bound, never with bound 0."""
    lams, lamT = np.array([[1.0, -3.0], [0.5, 2.0]]), np.array([-2.5])
    assert multipliers_exceed(lams, lamT, 2.9) and not multipliers_exceed(lams, lamT, 3.0)
    assert multipliers_exceed(np.zeros((2, 2)), lamT, 2.0)  # the terminal multipliers count too
    assert not multipliers_exceed(1e300 * lams, lamT, 0.0)  # 0: off
    with pytest.raises(ValueError, match="solver.filter_restoration_multiplier_max"):
        iddp.IDDPOptions(line_search="filter", filter_restoration_multiplier_max=1e6).validate()  # no restoration
    with pytest.raises(ValueError, match="solver.filter_restoration_multiplier_max"):
        iddp.IDDPOptions(line_search="filter", filter_restoration=True,
                         filter_restoration_multiplier_max=-1.0).validate()


def test_large_multipliers_send_the_solve_to_restoration():
    """With a bound below the acrobot's multipliers, every iterate above θ_min whose multipliers exceed it goes to
    restoration (which ends with λ = 0), and the solve still converges: below θ_min the bound no longer applies and
    the SQP steps finish. The bound is 10: at 1 the path alternates between restoration and SQP steps for a hundred
    iterations or more and is chaotic (measured: a relative change of 1e-11 in the guess's controls turns a
    converged solve into one at `max_iter` and back), at 10 sixteen such perturbations all converge in 20–28
    iterations with 3–6 restoration steps."""
    spec = acrobot.build()
    ocp = transcribe(spec, SemiImplicitEulerInverseDynamics(), 0.05, compile=False)
    bound = 10.0
    opt = iddp.IDDPOptions(line_search="filter", proximal_center="every_step", mu_init=1e6, filter_restoration=True,
                           filter_restoration_multiplier_max=bound, compile=False)
    res = iddp.solve(ocp, *initial_guess(spec, ocp), opt)
    assert res.status == "converged"
    assert sum(1 for e in res.trace if e.get("restoration")) >= 1
    unbounded = iddp.solve(ocp, *initial_guess(spec, ocp), iddp.replace(opt, filter_restoration_multiplier_max=0.0))
    assert not any(e.get("restoration") for e in unbounded.trace)  # the bound, not a failed step, sent it there
    v = ocp.values(res.xs, res.us)
    assert max(np.abs(v.c).max(), np.abs(v.cT).max()) <= opt.tol_primal
