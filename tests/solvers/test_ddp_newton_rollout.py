"""The compiled Newton rollout of our DDP (solvers/ddp_newton_rollout.py) against the Python one
(solvers/ddp_rollout.py:NewtonRollout), and the NumPy BLAS/LAPACK calls it is built from
(solvers/numpy_blas.py) against NumPy.

Both rollouts are meant to perform the same floating-point operations in the same order, so the
comparisons are exact: a difference in the last bit is a different solver (its iterates drift apart
over a few hundred iterations), not round-off to be tolerated.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from integrators.variational import VariationalIntegrator
from problems import ur5_waypoints
from problems.dynamics_solve import StageNewton
from problems.spec import initial_guess, transcribe
from solvers import ddp, ddp_newton_rollout, numpy_blas
from solvers.ddp_rollout import NewtonRollout, make_rollout

pytestmark = pytest.mark.skipif(numpy_blas.available() is not None, reason=str(numpy_blas.available()))

DT, W_G = 0.1, 600.0


@lru_cache(maxsize=None)
def compiled_setup(seed: int = 0):
    spec = ur5_waypoints.build(seed=seed)
    ocp = transcribe(spec, VariationalIntegrator(), DT, hard_as_penalty=True, penalty_weight=W_G, compile=True)
    return spec, ocp, ddp.ResidualGaussNewton(spec, ocp, DT, W_G)


def test_numpy_blas_calls_are_numpys():
    gemv, dot, gelsd = numpy_blas.addresses()
    rng = np.random.default_rng(0)
    for m, n in ((12, 12), (6, 12), (12, 6), (7, 7), (30, 30)):
        work, iwork = numpy_blas.gelsd_workspace(m, n)
        scratch = (np.empty(m * n), np.empty(max(m, n)), np.empty(min(m, n)), work, iwork, np.empty(8, np.int64),
                   np.empty(1))
        for k in range(40):
            # columns scaled over 8 orders of magnitude; every third matrix rank-deficient (lstsq's minimum norm)
            J = rng.standard_normal((m, n)) * np.exp(rng.uniform(-9, 9, (1, n)))
            if k % 3 == 0:
                J[:, -1] = J[:, 0]
            b, x = rng.standard_normal(m), rng.standard_normal(n)
            out, y = np.empty(n), np.empty(m)
            assert numpy_blas.lstsq(gelsd, J.ravel(order="F"), m, n, b, out, *scratch) == 0
            np.testing.assert_array_equal(out, np.linalg.lstsq(J, b, rcond=None)[0])
            numpy_blas.gemv(gemv, np.ascontiguousarray(J), x, y)
            np.testing.assert_array_equal(y, J @ x)
            assert numpy_blas.dot(dot, b, b) == float(b @ b)


def rollout_inputs(ocp, spec, seed: int, gap_scale: float, prediction_offset: float):
    """A DDP forward-pass call: the guess, a feedback policy, gaps and a linearization (NumPy layout)."""
    rng = np.random.default_rng(seed)
    N, ndx, nu = ocp.N, ocp.space.ndx, ocp.nu
    xs, us = initial_guess(spec, ocp)
    xs = xs + 0.01 * rng.standard_normal(xs.shape)
    lin = ddp.linearize(ocp, xs, us, None)
    gaps = gap_scale * lin.fs
    lin.fs = lin.fs + prediction_offset  # a linear prediction of x_{t+1} that far off (the gaps stay the iterate's)
    ak = 0.05 * rng.standard_normal((N, nu))
    K = 0.05 * rng.standard_normal((N, nu, ndx))
    return xs, us, gaps, ak, K, lin


@pytest.mark.parametrize("case", ["gaps", "closed", "no_linearization", "poor_prediction", "fails"])
def test_compiled_rollout_gives_the_python_rollouts_trial_points(case):
    spec, ocp, _ = compiled_setup()
    max_iter = {"poor_prediction": 4, "fails": 0}.get(case, 50)
    stepper = StageNewton(ocp, tol=1e-10, max_iter=max_iter)
    compiled = make_rollout(stepper, ocp.space, ocp.N, compiled_newton=True)
    assert isinstance(compiled, ddp_newton_rollout.CompiledNewtonRollout), ddp_newton_rollout.unsupported(stepper)
    python = NewtonRollout(stepper, ocp.space, ocp.N)
    xs, us, gaps, ak, K, lin = rollout_inputs(ocp, spec, seed=3, gap_scale=0.0 if case == "closed" else -0.5,
                                              prediction_offset=2.0 if case == "poor_prediction" else 0.0)
    lin_arg = None if case == "no_linearization" else lin
    retries, step = [], stepper.step
    stepper.step = lambda t, x, u, y0=None: (retries.append(t) if y0 is None else None) or step(t, x, u, y0=y0)
    ref = python(ocp.x0, xs, us, gaps, ak, K, lin_arg)
    if case == "poor_prediction":  # every stage's Newton solve fails from the prediction, then succeeds from q ⊕ dt·v
        assert retries == list(range(ocp.N))
    got = compiled(ocp.x0, xs, us, gaps, ak, K, lin_arg)
    assert got[2] == ref[2] == (1 if case == "fails" else 0)
    if case != "fails":
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])
    if case == "closed":  # no gaps kept: the trial points solve every stage's dynamics rows to the Newton tolerance
        c = ocp.values(got[0], got[1]).c[:, :ocp.n_dynamics]
        assert np.max(np.abs(c)) <= 1e-10


def test_ddp_takes_the_same_iterates_with_either_rollout(monkeypatch):
    spec, ocp, gn = compiled_setup(1)
    stepper = ddp.DDP().dynamics(ocp)
    xs0, us0 = initial_guess(spec, ocp)
    fast = ddp.solve(ocp, xs0, us0, stepper, {"max_iter": 60}, gn=gn)
    import solvers.ddp as ddp_module

    python_rollout = lambda *a, **k: make_rollout(*a, **{**k, "compiled_newton": False})  # noqa: E731
    monkeypatch.setattr(ddp_module, "make_rollout", python_rollout)
    slow = ddp.solve(ocp, xs0, us0, stepper, {"max_iter": 60}, gn=gn)
    assert len(fast.trace) >= 20 and fast.status == slow.status
    for key in fast.trace[0]:
        np.testing.assert_array_equal([e[key] for e in fast.trace], [e[key] for e in slow.trace], err_msg=key)
    np.testing.assert_array_equal(fast.xs, slow.xs)
    np.testing.assert_array_equal(fast.us, slow.us)
