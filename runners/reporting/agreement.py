"""This machine's runs against the committed reference runs (``results/reference/``).

A run is paired with the reference run of the same configuration (``config_key``: the resolved
config without code version or package versions). Per method × Δt the section counts the pairs
whose status is the same, whose iteration count is the same, and whose task cost agrees to
``COST_RTOL`` (relative, floored at 1 in absolute value). Iterates of a Newton-type solver are
reproducible across machines only up to round-off growth, so "same iterations" is the strict
reading and "same cost" the one a researcher usually needs.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import pandas as pd

from runners.reporting import tables

#: relative agreement of the task cost that counts as "the same" (floored at |cost| = 1)
COST_RTOL = 1e-8


def _same_cost(a: float, b: float) -> bool:
    if a is None or b is None or (isinstance(a, float) and math.isnan(a)) or (isinstance(b, float) and math.isnan(b)):
        return False
    return abs(float(a) - float(b)) <= COST_RTOL * max(1.0, abs(float(b)))


def compare(df: pd.DataFrame, ref: pd.DataFrame,
            methods: Sequence[tables.Method] = (*tables.PAPER_METHODS, *tables.PEER_METHODS)) -> pd.DataFrame:
    """One row per method × Δt with paired runs: ``n, same_status, same_iterations, same_cost``."""
    mine = tables.protocol_runs(df, methods)
    theirs = tables.protocol_runs(ref, methods).set_index("config_key")
    rows = []
    for (method, dt), g in mine.groupby(["method", "dt"], sort=False):
        pairs = [(r, theirs.loc[r.config_key]) for r in g.itertuples() if r.config_key in theirs.index]
        if not pairs:
            continue
        rows.append(dict(method=method, dt=float(dt), n=len(pairs),
                         same_status=sum(a.status == b["status"] for a, b in pairs),
                         same_iterations=sum(int(a.iterations) == int(b["iterations"]) for a, b in pairs),
                         same_cost=sum(_same_cost(a.cost, b["cost"]) for a, b in pairs)))
    order = {m.name: i for i, m in enumerate(methods)}
    return pd.DataFrame(rows, columns=["method", "dt", "n", "same_status", "same_iterations", "same_cost"]) \
        .sort_values(["method", "dt"], key=lambda s: s.map(order) if s.name == "method" else s).reset_index(drop=True)


def section(df: pd.DataFrame, ref: pd.DataFrame) -> list[str]:
    """The report section "This machine vs the reference runs" (empty when nothing pairs)."""
    t = compare(df, ref)
    if t.empty:
        return []
    labels = {m.name: f"{m.label} / {m.integrator_label}" for m in (*tables.PAPER_METHODS, *tables.PEER_METHODS)}
    lines = ["## This machine vs the reference runs", "",
             f"Runs paired with the committed reference run of the same configuration (`results/reference/`): same "
             f"status, same iteration count, same task cost to {COST_RTOL:g} (relative). Fewer than all pairs agreeing "
             "means this machine's arithmetic (CPU, BLAS kernels, package versions) took the iterates elsewhere.", "",
             "| method | Δt | pairs | same status | same iterations | same cost |", "|---|---|---:|---:|---:|---:|"]
    for r in t.itertuples():
        lines.append(f"| {labels.get(r.method, r.method)} | {tables.dt_label(r.dt)} | {r.n} | {r.same_status}/{r.n} | "
                     f"{r.same_iterations}/{r.n} | {r.same_cost}/{r.n} |")
    return lines + [""]
