"""The paper's Figures 1–2 and a convergence profile of the whole sweep, from the run records.

    python -m runners.reporting.figures [--runs results/runs.parquet] [--records results/records] [--out paper/figures]

* ``figure1.png`` — acrobot, IDDP + variational integrator, Δt = 0.1 s: primal residual
  ``‖c‖∞`` (dynamics included) and dual residual ``‖∇L‖∞`` per iteration, log scale (paper Fig. 1).
* ``figure2.png`` — Solo-8 bowing, IDDP + constrained variational integrator: the same (paper Fig. 2).
* ``convergence_profile.png`` — UR5 grid (Table I runs and peers): fraction of runs solved within
  k iterations per method, and the performance profile on solve time (fraction solved within τ × best).

The traces are read from the records (``records_dir/<key>.json``); the DataFrame only says which
record. A run that is missing or failed still gets a figure that says so (the pipeline never
stops on a missing plot).
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from runners.reporting import aggregate, collect, tables  # noqa: E402
from runners.records import ROOT  # noqa: E402

FIGURES_DIR = ROOT / "paper" / "figures"


@dataclass(frozen=True)
class TraceFigure:
    name: str
    title: str
    problem: str
    solver: str
    integrator: str
    dt: float
    seed: int = 0


#: must match the first method of configs/experiment/figure{1,2}.yaml (tests/runners/test_experiments.py checks it):
#: the paper's §II method, whose traces the paper's figures show
FIGURE1 = TraceFigure("figure1", "Fig. 1 — Acrobot, IDDP (§II) + variational integrator", "acrobot", "iddp_paper",
                      "variational", 0.1)
FIGURE2 = TraceFigure("figure2", "Fig. 2 — Solo-8 bowing, IDDP (§II) + constrained variational integrator",
                      "solo8_bowing", "iddp_paper", "variational_constrained", 0.02)
TRACE_FIGURES = (FIGURE1, FIGURE2)


def select_run(df: pd.DataFrame, fig: TraceFigure, any_options: bool = False) -> pd.Series | None:
    """The newest protocol run of the figure's configuration, or None."""
    if df.empty:
        return None
    sel = df[(df["problem"] == fig.problem) & (df["solver"] == fig.solver) & (df["integrator"] == fig.integrator)
             & (df["dt"].round(9) == round(fig.dt, 9)) & (df["seed"] == fig.seed)]
    if not any_options:  # the UR5 task's runs are the tables' protocol's
        sel = sel[collect.protocol_options(sel, tables.PROTOCOL) if fig.problem == tables.PROBLEM
                  else collect.default_options(sel)]
    if sel.empty:
        return None
    return sel.sort_values(["date", "key"], na_position="first").iloc[-1]


def read_trace(records_dir: str | Path, key: str) -> tuple[list[dict], dict]:
    rec = json.loads((Path(records_dir) / f"{key}.json").read_text())
    return rec["trace"], rec


def _series(trace: list[dict], key: str) -> np.ndarray:
    return np.array([np.nan if e.get(key) is None else float(e[key]) for e in trace], dtype=float)


def _placeholder(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=12, wrap=True)
    ax.set_xticks([])
    ax.set_yticks([])


def plot_trace(fig_spec: TraceFigure, run: pd.Series | None, records_dir: str | Path, path: str | Path) -> str:
    """Residuals per iteration into ``path``; returns a one-line description (for the report)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=150)
    where = f"{fig_spec.problem}, {fig_spec.solver} + {fig_spec.integrator}, Δt = {fig_spec.dt:g} s"
    if run is None:
        _placeholder(ax, f"not run\n({where})")
        desc = "not run"
    else:
        try:
            trace, rec = read_trace(records_dir, run["key"])
        except (OSError, json.JSONDecodeError, KeyError) as e:
            trace, rec = [], {"status": run["status"], "message": f"record unreadable: {e}"}
        status = run["status"]
        outcome = "solved" if bool(run["success"]) else f"fail ({status})"
        desc = f"{outcome}, {int(run['iterations'])} iterations, {solve_and_wall(run)}"
        primal, dual = _series(trace, "primal_residual"), _series(trace, "dual_residual")
        if not len(trace) or not (np.isfinite(primal).any() or np.isfinite(dual).any()):
            msg = (rec.get("message") or "").splitlines()[0][:90] if rec.get("message") else ""
            _placeholder(ax, f"{outcome}: no residual trace\n{msg}")
        else:
            it = np.arange(len(trace))
            pos = lambda a: np.where(a > 0, a, np.nan)  # noqa: E731 — log scale: zeros are not drawn
            ax.semilogy(it, pos(primal), "-", color="tab:blue", lw=1.8, marker="o", ms=3,
                        label=r"primal residual $\|c(x,u)\|_\infty$ (dynamics incl.)")
            ax.semilogy(it, pos(dual), "-", color="tab:orange", lw=1.8, marker="s", ms=3,
                        label=r"dual residual $\|\nabla_{x,u}\mathcal{L}\|_\infty$")
            opts = rec.get("config", {}).get("options", {}).get("solver", {})
            for tol, color, name in ((opts.get("tol_primal"), "tab:blue", r"$\eta^*$"),
                                     (opts.get("tol_dual"), "tab:orange", r"$\varepsilon^*$")):
                if tol:
                    ax.axhline(float(tol), color=color, ls=":", lw=1)
                    ax.annotate(name, (1.0, float(tol)), xycoords=("axes fraction", "data"), color=color,
                                fontsize=9, xytext=(2, 0), textcoords="offset points", va="center")
            mu = _series(trace, "mu")
            jumps = np.flatnonzero(np.diff(mu) > 0) + 1 if np.isfinite(mu).sum() > 1 else []
            for j in jumps:
                ax.axvline(j, color="0.8", lw=0.8, zorder=0)
            if len(jumps):
                ax.plot([], [], color="0.8", lw=0.8, label=r"$\mu$ increased")
            ax.set_xlabel("iteration")
            ax.set_ylabel("residual (log scale)")
            ax.grid(True, which="major", alpha=0.3)
            ax.legend(fontsize=8, loc="best")
            ax.set_xlim(-0.5, max(len(trace) - 0.5, 1))
    ax.set_title(f"{fig_spec.title}\n{where} — {desc}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return desc


def method_label(solver: str, integrator: str) -> str:
    for m in (*tables.PAPER_METHODS, *tables.PEER_METHODS):
        if (m.solver, m.integrator) == (solver, integrator):
            return f"{m.label} / {m.integrator_label}"
    return f"{solver} / {integrator}"


def solve_and_wall(run) -> str:
    """``0.054 s solve (0.54 s wall)``: the solver's own timing, then the whole plug-in call."""
    return f"{float(run['solve_time_s']):.3g} s solve ({float(run['wall_time_s']):.2f} s wall)"


def plot_convergence_profile(df: pd.DataFrame, path: str | Path, any_options: bool = False) -> str:
    """Fraction of UR5 grid runs solved vs iterations, and the solve-time performance profile
    (each plug-in's timing of its solve call: problem transcription and code loading excluded)."""
    methods = (*tables.PAPER_METHODS, *tables.PEER_METHODS)
    runs = tables.protocol_runs(df, methods, any_options=any_options)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.4), dpi=150)
    if runs.empty:
        for ax in (ax1, ax2):
            _placeholder(ax, "no UR5 grid runs")
        desc = "no runs"
    else:
        by = ("solver", "integrator")
        conv = aggregate.convergence_profile(runs, by=by, budget=np.arange(0, aggregate.ITER_LIMIT + 1))
        perf = aggregate.performance_profile(runs, metric=aggregate.SOLVE_TIME, by=by, instance=("dt", "seed"))
        styles = {}
        for i, m in enumerate(methods):
            styles[(m.solver, m.integrator)] = (f"C{i}", "-" if m in tables.PAPER_METHODS else "--")
        for key, g in conv.groupby(list(by), sort=False):
            color, ls = styles.get(key, ("k", ":"))
            mine = runs[(runs["solver"] == key[0]) & (runs["integrator"] == key[1])]
            ax1.step(g["budget"], g["fraction"], where="post", color=color, ls=ls, lw=1.6,
                     label=f"{method_label(*key)}: {int(mine['success'].sum())}/{len(mine)} solved")
        for key, g in perf.groupby(list(by), sort=False):
            color, ls = styles.get(key, ("k", ":"))
            ax2.step(g["tau"], g["fraction"], where="post", color=color, ls=ls, lw=1.6, label=method_label(*key))
        ax1.set_xscale("symlog", linthresh=10, linscale=0.5)
        ax1.set_xlim(0, aggregate.ITER_LIMIT)
        ax1.set_xticks([0, 5, 10, 20, 50, 100, 200, 500])
        ax1.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
        ax1.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax1.set_xlabel("iterations k")
        ax1.set_ylabel("fraction of runs solved within k iterations")
        ax1.set_title("Convergence profile (UR5, all Δt and seeds)", fontsize=10)
        if perf["tau"].max() > 4:  # ratios over a decade or more: log scale, plain tick labels
            ax2.set_xscale("log")
            ax2.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x:g}"))
            ax2.xaxis.set_minor_formatter(matplotlib.ticker.FuncFormatter(
                lambda x, _: f"{x:g}" if f"{x:g}"[0] in "25" else ""))
        ax2.set_xlabel(r"$\tau$ (solve time / best solve time on the instance)")
        ax2.set_ylabel(r"fraction of instances solved within $\tau\times$best")
        ax2.set_title("Performance profile (solve time)", fontsize=10)
        for ax in (ax1, ax2):
            ax.set_ylim(-0.02, 1.02)
            ax.grid(True, alpha=0.3)
        ax1.legend(fontsize=7, loc="upper left")
        desc = f"{len(runs)} runs, {runs.groupby(list(by)).ngroups} methods"
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return desc


def write_figures(df: pd.DataFrame, records_dir: str | Path = collect.DEFAULT_RECORDS,
                  out_dir: str | Path = FIGURES_DIR, any_options: bool = False) -> dict[str, str]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    done = {}
    for spec in TRACE_FIGURES:
        done[spec.name] = plot_trace(spec, select_run(df, spec, any_options), records_dir, out / f"{spec.name}.png")
    done["convergence_profile"] = plot_convergence_profile(df, out / "convergence_profile.png", any_options)
    return done


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runners.reporting.figures", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", default=str(collect.DEFAULT_OUT))
    ap.add_argument("--records", default=str(collect.DEFAULT_RECORDS))
    ap.add_argument("--out", default=str(FIGURES_DIR))
    ap.add_argument("--any-options", action="store_true", help="also use runs made with extra overrides")
    args = ap.parse_args(argv)
    df = tables.load_runs(args.runs, args.records)
    for name, desc in write_figures(df, args.records, args.out, args.any_options).items():
        print(f"{args.out}/{name}.png: {desc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
