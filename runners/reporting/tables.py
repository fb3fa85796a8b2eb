"""The paper's Tables I–III from the collected run records.

    python -m runners.reporting.tables [--runs results/runs.parquet] [--records results/records] [--out paper/tables]

writes ``paper/tables/table{1,2,3}.{md,tex,csv}`` (collecting the records into the parquet
first when it does not exist). Every table is a pure function of the DataFrame of
`runners.reporting.collect.load_records`: fixed row order (the paper's), fixed columns (Δt in ms),
fixed float formats, a title line. A cell with no run says ``not run``; a failed run says
``fail (<why>)``, never a blank.

* Table I — proportion of converged instances (mean of ``solver_converged``, the paper's criterion)
  per method × Δt over seeds 0–9; ``table1_success`` the same with the strict score (``success``:
  converged and every hard constraint met to the problem tolerance).
* Table II — task cost of seed 0 per method × Δt; a failure shows as ``fail (max_iter)``,
  ``fail (diverged)``, ``fail (error)`` or, for a solver that stopped on its own criterion
  with constraints violated beyond the problem's tolerance, ``fail (constraints 2.1e-03, cost 1.748)``.
* Table III — power residual ``Σ_k |ΔE_m,k/Δt − P_k|`` (the paper's "residual between dE_m/dt and
  the control power", §IV) ``mean (std)`` over the instances with a trajectory (failed runs included,
  as in the paper's 4.0e42 for Croco/Euler at 100 ms; error runs have none). The work–energy balance
  ``Σ_k |ΔE_m,k − W_k|`` (= Δt × the power residual) is ``table3(..., metric="energy_residual")``.

Only runs of the table's protocol enter a table: the ``protocol`` that ``configs/experiment/table1.yaml``
sweeps (`PROTOCOL`; a run named ``…-seed3[protocol=paper]``, `collect.protocol_of_name`). A run whose name
carries other overrides (``…-seed3[protocol=paper,solver.max_iter=3]``) was run with non-default options and is
left out (``--any-options`` keeps them); among repeated runs of a cell (several code versions) the newest is used.
"""
from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from omegaconf import OmegaConf

from runners import methods

from runners.reporting import collect
from runners.records import ROOT

#: Δt of the paper's tables [s] (columns)
DTS = (0.01, 0.02, 0.05, 0.1)
#: the paper's "10 fixed seeds"
SEEDS = tuple(range(10))
#: Table II's single instance
TABLE2_SEED = 0
PROBLEM = "ur5_waypoints"
NOT_RUN = "not run"
TABLES_DIR = ROOT / "paper" / "tables"
PUBLISHED_DIR = ROOT / "paper" / "published"


def table_protocol(experiment: Path = ROOT / "configs" / "experiment" / "table1.yaml") -> str:
    """The protocol of Tables I–IV: the one the table1 experiment sweeps (``regularized`` when it sets none)."""
    params = OmegaConf.load(experiment).hydra.sweeper.params
    return str(params.get("protocol", "regularized"))


#: the protocol (configs/protocol/) of Tables I–IV and of the report's grid: configs/experiment/table1.yaml
PROTOCOL = table_protocol()
#: the paper's rows, in the paper's order (configs/method/*.yaml with ``table_row.group: paper``)
PAPER_METHODS = methods.PAPER
#: peers on the same grid (not in the paper): extra rows of the report (``table_row.group: peer``); the suite's
#: feasible-rollout IDDP (solver=iddp_feasible) among them, beside the paper's rows (the default IDDP and §II's)
PEER_METHODS = methods.PEER
Method = methods.Method
load_methods = methods.load_methods


@dataclass
class Table:
    name: str
    title: str
    header: list[str]
    rows: list[list[str]]
    data: pd.DataFrame  # long format, one row per (method, dt): the numbers behind the cells
    notes: list[str] = field(default_factory=list)


# -- number formats ------------------------------------------------------------------------------------

def dt_label(dt: float) -> str:
    return f"{dt * 1000:g} ms"


def fmt_sig(x: float | None, digits: int = 3) -> str:
    """``digits`` significant digits: ``5.81``, ``10.9``, ``0.0123``, ``1234``; ``4.0e42`` outside
    [1e-2, 1e4)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "nan"
    x = float(x)
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == 0:
        return "0"
    e = math.floor(math.log10(abs(x)))
    if -2 <= e <= 3:
        return f"{x:.{max(0, digits - 1 - e)}f}"
    m = x / 10 ** e
    if round(abs(m), digits - 2) >= 10:  # 9.96e5 -> 1.0e6
        m, e = m / 10, e + 1
    return f"{m:.{digits - 2}f}e{e}"


def fmt_rate(r: float) -> str:
    return f"{r:.2f}"


def fmt_cost(c: float | None) -> str:
    return "nan" if c is None or not np.isfinite(c) else f"{c:.3f}"


# -- selection -----------------------------------------------------------------------------------------

def seed_list(seeds: Sequence[int]) -> str:
    """``seeds 0–9`` for a contiguous range, else ``seeds 0,2,5``."""
    seeds = sorted(int(s) for s in seeds)
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"seeds {seeds[0]}–{seeds[-1]}"
    return ("seed " if len(seeds) == 1 else "seeds ") + ",".join(map(str, seeds))


def _dt_key(dt: float) -> float:
    return round(float(dt), 9)


def protocol_runs(df: pd.DataFrame, methods: Sequence[Method] = PAPER_METHODS, problem: str = PROBLEM,
                  dts: Sequence[float] = DTS, seeds: Sequence[int] = SEEDS, any_options: bool = False,
                  protocol: str = PROTOCOL) -> pd.DataFrame:
    """The runs of a table: ``problem``, the methods' (solver, integrator), Δt in ``dts`` and seeds in
    ``seeds``, run under ``protocol`` with no other override (unless ``any_options``); one (the newest) per
    cell and seed. Adds a ``method`` column (the method name)."""
    pairs = {(m.solver, m.integrator): m.name for m in methods}
    want_dt = {_dt_key(d) for d in dts}
    if df.empty:
        return df.assign(method=pd.Series(dtype=str))
    sel = df[(df["problem"] == problem) & df["seed"].isin(list(seeds))
             & df["dt"].map(_dt_key).isin(want_dt)].copy()
    sel["method"] = [pairs.get((s, i)) for s, i in zip(sel["solver"], sel["integrator"])]
    sel = sel[sel["method"].notna()]
    if not any_options:
        sel = sel[collect.protocol_options(sel, protocol)]
    sel["dt"] = sel["dt"].map(_dt_key)
    sel = sel.sort_values(["method", "dt", "seed", "date", "key"], na_position="first")
    sel = sel.drop_duplicates(["method", "dt", "seed"], keep="last")
    return sel.reset_index(drop=True)


def _cells(runs: pd.DataFrame, methods: Sequence[Method], dts: Sequence[float]):
    for m in methods:
        for dt in dts:
            yield m, dt, runs[(runs["method"] == m.name) & (runs["dt"] == _dt_key(dt))]


def _protocol_cells(df, methods, dts, seeds, problem, any_options):
    """The table's protocol runs, its (method, dt, runs) cells and the usual number of runs per cell."""
    runs = protocol_runs(df, methods, problem, dts, seeds, any_options)
    cells = list(_cells(runs, methods, dts))
    counts = {len(g) for _, _, g in cells if len(g)}
    return runs, cells, (max(counts) if counts else len(seeds))


def _grid(name: str, title: str, methods, dts, cell_text, data_rows, notes=()) -> Table:
    header = ["Method", "integrator", *[dt_label(d) for d in dts]]
    rows = [[m.label, m.integrator_label, *[cell_text[(m.name, _dt_key(d))] for d in dts]] for m in methods]
    return Table(name, title, header, rows, pd.DataFrame(data_rows), list(notes))


def _failure(run: pd.Series) -> str:
    """Why a run is not a success, as a table cell."""
    status = run["status"]
    if status != "converged":
        return f"fail ({status})"
    cv, dyn = run.get("max_constraint_violation"), run.get("max_dynamics_defect")
    parts = []
    if cv is not None and np.isfinite(cv):
        parts.append(f"constraints {cv:.1e}")
    if dyn is not None and np.isfinite(dyn) and not parts:
        parts.append(f"dynamics {dyn:.1e}")
    return f"fail ({', '.join(parts) or 'tolerance'}, cost {fmt_cost(run['cost'])})"


def _error_note(n_error: int) -> str:
    return f" [{n_error} error]" if n_error else ""


# -- the tables ------------------------------------------------------------------------------------------

#: Table I's scorings: column of a run → how the title says what it counts
SCORINGS = {
    "solver_converged": ("converged instances", "converged = the solver's own convergence flag, the paper's criterion "
                         "(\"the proportion of scenarios for which the solvers converged\"; the paper notes the penalty "
                         "baseline does not guarantee the waypoints)"),
    "success": ("solved instances", "solved = converged and every hard constraint and the dynamics met to the "
                "problem tolerance"),
}


def table1(df: pd.DataFrame, methods: Sequence[Method] = PAPER_METHODS, dts: Sequence[float] = DTS,
           seeds: Sequence[int] = SEEDS, problem: str = PROBLEM, any_options: bool = False,
           scoring: str = "solver_converged") -> Table:
    """Proportion of instances per method × Δt that ``scoring`` counts: by default the solver's own
    convergence (the paper's criterion), ``scoring="success"`` the strict score (constraints met too)."""
    if scoring not in SCORINGS:
        raise ValueError(f"scoring must be one of {list(SCORINGS)}, got {scoring!r}")
    runs, cells, n_common = _protocol_cells(df, methods, dts, seeds, problem, any_options)
    text, data = {}, []
    for m, dt, g in cells:
        n = len(g)
        k = int(g[scoring].astype(bool).sum()) if n else 0
        n_success = int(g["success"].astype(bool).sum()) if n else 0
        n_conv = int(g["solver_converged"].astype(bool).sum()) if n else 0
        n_err = int((g["status"] == "error").sum()) if n else 0
        if n == 0:
            cell = NOT_RUN
        else:
            cell = fmt_rate(k / n) + (f" ({k}/{n})" if n != n_common else "") + _error_note(n_err)
        text[(m.name, _dt_key(dt))] = cell
        nan = float("nan")
        data.append({"method": m.name, "solver": m.solver, "integrator": m.integrator, "dt": _dt_key(dt),
                     "scoring": scoring, "n_runs": n, "n_converged": n_conv, "n_success": n_success, "n_error": n_err,
                     "rate": k / n if n else nan, "success_rate": n_success / n if n else nan,
                     "solver_converged_rate": n_conv / n if n else nan, "cell": cell})
    seeds_txt = seed_list(sorted(set(runs["seed"])) or list(seeds))
    what, definition = SCORINGS[scoring]
    title = f"Table I — {problem}, protocol `{PROTOCOL}`: proportion of {what} over {n_common} runs ({seeds_txt}); {definition}"
    notes = ["`(k/n)`: a cell with a different number of runs; `[k error]`: runs that raised (status error)."]
    return _grid("table1" if scoring == "solver_converged" else f"table1_{scoring}", title, methods, dts, text, data,
                 notes)


def table1_success(df: pd.DataFrame, **kwargs) -> Table:
    """Table I by the strict score (converged and every hard constraint met), printed second."""
    return table1(df, scoring="success", **kwargs)


def table2(df: pd.DataFrame, methods: Sequence[Method] = PAPER_METHODS, dts: Sequence[float] = DTS,
           seed: int = TABLE2_SEED, problem: str = PROBLEM, any_options: bool = False) -> Table:
    """Task cost (without penalty terms) of one instance per method × Δt; failures marked."""
    runs = protocol_runs(df, methods, problem, dts, [seed], any_options)
    text, data = {}, []
    for m, dt, g in _cells(runs, methods, dts):
        if len(g) == 0:
            cell, row = NOT_RUN, {"status": None, "success": None, "cost": float("nan"),
                                  "max_constraint_violation": float("nan")}
        else:
            run = g.iloc[0]
            cell = fmt_cost(run["cost"]) if bool(run["success"]) else _failure(run)
            row = {"status": run["status"], "success": bool(run["success"]), "cost": run["cost"],
                   "max_constraint_violation": run["max_constraint_violation"]}
        text[(m.name, _dt_key(dt))] = cell
        data.append({"method": m.name, "solver": m.solver, "integrator": m.integrator, "dt": _dt_key(dt),
                     "seed": seed, **row, "cell": cell})
    title = f"Table II — {problem}, protocol `{PROTOCOL}`: optimal cost of one instance (seed {seed}); task cost without penalty terms"
    return _grid("table2", title, methods, dts, text, data)


#: Table III's residuals: column → (the title's name of it, its formula)
RESIDUALS = {
    "power_residual": ("power residual", "Σ_k |ΔE_m,k/Δt − P_k|"),
    "energy_residual": ("work–energy residual", "Σ_k |ΔE_m,k − W_k|"),
}


def table3(df: pd.DataFrame, methods: Sequence[Method] = PAPER_METHODS, dts: Sequence[float] = DTS,
           seeds: Sequence[int] = SEEDS, problem: str = PROBLEM, any_options: bool = False,
           metric: str = "power_residual") -> Table:
    """Residual ``mean (std)`` over instances (sample std, ddof = 1): by default the paper's power
    residual (§IV, O(1) in Δt), ``metric="energy_residual"`` the work–energy balance (O(Δt)).
    A record made before ``metric`` existed has none: such cells say ``not computed``."""
    if metric not in RESIDUALS:
        raise ValueError(f"metric must be one of {list(RESIDUALS)}, got {metric!r}")
    runs, cells, n_common = _protocol_cells(df, methods, dts, seeds, problem, any_options)
    text, data = {}, []
    for m, dt, g in cells:
        e = g[metric].astype(float).to_numpy() if len(g) else np.array([])
        has_trajectory = g["energy_residual"].astype(float).notna().to_numpy() if len(g) else np.array([], bool)
        n_missing = int((np.isnan(e) & has_trajectory).sum())  # a trajectory, but the metric was not computed
        e = e[np.isfinite(e)]
        n_err = int((g["status"] == "error").sum()) if len(g) else 0
        n_fail = int((~g["success"].astype(bool)).sum()) if len(g) else 0
        mean = float(e.mean()) if e.size else float("nan")
        std = float(e.std(ddof=1)) if e.size > 1 else float("nan")
        if len(g) == 0:
            cell = NOT_RUN
        elif e.size == 0:
            cell = ("not computed" if n_missing else
                    "fail (error)" if n_err == len(g) else "fail (no trajectory)")
        else:
            cell = f"{fmt_sig(mean)} ({fmt_sig(std) if e.size > 1 else '–'})"
            cell += f" (n={e.size})" if e.size != n_common else ""
            cell += _error_note(n_err)
        text[(m.name, _dt_key(dt))] = cell
        data.append({"method": m.name, "solver": m.solver, "integrator": m.integrator, "dt": _dt_key(dt),
                     "metric": metric, "n_runs": len(g), "n_values": int(e.size), "n_not_computed": n_missing,
                     "n_failed": n_fail, "n_error": n_err, "residual_mean": mean, "residual_std": std, "cell": cell})
    name, formula = RESIDUALS[metric]
    title = (f"Table III — {problem}, protocol `{PROTOCOL}`: mean (std) of the {name} {formula} over {n_common} instances "
             "(failed runs included)")
    notes = ["`(n=k)`: mean over a different number of runs; `[k error]`: runs without a trajectory; "
             "`not computed`: records made before this metric existed."]
    return _grid("table3" if metric == "power_residual" else f"table3_{metric}", title, methods, dts, text, data,
                 notes)


def table4_replay(df: pd.DataFrame, methods: Sequence[Method] = PAPER_METHODS, dts: Sequence[float] = DTS,
                  seeds: Sequence[int] = SEEDS, problem: str = PROBLEM, any_options: bool = False) -> Table:
    """Median end-effector error at the waypoints and terminal target when the plan is replayed
    in MuJoCo (runners/physics/replay.py) — the column the paper could not print. In millimetres."""
    runs = protocol_runs(df, methods, problem, dts, seeds, any_options)
    text, data = {}, []
    for m, dt, g in _cells(runs, methods, dts):
        fb = g["replay_waypoint_error"].astype(float).to_numpy() if "replay_waypoint_error" in g else np.array([])
        ff = g["replay_waypoint_error_ff"].astype(float).to_numpy() if "replay_waypoint_error_ff" in g else np.array([])
        fb, ff = fb[np.isfinite(fb)], ff[np.isfinite(ff)]
        med_fb = float(np.median(fb)) if fb.size else float("nan")
        med_ff = float(np.median(ff)) if ff.size else float("nan")
        if len(g) == 0:
            cell = NOT_RUN
        elif fb.size == 0:
            cell = "not replayed"
        else:
            cell = f"{fmt_sig(1e3 * med_fb)} ({fmt_sig(1e3 * med_ff)})" + (f" (n={fb.size})" if fb.size != len(g) else "")
        text[(m.name, _dt_key(dt))] = cell
        data.append({"method": m.name, "solver": m.solver, "integrator": m.integrator, "dt": _dt_key(dt),
                     "n_runs": len(g), "n_replayed": int(fb.size), "replay_waypoint_error_feedback_m": med_fb,
                     "replay_waypoint_error_feedforward_m": med_ff, "cell": cell})
    title = (f"Table 4 — {problem}, protocol `{PROTOCOL}`: median end-effector error [mm] at the waypoints and terminal target, plan "
             "replayed in MuJoCo at 1 ms: feedforward + the solver's feedback gains (feedforward only)")
    notes = ["Errors are the max over the task's position targets of |p_MuJoCo(t_i) − p_i|, median over seeds. "
             "`not replayed`: records made without `replay=mujoco`."]
    return _grid("table4_replay", title, methods, dts, text, data, notes)


def table3_energy_residual(df: pd.DataFrame, **kwargs) -> Table:
    """Table III with the work–energy balance ``Σ_k |ΔE_m,k − W_k|`` (printed beside the headline)."""
    return table3(df, metric="energy_residual", **kwargs)


TABLES = {"table1": table1, "table1_success": table1_success, "table2": table2, "table3": table3, "table3_energy_residual": table3_energy_residual,
          "table4_replay": table4_replay}


# -- rendering -------------------------------------------------------------------------------------------

def _md_escape(s: str) -> str:
    return s.replace("|", "\\|")


def to_markdown(t: Table) -> str:
    lines = [f"**{t.title}**", "", "| " + " | ".join(t.header) + " |",
             "| " + " | ".join(["---"] * 2 + ["---:"] * (len(t.header) - 2)) + " |"]
    lines += ["| " + " | ".join(_md_escape(c) for c in row) + " |" for row in t.rows]
    if t.notes:
        lines += [""] + t.notes
    return "\n".join(lines) + "\n"


_TEX = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
        "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
        "–": "--", "—": "---", "Σ": r"$\Sigma$", "Δ": r"$\Delta$", "−": "-"}


def _tex(s: str) -> str:
    return "".join(_TEX.get(ch, ch) for ch in s)


def to_latex(t: Table) -> str:
    cols = "ll" + "r" * (len(t.header) - 2)
    lines = [f"% {t.title}", r"\begin{table}[t]", r"\centering", rf"\caption{{{_tex(t.title)}}}",
             rf"\label{{tab:{t.name}}}", rf"\begin{{tabular}}{{{cols}}}", r"\toprule",
             " & ".join(_tex(h) for h in t.header) + r" \\", r"\midrule"]
    lines += [" & ".join(_tex(c) for c in row) + r" \\" for row in t.rows]
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def to_csv(t: Table) -> str:
    return t.data.to_csv(index=False, float_format="%.6g", lineterminator="\n")


def write_tables(df: pd.DataFrame, out_dir: str | Path = TABLES_DIR, any_options: bool = False) -> dict[str, Table]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tables = {name: fn(df, any_options=any_options) for name, fn in TABLES.items()}
    for name, t in tables.items():
        (out / f"{name}.md").write_text(to_markdown(t))
        (out / f"{name}.tex").write_text(to_latex(t))
        (out / f"{name}.csv").write_text(to_csv(t))
    return tables


# -- published numbers -----------------------------------------------------------------------------------

def read_published(name: str, published_dir: str | Path = PUBLISHED_DIR) -> pd.DataFrame:
    """``paper/published/<name>.csv`` as strings (exactly as transcribed; ``N/A`` kept)."""
    return pd.read_csv(Path(published_dir) / f"{name}.csv", dtype=str, keep_default_na=False)


def parse_published(cell: str) -> tuple[float, float | None] | None:
    """``"1.197"`` → (1.197, None); ``"5.81 (3.35)"`` → (5.81, 3.35); ``"N/A"`` → None."""
    cell = cell.strip()
    if cell.upper() == "N/A" or not cell:
        return None
    if "(" in cell:
        mean, _, rest = cell.partition("(")
        return float(mean), float(rest.rstrip(")"))
    return float(cell), None


def load_runs(runs: str | Path = collect.DEFAULT_OUT, records_dir: str | Path = collect.DEFAULT_RECORDS) -> pd.DataFrame:
    """The collected parquet; collected from ``records_dir`` first when it does not exist."""
    runs = Path(runs)
    if runs.exists():
        return pd.read_parquet(runs)
    if Path(records_dir).is_dir():
        return collect.collect(records_dir, runs)
    return _empty()


def _empty() -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype=collect._DTYPES.get(c, "object")) for c in collect.COLUMNS})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runners.reporting.tables", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", default=str(collect.DEFAULT_OUT), help="collected runs (parquet)")
    ap.add_argument("--records", default=str(collect.DEFAULT_RECORDS), help="records dir, collected if --runs is missing")
    ap.add_argument("--out", default=str(TABLES_DIR))
    ap.add_argument("--any-options", action="store_true", help="also use runs made with extra overrides")
    args = ap.parse_args(argv)
    df = load_runs(args.runs, args.records)
    tables = write_tables(df, args.out, any_options=args.any_options)
    for t in tables.values():
        print(to_markdown(t))
    print(f"-> {args.out}/{{{','.join(tables)}}}.{{md,tex,csv}} ({len(df)} runs collected)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
