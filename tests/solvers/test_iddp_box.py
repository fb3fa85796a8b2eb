"""IDDP with hard boxes (solvers/box_rows.py) against the closed-form solution of box-constrained LQ
problems: for the active set IDDP returns, the equality-constrained KKT system with those bounds fixed
(problems/lq.py:solve_lq_kkt) must give the same point, with multipliers of the right sign on the active
rows and the inactive rows strictly inside the box. The QP is strictly convex, so a point passing these
tests is its unique solution: a wrong active set fails the sign or the interior check."""
from dataclasses import replace

import numpy as np
import pytest

from problems.lq import lq_ocp, random_lq, solve_lq_kkt
from solvers import iddp
from solvers.box_rows import BoxRows, PredictedPieces

#: as tests/solvers/test_iddp_lq.py: ε* = 1e-10 on ‖∇L‖∞, solution errors ~ ε*/σ_min (σ_min ≳ 1 here)
OPTIONS = {"tol_primal": 1e-11, "tol_dual": 1e-10}
FEASIBLE = {"rollout": "nonlinear", "multiplier_update": "primal", "mu_dynamics_factor": 1e4, "tol_dual": 1e-8}
#: box_model: predicted (the default) and current (the semismooth pieces at the iterate), for both rollouts
VARIANTS = {"paper": {}, "feasible": FEASIBLE, "paper_current": {"box_model": "current"},
            "feasible_current": {**FEASIBLE, "box_model": "current"}}


def _solve(ocp, variant):
    xs = np.tile(ocp.x0, (ocp.N + 1, 1))
    return iddp.solve(ocp, xs, np.zeros((ocp.N, ocp.nu)), {**OPTIONS, **VARIANTS[variant], "max_iter": 200})


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("seed", [0, 1])
def test_inactive_box_gives_the_unconstrained_solution(seed, variant):
    data = random_lq(seed=seed)
    xs, us, lam_dyn, _, lamT = solve_lq_kkt(data)
    bound = 2.0 * np.max(np.abs(us))  # strictly inactive at the optimum
    res = _solve(lq_ocp(data, (-bound, bound)), variant)
    assert res.status == "converged"
    np.testing.assert_allclose(res.xs, xs, atol=1e-8)
    np.testing.assert_allclose(res.us, us, atol=1e-8)
    nx, nu = data.A.shape[0], data.B.shape[1]
    np.testing.assert_allclose(res.lams[:, -nu:], 0.0, atol=1e-12)
    np.testing.assert_allclose(res.lams[:, :nx], lam_dyn, atol=1e-7)
    np.testing.assert_allclose(res.lamT, lamT, atol=1e-7)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_active_box_matches_the_kkt_solution_of_its_active_set(seed, variant):
    data = random_lq(seed=seed)
    _, us_free, *_ = solve_lq_kkt(data)
    lo, up = -0.6 * np.max(np.abs(us_free), axis=0), 0.5 * np.max(np.abs(us_free), axis=0)
    ocp = lq_ocp(data, (lo, up))
    res = _solve(ocp, variant)
    assert res.status == "converged"
    nu = data.B.shape[1]
    gap = 1e-7  # |u − bound| below this counts as active (the solve meets the box to tol_primal = 1e-11)
    at_up, at_lo = np.abs(res.us - up) < gap, np.abs(res.us - lo) < gap
    assert at_up.any() and at_lo.any()  # the test exercises both sides
    fixed = [(t, i, float(up[i] if at_up[t, i] else lo[i])) for t in range(data.N) for i in range(nu)
             if at_up[t, i] or at_lo[t, i]]
    xs, us, lam_dyn, _, lamT, lam_fixed = solve_lq_kkt(data, fixed)
    np.testing.assert_allclose(res.xs, xs, atol=1e-8)
    np.testing.assert_allclose(res.us, us, atol=1e-8)
    # dual feasibility: λ ≥ 0 at an upper bound, ≤ 0 at a lower bound, equal to the KKT system's
    lam_box = np.array([res.lams[t, ocp.nc - nu + i] for t, i, _ in fixed])
    np.testing.assert_allclose(lam_box, lam_fixed, atol=1e-7)
    signs = np.array([1.0 if at_up[t, i] else -1.0 for t, i, _ in fixed])
    assert (signs * lam_fixed > 1e-6).all(), "an active bound with a multiplier of the wrong sign or zero"
    # primal feasibility of the others, strictly; their multipliers vanish (complementarity)
    free = ~(at_up | at_lo)
    assert ((us[free] > np.broadcast_to(lo, us.shape)[free] + gap)
            & (us[free] < np.broadcast_to(up, us.shape)[free] - gap)).all()
    np.testing.assert_allclose(res.lams[:, -nu:][free], 0.0, atol=1e-10)
    np.testing.assert_allclose(res.lamT, lamT, atol=1e-7)
    np.testing.assert_allclose(res.lams[:, :data.A.shape[0]], lam_dyn, atol=1e-7)


def test_backends_give_the_same_iterates_with_boxes():
    data = random_lq(seed=3)
    _, us_free, *_ = solve_lq_kkt(data)
    b = 0.5 * np.max(np.abs(us_free))
    ocp = lq_ocp(data, (-b, b))
    xs = np.tile(ocp.x0, (ocp.N + 1, 1))
    runs = [iddp.solve(ocp, xs, np.zeros((ocp.N, ocp.nu)), {**OPTIONS, "backend": be}) for be in ("numpy", "numba")]
    assert runs[0].iterations == runs[1].iterations
    np.testing.assert_allclose(runs[0].us, runs[1].us, atol=1e-10)


def test_inactive_rows_keep_their_shift_below_the_ulp_of_b():
    """On a row inside the box, ``b − Π(b + s) = −s`` exactly, also when ``s`` is below the ulp of ``b``
    (b = 3.11, λᵏ = 1.38e-8, μ = 10⁸: s = 1.38e-16 < ulp(3.11) = 4.4e-16, and ``b − (b + s)`` is 0)."""
    class _Ocp:
        inequality_rows = slice(0, 2)
        stage_lower, stage_upper = np.array([[-3.2, -1.0]]), np.array([[3.2, 1.0]])

    boxes = BoxRows(_Ocp())
    b, lam_k, mu = np.array([[3.110492784147014, 1.5]]), np.array([[1.38e-8, 2.0]]), 1e8
    c = boxes.shifted(b, lam_k, mu)
    assert c[0, 0] == -lam_k[0, 0] / mu != 0.0  # inside: −λᵏ/μ, not the rounded 0
    assert c[0, 1] == b[0, 1] - 1.0  # outside (above): b − upper
    assert boxes.natural(b, lam_k)[0, 0] == -lam_k[0, 0]


def _model_value(ocp, xs, us, dxs, dus, mu):
    """The model the backward pass minimizes at λ = λᵏ = 0, ρ = 0, exact for an LQ problem: the cost, μ/2‖c‖²
    of the equality rows and μ/2 dist²(b, box) of the box rows at ``(x + δx, u + δu)``."""
    v = ocp.values(xs + dxs, us + dus)
    sl = ocp.inequality_rows
    b = v.c[:, sl]
    dist = b - np.clip(b, ocp.stage_lower, ocp.stage_upper)
    return (v.total_cost + 0.5 * mu * (np.sum(v.c[:, :sl.start] ** 2) + np.sum(v.cT ** 2) + np.sum(dist ** 2)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_predicted_pieces_give_the_minimizer_of_the_piecewise_model(seed):
    """From the start of an LQ problem whose unconstrained step overshoots its control box, the backward pass
    on the pieces of the predicted point (`refine_box_pieces`) ends at a fixed point: the pieces of
    ``z + Bδ`` are those it used, and δ is a stationary point (zero central differences in random
    directions) of the convex piecewise-quadratic model, hence its minimizer; the first step, on the pieces
    at δ = 0, is not (the test discriminates)."""
    data = random_lq(seed=seed)
    _, us_free, *_ = solve_lq_kkt(data)
    bound = 0.4 * np.max(np.abs(us_free), axis=0)
    ocp = lq_ocp(data, (-bound, bound))
    opt = iddp.IDDPOptions.from_dict({"box_model": "predicted"})
    be = iddp.CompiledBackend(ocp, opt)
    be.rows = iddp.RowMap()
    N, nc, nT, mu = ocp.N, ocp.nc, ocp.nT, 10.0
    xs, us = np.tile(ocp.x0, (N + 1, 1)), np.zeros((N, ocp.nu))
    lams, lamT = np.zeros((N, nc)), np.zeros(nT)
    d = be.derivatives(xs, us, lams, lamT)
    boxes = BoxRows(ocp)
    sl = boxes.rows
    b = d.c[:, sl].copy()
    pieces = PredictedPieces(boxes, d, b, lams[:, sl], mu)
    boxes.linearize(d, b, lams[:, sl], mu)
    model = replace(d, c=d.c.copy(), Cx=d.Cx.copy(), Cu=d.Cu.copy(), Cy=d.Cy.copy())
    bargs = (lams, lams, lamT, lamT, mu, 0.0)
    dx0 = np.zeros(ocp.space.ndx)
    bp = be.backward(d, *bargs)
    first = be.rollout(bp, dx0)
    bp2, step, used = iddp.refine_box_pieces(be, pieces, model, bp, first, dx0, 50, bargs)
    assert bp2 is not bp, "the first step crosses no bound: the test would not exercise the pieces"
    assert pieces.same(pieces.predicted(step[0], step[1]), used)

    rng = np.random.default_rng(seed)
    scale = max(1.0, abs(_model_value(ocp, xs, us, step[0], step[1], mu)))

    def worst_slope(dxs, dus, eps=1e-6):
        out = 0.0
        for _ in range(10):
            rx, ru = rng.standard_normal(dxs.shape), rng.standard_normal(dus.shape)
            rx[0] = 0.0  # x_0 is fixed
            up = _model_value(ocp, xs, us, dxs + eps * rx, dus + eps * ru, mu)
            dn = _model_value(ocp, xs, us, dxs - eps * rx, dus - eps * ru, mu)
            out = max(out, abs(up - dn) / (2 * eps))
        return out

    # round-off of the central difference: ~ulp(model) / eps ≈ 1e-16 · scale / 1e-6
    assert worst_slope(step[0], step[1]) <= 1e-8 * scale
    assert worst_slope(first[0], first[1]) > 1e-3


@pytest.mark.parametrize("key, value", [("box_model", "active"), ("box_model_passes", 0)])
def test_bad_box_model_options_name_their_key(key, value):
    with pytest.raises(ValueError, match=f"solver.{key}"):
        iddp.IDDPOptions.from_dict({key: value}).validate()
