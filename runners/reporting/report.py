"""``paper/REPORT.md``: reproduced tables beside the published ones, with provenance.

    python -m runners.reporting.report [--runs results/runs.parquet] [--records results/records] [--out paper/REPORT.md]
    python -m runners.reporting.reference report                     # the committed report, from the committed runs alone

It opens with the claims of §IV and their verdicts (`runners.reporting.claims`). Then, for each of
Tables I–III: the reproduced table (`runners.reporting.tables`), the published one
(``paper/published/``) and a comparison grid ``reproduced / published mark`` where the mark is

* ``✓`` equal at the published precision (the reproduced value rounded to the published
  number of significant digits),
* ``▲ +d`` / ``▼ −d`` reproduced above / below the published value (by ``d``),
* ``✗`` the reproduced run failed where the paper reports a number,
* ``cannot compare`` the paper prints N/A; ``not run`` nothing was run for the cell.

Then the figures, per-method aggregates over the UR5 grid (peers included), the failed and
error runs, the protocol in force (``paper/PROTOCOL.md`` and the resolved options of every
method), and provenance: code version (git SHA + source hash) of the records, machine,
package versions, dates and total compute time. A report of other runs than the committed
reference (``results/reference/``, `runners.reporting.reference`) adds "This machine vs the reference runs"
(`runners.reporting.agreement`): same status, same iterations, same cost per method × Δt.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from runners import records

from runners.reporting import agreement, aggregate, claims, collect, figures, limits_report, tables
from runners.reporting.tables import NOT_RUN, Table, fmt_sig, parse_published

REPORT = records.ROOT / "paper" / "REPORT.md"
PROTOCOL = records.ROOT / "paper" / "PROTOCOL.md"
#: the committed reference runs (runners/reporting/reference.py); a report of other runs compares itself with them
REFERENCE_RECORDS = records.ROOT / "results" / "reference" / "records"


# -- comparison (pure) ---------------------------------------------------------------------------------

def significant_digits(text: str) -> int:
    """Significant digits of a printed number: ``1.200`` → 4, ``0.8`` → 1, ``4.0e42`` → 2."""
    mantissa = text.strip().lower().split("e")[0].lstrip("+-").replace(".", "").lstrip("0")
    return max(len(mantissa), 1)


def decimals_of(published: float, digits: int) -> int:
    """Decimal place of the last printed digit of ``published`` (``round(x, n)`` argument)."""
    if published == 0 or not math.isfinite(published):
        return digits - 1
    return digits - 1 - math.floor(math.log10(abs(published)))


def compare(value: float | None, text: str, published: str, diff_fmt=fmt_sig) -> str:
    """One comparison cell: ``reproduced / published mark`` (``diff_fmt`` formats |difference|)."""
    pub = parse_published(published)
    if text == NOT_RUN:
        return f"not run / {published}"
    if pub is None:
        return f"{text} / {published} — cannot compare"
    if value is None or not math.isfinite(value):
        return f"{text} / {published} ✗"
    mean_text = published.split("(")[0]
    p = pub[0]
    digits = significant_digits(mean_text)
    n = decimals_of(p, digits)
    if round(value, n) == round(p, n):  # equal at the published precision
        return f"{text} / {published} ✓"
    diff = value - p
    return f"{text} / {published} {'▲' if diff > 0 else '▼'} {'+' if diff > 0 else '−'}{diff_fmt(abs(diff))}"


def comparison_rows(t: Table, published: pd.DataFrame, value_column: str, diff_fmt=fmt_sig) -> list[list[str]]:
    """The comparison grid of a reproduced table and its published transcription: each reproduced row beside the
    published row of its solver family and integrator (the first word of the label: both IDDP rows, the
    default and the §II method, beside the paper's IDDP row); a row the paper does not have is left out."""
    data = t.data.set_index(["method", "dt"])
    pub_rows = {(str(r["method"]).split()[0], str(r["integrator"])): r for _, r in published.iterrows()}
    out = []
    for (label, integ, *_), method in zip(t.rows, [m.name for m in tables.PAPER_METHODS]):
        prow = pub_rows.get((str(label).split()[0], str(integ)))
        if prow is None:
            continue
        cells = []
        for dt in tables.DTS:
            d = data.loc[(method, round(dt, 9))]
            value = d[value_column]
            solved = d.get("success")
            if value_column == "cost" and not (solved is not None and not pd.isna(solved) and bool(solved)):
                value = None  # a failed run has no optimal cost to compare
            cells.append(compare(None if value is None or pd.isna(value) else float(value), d["cell"],
                                 prow[tables.dt_label(dt)], diff_fmt))
        out.append([label, integ, *cells])
    return out


def md_table(header: list[str], rows: list[list[str]], align_right_from: int = 2) -> str:
    esc = lambda s: str(s).replace("|", "\\|")  # noqa: E731
    lines = ["| " + " | ".join(header) + " |",
             "| " + " | ".join(["---"] * align_right_from + ["---:"] * (len(header) - align_right_from)) + " |"]
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _mark_counts(rows: list[list[str]]) -> str:
    cells = [c for r in rows for c in r[2:]]
    counts = {k: sum(k in c for c in cells) for k in ("✓", "▲", "▼", "✗", "cannot compare", "not run")}
    return ", ".join(f"{v} {k}" for k, v in counts.items() if v) or "nothing to compare"


# -- provenance ------------------------------------------------------------------------------------------

def _duration(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}h{(s % 3600) // 60:02d}m{s % 60:02d}s" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def provenance_section(df: pd.DataFrame, records_dir: Path) -> list[str]:
    lines = ["## Provenance", ""]
    # a pure function of the records (no generation time, host or working tree): the same records give the
    # same report, which is what `python -m runners.reporting.reference report` + `git diff --exit-code paper/` checks
    lines.append("* Generated from the records below; `results/reference/` holds them (`python -m runners.reporting.reference`).")
    if df.empty:
        return lines + ["* No records."]
    versions = (df.groupby(["code_version", "git_sha"], dropna=False).agg(n=("key", "size"), first=("date", "min"),
                                                                           last=("date", "max")).reset_index())
    lines += ["", "Code versions of the records (source hash of `problems/ integrators/ solvers/ runners/` when "
              "each run was made):", ""]
    lines.append(md_table(["source hash", "git SHA", "records", "first", "last"],
                          [[f"`{r.code_version}`",
                            f"`{r.git_sha}`", str(r.n), str(r.first), str(r.last)] for r in versions.itertuples()],
                          align_right_from=5))
    machines = df.groupby(["hostname", "cpu"], dropna=False).size().reset_index(name="n")
    sample = records.read_keys(records_dir, df.drop_duplicates(["hostname", "code_version"])["key"])
    ncpu = {(r["provenance"].get("hostname")): r["provenance"].get("n_cpus") for r in sample}
    lines += ["", "Machines:", ""]
    lines.append(md_table(["host", "CPU", "cores", "records"],
                          [[str(r.hostname), str(r.cpu), str(ncpu.get(r.hostname, "?")), str(r.n)]
                           for r in machines.itertuples()], align_right_from=2))
    pkgs: dict[str, set] = {}
    for r in sample:
        for name, v in r["provenance"].get("packages", {}).items():
            pkgs.setdefault(name, set()).add(str(v))
    if pkgs:
        lines += ["", "Packages (from the records' provenance): "
                  + ", ".join(f"{k} {'/'.join(sorted(v))}" for k, v in sorted(pkgs.items())) + "."]
    wall = float(df["wall_time_s"].fillna(0).sum())
    lines += ["", f"Total compute time of the records (sum of solve wall times, {len(df)} runs): "
              f"**{_duration(wall)}** ({wall:.1f} s)."]
    return lines


def protocol_section(df: pd.DataFrame, records_dir: Path, protocol: Path) -> list[str]:
    lines = ["## Protocol in force", ""]
    if protocol.exists():
        digest = hashlib.sha256(protocol.read_bytes()).hexdigest()[:12]
        lines.append(f"Every choice the paper leaves open is in [PROTOCOL.md](PROTOCOL.md) (sha256 `{digest}…`). "
                     "Success = the solver reports convergence **and** every hard constraint and the dynamics "
                     "are met to the problem's tolerance, measured by the harness for every solver.")
    else:
        lines.append("`paper/PROTOCOL.md` is missing.")
    runs = tables.protocol_runs(df, (*tables.PAPER_METHODS, *tables.PEER_METHODS))
    if runs.empty:
        return lines
    picks = runs.sort_values(["date"]).drop_duplicates(["solver", "integrator"], keep="last")
    lines += ["", "Resolved options of each method (from its newest UR5 record):", "", "<details>", ""]
    problem_shown = False
    for rec in records.read_keys(records_dir, picks["key"]):
        opts = rec["config"]["options"]
        if not problem_shown:
            lines += [f"`problem={rec['config']['problem']}`:", "", "```json",
                      json.dumps(opts.get("problem", {}), sort_keys=True), "```", ""]
            problem_shown = True
        lines += [f"`solver={rec['config']['solver']} integrator={rec['config']['integrator']}`:", "", "```json",
                  json.dumps({"solver": opts.get("solver"), "integrator": opts.get("integrator")}, sort_keys=True),
                  "```", ""]
    lines += ["</details>"]
    return lines


def failures_section(df: pd.DataFrame) -> list[str]:
    lines = ["## Failed and error runs", ""]
    if df.empty:
        return lines + ["No records."]
    st = df["status"].value_counts()
    n_fail = int((~df["success"].astype(bool)).sum())
    lines.append(f"{len(df)} runs: {int(df['success'].sum())} solved, {n_fail} failed "
                 f"(status: {', '.join(f'{k} {int(v)}' for k, v in sorted(st.items()))}). "
                 "A failed run is shown as a failure in every table, never as a blank.")
    failed = df[~df["success"].astype(bool)].copy()
    if failed.empty:
        return lines
    failed["why"] = np.where(failed["status"] == "converged", "converged, not within tolerance", failed["status"])
    grp = failed.groupby(["problem", "solver", "integrator", "why"]).size().reset_index(name="n")
    lines += ["", md_table(["problem", "solver", "integrator", "outcome", "runs"],
                           [[r.problem, r.solver, r.integrator, r.why, str(r.n)] for r in grp.itertuples()],
                           align_right_from=4)]
    err = df[df["status"] == "error"]
    if len(err):
        first = err["message"].fillna("").map(lambda m: (m.splitlines() or [""])[0][:160])
        msgs = first.value_counts()
        lines += ["", "Error messages (first line):", ""]
        lines += [f"* {int(n)}× `{m}`" for m, n in msgs.items()]
    return lines


def aggregate_section(df: pd.DataFrame) -> list[str]:
    runs = tables.protocol_runs(df, (*tables.PAPER_METHODS, *tables.PEER_METHODS))
    lines = ["## Aggregates over the UR5 grid (paper rows and peers)", ""]
    if runs.empty:
        return lines + ["No UR5 grid runs."]
    s = aggregate.summary(runs, by=("solver", "integrator"), solved="solver_converged")
    lines.append("All Δt and seeds of the grid. *Converged*: the solver's own flag (the paper's criterion); "
                 "*median iterations* over the converged runs only, the others counted apart (*not converged*); "
                 "*solved*: the strict score (converged and every hard constraint met). Shifted geometric means "
                 f"(shift {aggregate.SHIFT_ITERATIONS:g} iterations, {aggregate.SHIFT_TIME_S:g} s) count a run "
                 f"that did not converge at the limit ({aggregate.ITER_LIMIT} iterations, the slowest observed "
                 "solve time) and a converged one at its real count. Times are solve times: the harness times each "
                 "plug-in's run(), without transcribing the problem, building its model or loading compiled code "
                 "(records made before the plug-in contract were timed by the plug-in, over the same span); the wall "
                 "time (the whole plug-in call, building included) is beside it. Medians of times are measured, failures "
                 "included as they ran.")
    lines += ["", md_table(["method", "runs", "converged", "median iterations (converged)", "not converged",
                            "solved (strict)", "errors", "sgm iterations", "sgm solve time [s]",
                            "median solve time [s]", "median wall time [s]"],
                           [[figures.method_label(r.solver, r.integrator), str(r.n_runs), str(r.n_converged),
                             "—" if math.isnan(r.median_iterations) else f"{r.median_iterations:g}",
                             str(r.n_not_converged), str(r.n_success), str(r.n_error), f"{r.sgm_iterations:.1f}",
                             f"{r.sgm_time_s:.3f}", f"{r.median_time_s:.3f}", f"{r.median_wall_time_s:.3f}"]
                            for r in s.itertuples()], align_right_from=1)]
    return lines


# -- the report --------------------------------------------------------------------------------------------

def claims_section(df: pd.DataFrame, records_dir: Path, claims_config: str | Path = claims.CONFIG) -> list[str]:
    """The claims of §IV with their verdicts (`runners.reporting.claims`), the report's opening."""
    cfg = claims.load_config(claims_config)
    results = claims.evaluate(df, cfg, claims.load_traces(df, records_dir, cfg))
    counts = {v: sum(r.verdict == v for r in results)
              for v in (claims.HOLDS, claims.PARTLY, claims.DOES_NOT_HOLD, claims.NOT_RUN)}
    return ["## Claims", "",
            "Each claim of §IV under each named protocol (`configs/protocol/`; C5 and C6 are other tasks, read with "
            "their defaults), and each claim on IDDP for each reading of it (column IDDP: `default` = `solver=iddp`, "
            "the suite's; `paper_II` = `solver=iddp_paper`, the method as §II states it). The tables below show the "
            f"`{tables.PROTOCOL}` protocol. The verdict rules are in [PROTOCOL.md](PROTOCOL.md) (\"Claims and verdict rules\"), "
            "their thresholds in `configs/claims.yaml`; `runners/reporting/claims.py` applies them to the same runs as the "
            "tables. Verdicts: " + ", ".join(f"{n} {v}" for v, n in counts.items()) + ".", "",
            claims.markdown(results, float(cfg.level)).rstrip(), ""]


def limits_section(df: pd.DataFrame, records_dir: Path) -> list[str]:
    """The limits table (runners/reporting/limits_report.py): the task with the UR5's limits as hard boxes."""
    rows = limits_report.summarize(limits_report.records_of(df, records_dir))
    return ["## Limits (not in the paper): plans a real UR5 could execute", "",
            "`protocol=limited` (paper/PROTOCOL.md, \"Limits\"): the paper's effort-only task over 1.5 s with the UR5's "
            "torque, joint-speed and joint-position limits from its URDF as hard boxes at every stage. IDDP treats them "
            "in its proximal augmented Lagrangian (projection onto the box; eq. 17 on the rows active at the step's "
            "predicted point, `box_model: predicted`); IPOPT with native bounds; Crocoddyl with the torque box in SolverBoxFDDP and the other limits as penalties (CSQP takes "
            "them as inequality constraints too, but is not in the sweep: ~245 s a run at Δt = 10 ms).", "", limits_report.markdown(rows).rstrip(), ""]


def build_report(df: pd.DataFrame, records_dir: str | Path = collect.DEFAULT_RECORDS,
                 published_dir: str | Path = tables.PUBLISHED_DIR, protocol: str | Path = PROTOCOL,
                 figure_notes: dict[str, str] | None = None, claims_config: str | Path = claims.CONFIG,
                 reference: pd.DataFrame | None = None) -> str:
    """``reference``: the committed reference runs; when given, a section compares these runs with them."""
    records_dir = Path(records_dir)
    out = ["# Reproduction report — Implicit Differential Dynamic Programming (Jallet, Mansard, Carpentier, ICRA 2022)",
           "",
           "Generated by `python -m runners.reporting.report` (`make tables`) from the run records; do not edit by hand. "
           "Reproduced tables: `paper/tables/`; published numbers: `paper/published/`. In the comparison grids a "
           "cell is `reproduced / published` followed by ✓ (equal at the published precision), ▲/▼ (above/below, "
           "by how much), ✗ (our run failed where the paper has a number), or *cannot compare* (N/A in the paper).",
           ""]
    used = used_runs(df)
    n_err = int((used["status"] == "error").sum()) if len(used) else 0
    n_fail = int((~used["success"].astype(bool)).sum()) if len(used) else 0
    out += [f"**{len(used)} runs** behind the tables and figures, {n_fail} failed, of which {n_err} with status "
            f"`error`" + (f" ({len(df) - len(used)} other records of the cache — other options or older "
                         "configurations — are not used)." if len(df) > len(used) else "."), ""]
    out += claims_section(df, records_dir, claims_config)
    specs = (("table1", "rate", tables.fmt_rate), ("table2", "cost", tables.fmt_cost),
             ("table3", "residual_mean", fmt_sig))
    for name, value_col, diff_fmt in specs:
        t = tables.TABLES[name](df)
        pub = tables.read_published(name, published_dir)
        out += [f"## {t.title.split(' — ')[0]}", ""]
        out += _compared(t, pub, value_col, diff_fmt, show_published=True)
        if name == "table1":
            out += ["The same runs by the strict score (converged **and** every hard constraint and the dynamics met "
                    "to the problem tolerance, measured by the harness): a penalty solver such as Crocoddyl meets no "
                    "hard constraint exactly, as the paper notes.", ""]
            out += _compared(tables.table1_success(df), pub, "rate", diff_fmt, show_published=False)
        if name == "table3":
            out += ["Beside it, the same runs scored by the work–energy balance Σ_k |ΔE_m,k − W_k| (= Δt × the power "
                    "residual: O(Δt), where the power residual is O(1); paper/PROTOCOL.md, \"Energy residual\"):", ""]
            out += _compared(tables.table3_energy_residual(df), pub, value_col, diff_fmt, show_published=False)
    t4 = tables.table4_replay(df)
    out += ["## Table 4 (not in the paper): the plans replayed in MuJoCo", "",
            "The energy residual measures an integrator against itself; an independent simulator says whether a "
            "plan is executable. Each plan's controls are held over each interval of a 1 ms MuJoCo simulation of "
            "the same URDF (same inertias and gravity), with the solver's feedback gains and without them.", "",
            tables.to_markdown(t4).rstrip(), ""]
    out += limits_section(df, records_dir)
    out += ["## Figures", ""]
    notes = figure_notes or {}
    for spec in figures.TRACE_FIGURES:
        out += [f"![{spec.title}](figures/{spec.name}.png)", "",
                f"*{spec.title}* ({spec.problem}, Δt = {spec.dt:g} s): {notes.get(spec.name, 'see the figure')}.", ""]
    out += ["![Convergence profile](figures/convergence_profile.png)", "",
            "*Convergence and performance profiles of the UR5 grid* (paper rows solid, peers dashed).", ""]
    out += aggregate_section(used) + [""]
    if reference is not None:
        out += agreement.section(df, reference)
    out += failures_section(used) + [""]
    out += protocol_section(used, records_dir, Path(protocol)) + [""]
    out += provenance_section(used, records_dir) + [""]
    return "\n".join(out)


def used_runs(df: pd.DataFrame) -> pd.DataFrame:
    """The records the tables and figures use: the UR5 grid (paper rows and peers) and the figure runs."""
    grid = tables.protocol_runs(df, (*tables.PAPER_METHODS, *tables.PEER_METHODS))
    figs = [figures.select_run(df, spec) for spec in figures.TRACE_FIGURES]
    keys = list(grid["key"]) + [r["key"] for r in figs if r is not None]
    return df[df["key"].isin(keys)].reset_index(drop=True)


def _compared(t: Table, pub: pd.DataFrame, value_col: str, diff_fmt, show_published: bool) -> list[str]:
    """A reproduced table, (the published one,) and their comparison grid with its mark counts."""
    rows = comparison_rows(t, pub, value_col, diff_fmt)
    out = ["Reproduced:", "", tables.to_markdown(t).rstrip(), ""]
    if show_published:
        out += ["Published:", "", md_table(list(pub.columns), pub.values.tolist()), ""]
    return out + [f"Reproduced / published ({_mark_counts(rows)}):", "",
                  md_table(["Method", "integrator", *[tables.dt_label(d) for d in tables.DTS]], rows), ""]


def figure_notes(df: pd.DataFrame) -> dict[str, str]:
    """One line per trace figure: how its run ended, from the collected runs."""
    notes = {}
    for spec in figures.TRACE_FIGURES:
        run = figures.select_run(df, spec)
        notes[spec.name] = "not run" if run is None else (
            ("solved" if bool(run["success"]) else f"fail ({run['status']})")
            + f" in {int(run['iterations'])} iterations, {figures.solve_and_wall(run)}")
    return notes


#: the limits table beside the report (paper/tables/)
LIMITS_TABLE = "limits.md"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runners.reporting.report", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", default=str(collect.DEFAULT_OUT))
    ap.add_argument("--records", default=str(collect.DEFAULT_RECORDS))
    ap.add_argument("--out", default=str(REPORT))
    args = ap.parse_args(argv)
    df = tables.load_runs(args.runs, args.records)
    ref_dir = REFERENCE_RECORDS
    ref = collect.load_records(ref_dir) if ref_dir.is_dir() and Path(args.records).resolve() != ref_dir.resolve() else None
    text = build_report(df, args.records, figure_notes=figure_notes(df), reference=ref)
    limits = limits_report.markdown(limits_report.summarize(limits_report.records_of(df, args.records)))
    records._atomic_write(tables.TABLES_DIR / LIMITS_TABLE, lambda f: f.write(limits.encode()))
    records._atomic_write(Path(args.out), lambda f: f.write(text.encode()))
    print(f"-> {args.out} ({len(df)} runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
