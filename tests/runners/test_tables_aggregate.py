"""runners.reporting.aggregate: success rates, shifted geometric means (failures at the limit), profiles."""
import math

import numpy as np
import pandas as pd
import pytest

from runners.reporting import aggregate


def runs(rows):
    """rows: (solver, dt, seed, success, iterations, solve time[, solver converged]); the wall time adds
    10 s of building; the solver converged when it succeeded unless said otherwise"""
    out = []
    for s, dt, seed, ok, it, w, *conv in rows:
        conv = conv[0] if conv else ok
        out.append({"problem": "p", "solver": s, "integrator": "euler", "dt": dt, "seed": seed, "success": ok,
                    "solver_converged": conv, "status": "converged" if conv else "max_iter", "iterations": it,
                    "solve_time_s": w, "wall_time_s": w + 10.0})
    return pd.DataFrame(out)


def test_shifted_geometric_mean():
    assert aggregate.shifted_geometric_mean([10, 10, 10], 10) == pytest.approx(10)
    # (x + 1) = 1, 4, 16 -> geometric mean 4 -> 3
    assert aggregate.shifted_geometric_mean([0, 3, 15], 1) == pytest.approx(3)
    assert aggregate.shifted_geometric_mean([1, np.nan, 1], 1) == pytest.approx(1)
    assert math.isnan(aggregate.shifted_geometric_mean([], 1))
    with pytest.raises(ValueError):
        aggregate.shifted_geometric_mean([1], 0)


def test_summary_counts_failures_at_the_limit():
    df = runs([("a", 0.1, 0, True, 10, 1.0), ("a", 0.1, 1, False, 3, 0.5),
               ("b", 0.1, 0, True, 20, 2.0), ("b", 0.1, 1, True, 20, 2.0)])
    s = aggregate.summary(df, by=("solver",), iter_limit=100, time_limit=4.0, shift_iterations=1, shift_time_s=1)
    a, b = s.set_index("solver").loc["a"], s.set_index("solver").loc["b"]
    assert (a.n_runs, a.n_success, a.n_failed, a.success_rate) == (2, 1, 1, 0.5)
    assert a.sgm_iterations == pytest.approx(math.sqrt(11 * 101) - 1)  # the failure counts 100, not 3
    assert a.sgm_time_s == pytest.approx(math.sqrt(2 * 5) - 1)
    assert b.sgm_iterations == pytest.approx(20)
    assert a.median_time_s == pytest.approx(0.75)  # measured times, the failure as it ran
    assert a.median_wall_time_s == pytest.approx(10.75)
    # by wall time instead: the same means of other numbers
    w = aggregate.summary(df, by=("solver",), time_limit=14.0, shift_time_s=1, time_column="wall_time_s")
    assert w.set_index("solver").loc["a", "sgm_time_s"] == pytest.approx(math.sqrt(12 * 15) - 1)
    # default time limit: the slowest observed run (2.0 s)
    s2 = aggregate.summary(df, by=("solver",), shift_time_s=1).set_index("solver")
    assert s2.loc["a", "sgm_time_s"] == pytest.approx(math.sqrt(2 * 3) - 1)
    assert list(aggregate.success_rate(df, by=("solver",))["success_rate"]) == [0.5, 1.0]


def test_summary_median_iterations_of_converged_runs_failures_apart():
    """A penalty solver that converged in 40 iterations without meeting the constraints (strict failure)
    shows 40, not the limit; a run that hit the limit is a count, not an iteration number."""
    df = runs([("croco", 0.1, 0, False, 40, 1.0, True), ("croco", 0.1, 1, False, 44, 1.0, True),
               ("croco", 0.1, 2, False, 500, 9.0, False),
               ("iddp", 0.1, 0, True, 20, 1.0), ("iddp", 0.1, 1, True, 30, 1.0), ("iddp", 0.1, 2, True, 31, 1.0)])
    s = aggregate.summary(df, by=("solver",), iter_limit=500, shift_iterations=1).set_index("solver")
    c = s.loc["croco"]
    assert (c.n_converged, c.n_not_converged, c.n_success, c.median_iterations) == (2, 1, 0, 42.0)
    assert s.loc["iddp", "median_iterations"] == 30.0 and s.loc["iddp", "n_not_converged"] == 0
    # strict scoring: every croco run at the limit; the paper's: the converged ones at their real count
    assert c.sgm_iterations == pytest.approx(500)
    conv = aggregate.summary(df, by=("solver",), iter_limit=500, shift_iterations=1, solved="solver_converged")
    assert conv.set_index("solver").loc["croco", "sgm_iterations"] == pytest.approx((41 * 45 * 501) ** (1 / 3) - 1)
    none = aggregate.summary(df[df["solver"] == "croco"].assign(solver_converged=False), by=("solver",))
    assert math.isnan(none.loc[0, "median_iterations"]) and none.loc[0, "n_not_converged"] == 3


def test_performance_profile():
    # instance 0: a 1 s, b 2 s; instance 1: a fails, b 1 s; instance 2: a 3 s, b 1 s
    df = runs([("a", 0.1, 0, True, 5, 1.0), ("b", 0.1, 0, True, 5, 2.0),
               ("a", 0.1, 1, False, 9, 0.1), ("b", 0.1, 1, True, 5, 1.0),
               ("a", 0.1, 2, True, 5, 3.0), ("b", 0.1, 2, True, 5, 1.0)])
    r = aggregate.performance_ratios(df, by=("solver",), instance=("dt", "seed"))
    r = r.set_index(["solver", "seed"])["ratio"]
    assert r[("a", 0)] == 1 and r[("b", 0)] == 2 and np.isinf(r[("a", 1)]) and r[("a", 2)] == 3
    p = aggregate.performance_profile(df, by=("solver",), instance=("dt", "seed"), taus=[1, 2, 3, 10])
    frac = p.pivot(index="tau", columns="solver", values="fraction")
    assert list(frac["a"]) == pytest.approx([1 / 3, 1 / 3, 2 / 3, 2 / 3])
    assert list(frac["b"]) == pytest.approx([2 / 3, 1, 1, 1])


def test_convergence_profile():
    df = runs([("a", 0.1, 0, True, 5, 1.0), ("a", 0.1, 1, True, 12, 1.0), ("a", 0.1, 2, False, 500, 1.0),
               ("a", 0.1, 3, True, 0, 1.0)])
    c = aggregate.convergence_profile(df, by=("solver",), budget=[0, 4, 5, 12, 1000])
    assert list(c["fraction"]) == [0.25, 0.25, 0.5, 0.75, 0.75]
