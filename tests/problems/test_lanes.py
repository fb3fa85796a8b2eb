"""`problems.lanes`: one call evaluating a one-stage function on n stages, four per vector operation.

Each lane runs the scalar algorithm's IEEE operations in its order (no contraction, transcendental functions
from the C library lane by lane), so the outputs must equal CasADi's virtual machine's bit for bit, for every
operation the generator writes, at any stage count (a last partial group included), and a compiled IDDP loop
running it must take the iterates of the one calling the scalar library stage by stage."""
import ctypes

import casadi as ca
import numpy as np
import pytest

from problems import lanes
from problems.ocp import forget_one_stage_functions


def _every_operation() -> ca.Function:
    """An SX function using every operation the generator writes, on values where each branch is taken."""
    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2)
    a, b, c = x[0], x[1], x[2]
    p, q = y[0], y[1]
    outs = [a + b, a - b, a * b, a / q, -a, 2 * a, a * a, b ** 2, 1 / q, ca.sin(a), ca.cos(b), ca.tan(a),
            ca.sqrt(q * q + 1), ca.exp(a), ca.log(q * q + 1), ca.fabs(b), ca.tanh(a), ca.asin(ca.sin(a) / 2),
            ca.acos(ca.cos(b) / 2), ca.atan(a), ca.floor(b), ca.ceil(b), ca.sinh(a), ca.cosh(b), ca.atan2(a, b),
            ca.power(q * q + 1, a), ca.fmin(a, b), ca.fmax(a, b),
            ca.if_else(a > b, p, q), ca.if_else(c, a * p, b), a < b, a <= b, a == c, a != c, ca.logic_not(c),
            ca.logic_and(a > 0, b > 0), ca.logic_or(a > 0, c), a + 0.5, a * np.inf, p * 1e300 * 1e10,
            (a + 1e16) - 1e16, (a * b + p) - a * b]  # the last two: a reassociation (fast-math) changes them
    f = ca.Function("every_op", [x, y], [ca.vertcat(*outs[:20]), ca.vertcat(*outs[20:])])
    assert lanes.unsupported_operation(f) is None
    assert {lanes._OPS[f.instruction_id(k)] for k in range(f.n_instructions())} == lanes.SUPPORTED  # all of them
    return f


def _call_lanes(lib, fn: ca.Function, inputs: list[np.ndarray], fill: float = 0.0) -> list[np.ndarray]:
    """The lanes function on outputs filled with ``fill`` (its contract: +0.0, where it stores no constant zero)."""
    n = inputs[0].shape[0]
    outs = [np.full((n, fn.nnz_out(j)), fill) for j in range(fn.n_out())]
    f = getattr(ctypes.CDLL(str(lib)), lanes.symbol(fn))
    f.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
    argp = (ctypes.c_void_p * len(inputs))(*[a.ctypes.data for a in inputs])
    resp = (ctypes.c_void_p * len(outs))(*[o.ctypes.data for o in outs])
    w = np.zeros(lanes.work_size(fn))
    assert f(argp, resp, None, w.ctypes.data, n) == 0
    return outs


def _same(a, b):
    return np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("n", [1, 3, 4, 9])
def test_lanes_equal_the_virtual_machine_bit_for_bit(tmp_path, n):
    fn = _every_operation()
    lib = lanes.built_library(fn, tmp_path)
    rng = np.random.default_rng(n)
    x = rng.normal(size=(n, 3)) * 2
    x[::2, 2] = 0.0  # the if_else / not / and / or branches on an exact zero
    x[1::3, 0] = x[1::3, 1]  # ties for the comparisons
    y = rng.normal(size=(n, 2))
    got = _call_lanes(lib, fn, [x, y])
    for s in range(n):
        want = fn(x[s], y[s])
        for j, w in enumerate(want):
            assert _same(got[j][s], np.asarray(w).ravel()), (s, j)


def test_constant_zero_outputs_are_not_stored(tmp_path):
    """A densified sparse output's structural zeros and expressions CasADi folds to the constant 0 are the entries
    the lanes function leaves alone (`constant_zeros`: NaN-filled outputs keep NaN exactly there); a value that is
    zero at some inputs only is stored. On +0.0-filled outputs every entry equals the virtual machine's, signs
    included."""
    x = ca.SX.sym("x", 3)
    sparse = ca.SX(3, 3)
    sparse[0, 0], sparse[2, 1] = x[0] * x[1], ca.sin(x[2])
    outs = [ca.densify(sparse), ca.vertcat(x[0] * 0, ca.SX(-0.0), x[1] - x[1], x[0] * x[2],
                                           ca.if_else(x[0] > 100, x[1], 0)), ca.SX(0.0)]
    fn = ca.Function("zeros_out", [x], outs)
    masks = lanes.constant_zeros(fn)
    structural = np.ravel(np.array(ca.DM(sparse.sparsity(), 1)), order="F") == 0
    assert np.array_equal(masks[0], structural) and masks[0].sum() == 7
    assert masks[1].tolist() == [True, True, True, False, False] and masks[2].tolist() == [True]
    lib = lanes.built_library(fn, tmp_path)
    xs = np.random.default_rng(3).normal(size=(6, 3))
    xs[1, 1] = 0.0
    xs[2, 0] = 200.0  # the if_else's other branch
    nan_filled = _call_lanes(lib, fn, [xs], fill=np.nan)
    got = _call_lanes(lib, fn, [xs])
    for j, mask in enumerate(masks):
        assert np.array_equal(np.isnan(nan_filled[j]), np.broadcast_to(mask, nan_filled[j].shape)), j
        for s in range(xs.shape[0]):
            assert _same(got[j][s], np.asarray(fn(xs[s])[j]).ravel(order="F")), (j, s)


def test_an_unsupported_operation_has_no_lanes_form():
    x = ca.SX.sym("x")
    f = ca.Function("with_erf", [x], [ca.erf(x)])
    assert "ERF" in lanes.unsupported_operation(f)
    with pytest.raises(ValueError, match="no lanes form"):
        lanes.sources(f, "with_erf_lanes")


def test_compiled_loop_with_lanes_takes_the_stage_by_stage_iterates(tmp_path, monkeypatch):
    """The UR5 task (its stage derivatives are small: the lanes library is built with the scalar one) at N = 10,
    on one and two threads (blocks of 5 stages: a full group of four and a partial one), with and without lanes,
    and the Python loop with lanes (`problems/fused.py`)."""
    from runners.bench import plugin, problem

    spec = problem("ur5_waypoints", seed=3)
    integrator = plugin("integrator", "euler_inverse")
    runs = {}
    for use, threads, loop in ((False, 1, "compiled"), (True, 1, "compiled"), (True, 2, "compiled"),
                               (True, 1, "python")):
        monkeypatch.setenv(lanes.LANES_ENV, "1" if use else "0")
        forget_one_stage_functions()
        solver = plugin("solver", "iddp", {"compile": True, "cache_dir": str(tmp_path), "threads": threads,
                                           "max_iter": 8, "loop": loop})
        runs[use, threads, loop] = solver.solve_problem(spec, integrator, 0.1)
    forget_one_stage_functions()
    assert list(tmp_path.glob("stage_der_exact_lanes_*.so")), "the lanes library was not built"
    ref = runs[False, 1, "compiled"]
    assert ref.iterations >= 3
    for key in ((True, 1, "compiled"), (True, 2, "compiled"), (True, 1, "python")):
        r = runs[key]
        assert r.iterations == ref.iterations and r.status == ref.status
        np.testing.assert_array_equal(r.xs, ref.xs)
        np.testing.assert_array_equal(r.us, ref.us)
        for a, b in zip(r.trace, ref.trace):
            assert a["primal_residual"] == b["primal_residual"] and a["dual_residual"] == b["dual_residual"]


def test_a_large_functions_lanes_library_is_built_in_the_background(tmp_path, monkeypatch):
    """Above `LARGE_FUNCTION` operations the lanes library is not built on the caller's path: a detached process
    builds it (`python -m problems.lanes`), and once it has published, `published` returns it, verified."""
    from problems import codegen

    monkeypatch.setenv(codegen.BACKGROUND_ENV, "1")
    monkeypatch.setattr(codegen, "LARGE_FUNCTION", 10)
    fn = _every_operation()
    lib, inputs = lanes.stage_library(fn, tmp_path)
    assert lib is None and inputs is not None and lanes.published(inputs, tmp_path) is None
    codegen.wait_background_builds()
    lib = lanes.published(inputs, tmp_path)
    assert lib is not None and codegen.build_seconds(lib) > 0
    x, y = np.random.default_rng(7).normal(size=(5, 3)), np.random.default_rng(8).normal(size=(5, 2))
    got = _call_lanes(lib, fn, [x, y])
    for s in range(5):
        for j, w in enumerate(fn(x[s], y[s])):
            assert _same(got[j][s], np.asarray(w).ravel())
