"""Aggregates over run records: pure functions of the collected DataFrame (`runners.reporting.collect`).

* `success_rate` — fraction of runs with ``success`` per group.
* `shifted_geometric_mean` — ``exp(mean(log(x + s))) − s``, the usual benchmark mean that neither
  a few huge nor a few tiny values dominate (Mittelmann; qpbenchmark).
* `summary` — per group: runs, successes, errors, success rate, converged runs and the median of
  their iterations (failures counted apart, never at a made-up iteration count), shifted geometric
  means of iterations and wall time with **failed runs counted at the limit** (``iter_limit``
  iterations, ``time_limit`` seconds), so a solver does not look fast by failing fast.
* `performance_profile` — Dolan–Moré: for each instance, the ratio of a group's metric to the best
  group's on that instance (∞ when the group failed), and the fraction of instances with ratio ≤ τ.
* `convergence_profile` — fraction of a group's runs solved within k iterations (or seconds).

No I/O, no plotting: `runners.reporting.tables`, `runners.reporting.figures` and `runners.reporting.report` use these.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

#: a method = (solver, integrator) on a problem
DEFAULT_GROUP = ("problem", "solver", "integrator")
#: an instance of a benchmark: what every method is run on
DEFAULT_INSTANCE = ("problem", "dt", "seed")
#: the paper's iteration budget (§IV: "a maximum number of iterations of 500")
ITER_LIMIT = 500
SHIFT_ITERATIONS = 10.0
SHIFT_TIME_S = 1.0
#: the time solvers are compared by: each plug-in's own timing of its solve call (no transcription,
#: no code loading; ``wall_time_s`` has those too)
SOLVE_TIME = "solve_time_s"


def shifted_geometric_mean(values, shift: float) -> float:
    """``exp(mean(log(x + shift))) − shift`` over the finite values; NaN when there are none."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if shift <= 0:
        raise ValueError(f"shift must be > 0, got {shift}")
    if x.size == 0:
        return float("nan")
    if np.any(x < 0):
        raise ValueError("shifted geometric mean of negative values")
    return float(np.exp(np.mean(np.log(x + shift))) - shift)


def _groups(df: pd.DataFrame, by: Sequence[str]):
    return df.groupby(list(by), sort=True, dropna=False)


def success_rate(df: pd.DataFrame, by: Sequence[str] = DEFAULT_GROUP) -> pd.DataFrame:
    """Columns ``*by, n_runs, n_success, success_rate``, sorted by ``by``."""
    out = _groups(df, by)["success"].agg(n_runs="size", n_success="sum").reset_index()
    out["n_success"] = out["n_success"].astype(int)
    out["success_rate"] = out["n_success"] / out["n_runs"]
    return out


def at_limit(df: pd.DataFrame, column: str, limit: float, solved: str = "success") -> pd.Series:
    """``column`` with every failed run (``solved`` false) replaced by ``max(limit, value)``."""
    values = df[column].astype(float)
    failed = ~df[solved].astype(bool)
    return values.where(~failed, np.fmax(values.fillna(limit), limit))


def summary(df: pd.DataFrame, by: Sequence[str] = DEFAULT_GROUP, *, iter_limit: float = ITER_LIMIT,
            time_limit: float | None = None, shift_iterations: float = SHIFT_ITERATIONS,
            shift_time_s: float = SHIFT_TIME_S, time_column: str = SOLVE_TIME,
            solved: str = "success") -> pd.DataFrame:
    """Per group: ``n_runs, n_success, n_failed, n_error, success_rate``, ``n_converged``,
    ``n_not_converged``, ``median_iterations`` (over the runs whose solver converged only: a failure
    is counted, not given an iteration count), ``sgm_iterations, sgm_time_s``, ``median_time_s``
    (the measured times of all runs, failures as they are) and ``median_wall_time_s`` (the whole
    plug-in call: transcription, code loading and solve).

    Times are ``time_column``: by default each solver's own timing of its solve, the number to
    compare solvers by. In the shifted geometric means a run that is not ``solved`` (``"success"``:
    the strict score; ``"solver_converged"``: the paper's criterion, so that a converged penalty run
    counts at its real iteration count) counts ``iter_limit`` iterations and ``time_limit`` seconds
    (default: the longest time of any run in ``df``, i.e. the slowest observed solve), or its own
    value if larger.
    """
    times = df[time_column].astype(float)
    if time_limit is None:
        time_limit = float(np.nanmax(times)) if times.notna().any() else 0.0
    work = df.assign(_t=times)
    work = work.assign(_iters=at_limit(work, "iterations", iter_limit, solved),
                       _time=at_limit(work, "_t", time_limit, solved))
    rows = []
    for key, g in _groups(work, by):
        key = key if isinstance(key, tuple) else (key,)
        n, k = len(g), int(g["success"].sum())
        conv = g["solver_converged"].astype(bool)
        its = g.loc[conv, "iterations"].astype(float)
        wall = g["wall_time_s"].astype(float) if "wall_time_s" in g else pd.Series(np.nan, index=g.index)
        rows.append({**dict(zip(by, key)), "n_runs": n, "n_success": k, "n_failed": n - k,
                     "n_error": int((g["status"] == "error").sum()), "success_rate": k / n,
                     "n_converged": int(conv.sum()), "n_not_converged": int((~conv).sum()),
                     "median_iterations": float(its.median()) if len(its) else float("nan"),
                     "sgm_iterations": shifted_geometric_mean(g["_iters"], shift_iterations),
                     "sgm_time_s": shifted_geometric_mean(g["_time"], shift_time_s),
                     "median_time_s": float(g["_t"].median()), "median_wall_time_s": float(wall.median())})
    cols = [*by, "n_runs", "n_success", "n_failed", "n_error", "success_rate", "n_converged", "n_not_converged",
            "median_iterations", "sgm_iterations", "sgm_time_s", "median_time_s", "median_wall_time_s"]
    return pd.DataFrame(rows, columns=cols)


def performance_ratios(df: pd.DataFrame, metric: str = SOLVE_TIME, by: Sequence[str] = DEFAULT_GROUP,
                       instance: Sequence[str] = DEFAULT_INSTANCE) -> pd.DataFrame:
    """Columns ``*instance, *by, ratio``: a solved run's ``metric`` over the best solved run of the
    same instance (≥ 1); ∞ for a failed run or an instance nobody solved."""
    cols = list(dict.fromkeys([*instance, *by]))
    work = df[cols + ["success", metric]].copy()
    # a metric of 0 (solved at the initial guess in 0 iterations) counts as 1 iteration / 1 ns,
    # so ratios stay finite
    floor = 1.0 if metric == "iterations" else 1e-9
    value = np.fmax(work[metric].astype(float), floor).where(work["success"].astype(bool))
    best = value.groupby([work[c] for c in instance], dropna=False).transform("min")
    work["ratio"] = (value / best).fillna(np.inf)
    return work[cols + ["ratio"]].reset_index(drop=True)


def performance_profile(df: pd.DataFrame, metric: str = SOLVE_TIME, by: Sequence[str] = DEFAULT_GROUP,
                        instance: Sequence[str] = DEFAULT_INSTANCE, taus=None) -> pd.DataFrame:
    """Columns ``*by, tau, fraction``: fraction of the group's instances solved within τ × best."""
    ratios = performance_ratios(df, metric, by, instance)
    if taus is None:
        finite = ratios["ratio"][np.isfinite(ratios["ratio"])]
        top = max(float(finite.max()) if len(finite) else 1.0, 1.0)
        taus = np.unique(np.concatenate([[1.0], np.sort(finite.to_numpy()), [top * 1.05]]))
    taus = np.asarray(taus, dtype=float)
    return _fractions_within(ratios, by, "ratio", taus, "tau")


def _fractions_within(df: pd.DataFrame, by: Sequence[str], column: str, grid: np.ndarray, name: str) -> pd.DataFrame:
    """Columns ``*by, name, fraction``: per group, the fraction of rows with ``column`` ≤ each grid value."""
    rows = []
    for key, g in _groups(df, by):
        key = key if isinstance(key, tuple) else (key,)
        v = np.sort(g[column].to_numpy())
        frac = np.searchsorted(v, grid, side="right") / len(v)
        rows += [{**dict(zip(by, key)), name: x, "fraction": f} for x, f in zip(grid, frac)]
    return pd.DataFrame(rows, columns=[*by, name, "fraction"])


def convergence_profile(df: pd.DataFrame, by: Sequence[str] = DEFAULT_GROUP, metric: str = "iterations",
                        budget=None) -> pd.DataFrame:
    """Columns ``*by, budget, fraction``: fraction of the group's runs that succeeded with ``metric`` ≤
    budget (iterations by default). ``budget`` defaults to 0 … the largest solved value."""
    solved = df["success"].astype(bool)
    values = df[metric].astype(float)
    if budget is None:
        top = float(values[solved].max()) if solved.any() else 1.0
        budget = np.arange(0, int(np.ceil(top)) + 2) if metric == "iterations" else np.linspace(0, top * 1.05, 200)
    budget = np.asarray(budget, dtype=float)
    work = df.assign(_v=values.where(solved, np.inf))
    return _fractions_within(work, by, "_v", budget, "budget")
