"""The claims of the paper's §IV, each with a measurement, a 95 % interval, n and a verdict.

    python -m runners.reporting.claims [--runs results/runs.parquet] [--records results/records] [--out paper/tables/claims.md]

A pure function of the collected runs (`runners.reporting.collect.load_records`) and, for C6, of one
run's trace: `evaluate(df, config, traces)` returns one `ClaimResult` per claim × protocol × reading of
"IDDP" (``readings`` in the config: the suite's default `solver=iddp` and the paper's §II method
`solver=iddp_paper`; C2 is a claim on Crocoddyl alone and is judged once).
The verdict rule of every claim is written in ``paper/PROTOCOL.md`` ("Claims and verdict
rules") and implemented here exactly; its thresholds are in ``configs/claims.yaml``.

Every rule is a list of *parts*, each ``yes`` / ``no`` / ``mixed`` / ``not run``, combined
the same way (`combine`): all ``not run`` → *not run*; all ``yes`` → *holds*; every part
``no`` or ``not run`` → *does not hold*; anything else → *partly*.

Intervals: Wilson for proportions (`runners.reporting.robustness.wilson_interval`), a percentile
bootstrap with a fixed seed for medians of paired differences (runs paired by instance:
same seed and Δt).
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd
from omegaconf import OmegaConf

from runners import records

from runners.reporting import collect
from runners.reporting.robustness import wilson_interval

CONFIG = records.ROOT / "configs" / "claims.yaml"
OUT = records.ROOT / "paper" / "tables" / "claims.md"
YES, NO, MIXED, NOT_RUN = "yes", "no", "mixed", "not run"
HOLDS, PARTLY, DOES_NOT_HOLD = "holds", "partly", "does not hold"
#: protocol column of the claims on other tasks than the UR5 (protocols are readings of the UR5 task)
TASK_DEFAULT = "— (task defaults)"
#: IDDP column of a claim on Crocoddyl alone (C2)
NO_READING = "—"
#: the placeholder solver of the config's methods: the reading's solver (`read_as`)
IDDP = "IDDP"

#: the paper's sentence behind each claim (§IV)
CLAIMS = {
    "C1": "IDDP solves every instance at every Δt (Table I: \"Our method converges on every instance\")",
    "C2": "Crocoddyl-RK4 fails more as Δt grows; Crocoddyl-Euler fails some at 100 ms (Table I)",
    "C3": "IDDP reaches a lower cost than Crocoddyl (Table II: \"better trajectory cost across multiple values of Δt\")",
    "C4": "IDDP's energy (power) residual is below Crocoddyl's, lowest with the variational integrator at large Δt "
          "(Table III)",
    "C5": "Acrobot, variational integrator, Δt = 0.1 s: IDDP converges (Fig. 1)",
    "C6": "Solo-8 bowing: converges in about 30 iterations; primal infeasibility does not improve until the last "
          "iterates (Fig. 2)",
}


@dataclass
class ClaimResult:
    claim: str
    protocol: str
    verdict: str
    measurement: str
    interval: str
    n: int
    parts: dict[str, str] = field(default_factory=dict)  # part name → yes / no / mixed / not run
    values: dict = field(default_factory=dict)  # the numbers behind the measurement
    reading: str = NO_READING  # which IDDP (a key of the config's `readings`)


# -- rules (pure) ------------------------------------------------------------------------------------

def combine(parts: Sequence[str]) -> str:
    """The verdict of a rule's parts (module docstring)."""
    parts = list(parts)
    if not parts or all(p == NOT_RUN for p in parts):
        return NOT_RUN
    if all(p == YES for p in parts):
        return HOLDS
    if all(p in (NO, NOT_RUN) for p in parts):
        return DOES_NOT_HOLD
    return PARTLY


def bootstrap_interval(values, statistic=np.median, n_resamples: int = 2000, seed: int = 0,
                       level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` (resampling ``values`` with replacement; for paired
    data pass the paired differences). ``(nan, nan)`` without values."""
    x = np.asarray(values, float)
    if x.size == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    stats = statistic(x[rng.integers(0, x.size, size=(n_resamples, x.size))], axis=1)
    a = (1 - level) / 2
    return float(np.quantile(stats, a)), float(np.quantile(stats, 1 - a))


def paired_differences(a: pd.DataFrame, b: pd.DataFrame, metric: str, require_converged: bool) -> np.ndarray:
    """``b[metric] − a[metric]`` on the instances (seed, dt) both have, both values finite (and both
    runs converged if ``require_converged``); positive where ``a`` is lower."""
    cols = ["seed", "dt", metric, "solver_converged"]
    m = a[cols].merge(b[cols], on=["seed", "dt"], suffixes=("_a", "_b"))
    ok = np.isfinite(m[f"{metric}_a"].astype(float)) & np.isfinite(m[f"{metric}_b"].astype(float))
    if require_converged:
        ok &= m["solver_converged_a"].astype(bool) & m["solver_converged_b"].astype(bool)
    m = m[ok]
    return (m[f"{metric}_b"].astype(float) - m[f"{metric}_a"].astype(float)).to_numpy()


@dataclass
class Comparison:
    """``a`` vs ``b`` on shared instances: median of ``b − a`` and its bootstrap interval."""
    n: int
    median: float
    lo: float
    hi: float
    state: str  # yes (a lower: lo > 0) / no (a higher: hi < 0) / mixed (interval contains 0 or n < min) / not run


def compare(a: pd.DataFrame, b: pd.DataFrame, metric: str, require_converged: bool, cfg) -> Comparison:
    d = paired_differences(a, b, metric, require_converged)
    if d.size == 0:
        return Comparison(0, math.nan, math.nan, math.nan, NOT_RUN)
    lo, hi = bootstrap_interval(d, np.median, int(cfg.bootstrap.n_resamples), int(cfg.bootstrap.seed), float(cfg.level))
    med = float(np.median(d))
    if d.size < int(cfg.min_pairs):
        state = MIXED
    else:
        state = YES if lo > 0 else NO if hi < 0 else MIXED
    return Comparison(int(d.size), med, lo, hi, state)


# -- selecting runs ------------------------------------------------------------------------------------

def _dt_key(dt: float) -> float:
    return round(float(dt), 9)


def select(df: pd.DataFrame, problem: str, method, protocol: str | None, dts=None, seeds=None) -> pd.DataFrame:
    """The runs of one method (``{solvers, integrator}``) on ``problem`` under ``protocol`` (None: no
    protocol override at all), newest per (dt, seed)."""
    if df.empty:
        return df
    sel = df[(df["problem"] == problem) & df["solver"].isin(list(method.solvers))
             & (df["integrator"] == method.integrator)].copy()
    protos = sel["_protocol"] if "_protocol" in sel else sel["run_name"].map(collect.protocol_of_name)
    sel = sel[protos == (protocol or "regularized")]
    sel["dt"] = sel["dt"].map(_dt_key)
    if dts is not None:
        sel = sel[sel["dt"].isin([_dt_key(d) for d in dts])]
    if seeds is not None:
        sel = sel[sel["seed"].isin(list(seeds))]
    sel = sel.sort_values(["dt", "seed", "date", "key"], na_position="first")
    return sel.drop_duplicates(["dt", "seed"], keep="last").reset_index(drop=True)


# -- the claims ------------------------------------------------------------------------------------------

def wilson(k: int, n: int, level: float) -> tuple[float, float]:
    """`runners.reporting.robustness.wilson_interval` at ``level``."""
    return wilson_interval(k, n, z=statistics.NormalDist().inv_cdf((1 + level) / 2))


def _fmt_iv(lo: float, hi: float, digits: int = 2) -> str:
    return "—" if math.isnan(lo) else f"[{lo:.{digits}f}, {hi:.{digits}f}]"


def _g(x: float) -> str:
    return "nan" if x is None or math.isnan(x) else f"{x:.3g}"


def claim_c1(runs: dict[str, pd.DataFrame], cfg, protocol: str) -> ClaimResult:
    c = cfg.C1
    g = pd.concat([runs[m] for m in c.methods], ignore_index=True)
    n, k = len(g), int(g[c.scoring].astype(bool).sum()) if len(g) else 0
    complete = all(set(runs[m]["dt"]) >= {_dt_key(d) for d in cfg.dts} for m in c.methods)
    if n == 0:
        state = NOT_RUN
    elif k == n and complete:
        state = YES
    elif k / n >= float(c.partly_min_rate):
        state = MIXED
    else:
        state = NO
    lo, hi = wilson(k, n, float(cfg.level))
    missing = "" if complete or n == 0 else "; grid incomplete"
    meas = f"{c.scoring} {k}/{n}{missing}" if n else "no runs"
    return ClaimResult("C1", protocol, combine([state]), meas, _fmt_iv(lo, hi), n,
                       {"every instance": state}, {"k": k, "n": n, "lo": lo, "hi": hi, "complete": complete})


def claim_c2(runs: dict[str, pd.DataFrame], cfg, protocol: str) -> ClaimResult:
    c = cfg.C2
    rk4, eu = runs[c.rk4], runs[c.euler]
    fails = {}
    for dt in cfg.dts:
        g = rk4[rk4["dt"] == _dt_key(dt)]
        fails[_dt_key(dt)] = (int((~g[c.scoring].astype(bool)).sum()), len(g))
    rates = [k / n if n else math.nan for k, n in fails.values()]
    if any(n == 0 for _, n in fails.values()):
        monotone = NOT_RUN if all(n == 0 for _, n in fails.values()) else MIXED
    else:
        steps_ok = all(b >= a - float(c.monotone_slack) for a, b in zip(rates, rates[1:]))
        monotone = YES if steps_ok and rates[-1] > rates[0] else NO
    ge = eu[eu["dt"] == _dt_key(c.euler_dt)]
    ke, ne = int((~ge[c.scoring].astype(bool)).sum()), len(ge)
    euler_fails = NOT_RUN if ne == 0 else YES if ke >= 1 else NO
    parts = {"RK4 fails more as Δt grows": monotone, f"Euler fails some at {1000 * c.euler_dt:g} ms": euler_fails}
    rk4_txt = ", ".join("—" if n == 0 else f"{k}/{n}" for k, n in fails.values())
    (k0, n0), (k1, n1) = fails[_dt_key(cfg.dts[0])], fails[_dt_key(cfg.dts[-1])]
    iv = [f"RK4 {1000 * cfg.dts[0]:g} ms {_fmt_iv(*wilson(k0, n0, float(cfg.level)))}",
          f"{1000 * cfg.dts[-1]:g} ms {_fmt_iv(*wilson(k1, n1, float(cfg.level)))}",
          f"Euler {_fmt_iv(*wilson(ke, ne, float(cfg.level)))}"]
    meas = (f"RK4 failures {rk4_txt} ({', '.join(f'{1000 * d:g}' for d in cfg.dts)} ms); "
            f"Euler at {1000 * c.euler_dt:g} ms {ke}/{ne}" if ne else f"RK4 failures {rk4_txt}; Euler not run")
    return ClaimResult("C2", protocol, combine(parts.values()), meas, "; ".join(iv), len(rk4) + len(eu), parts,
                       {"rk4_failures": fails, "rk4_rates": rates, "euler_failures": (ke, ne)})


def _pairs_result(claim: str, protocol: str, runs, pairs, metric: str, require_converged: bool, cfg,
                  label) -> tuple[dict[str, str], list[str], list[str], int, dict]:
    parts, meas, ivs, n, vals = {}, [], [], 0, {}
    for a, b in pairs:
        cmp = compare(runs[a], runs[b], metric, require_converged, cfg)
        name = label(a, b)
        parts[name] = cmp.state
        vals[name] = cmp
        n += cmp.n
        meas.append(f"{name}: median {b} − {a} = {_g(cmp.median)} (n={cmp.n})" if cmp.n else
                    f"{name}: no shared instance")
        ivs.append(_fmt_iv(cmp.lo, cmp.hi, 3) if cmp.n else "—")
    return parts, meas, ivs, n, vals


def claim_c3(runs, cfg, protocol: str) -> ClaimResult:
    c = cfg.C3
    parts, meas, ivs, n, vals = _pairs_result("C3", protocol, runs, c.pairs, c.metric, bool(c.require_converged), cfg,
                                              lambda a, b: f"{a} < {b}")
    return ClaimResult("C3", protocol, combine(parts.values()), "; ".join(meas), "; ".join(ivs), n, parts, vals)


def claim_c4(runs, cfg, protocol: str) -> ClaimResult:
    c = cfg.C4
    req = bool(c.require_converged)
    parts, meas, ivs, n, vals = _pairs_result("C4", protocol, runs, c.pairs, c.metric, req, cfg,
                                              lambda a, b: f"{a} < {b}")
    large = {m: r[r["dt"].isin([_dt_key(d) for d in c.large_dts])] for m, r in runs.items()}
    dts_txt = "/".join(f"{1000 * d:g}" for d in c.large_dts)
    p2, m2, i2, n2, v2 = _pairs_result("C4", protocol, large, [[c.lowest, o] for o in c.others], c.metric, req, cfg,
                                       lambda a, b: f"{a} < {b} at {dts_txt} ms")
    parts.update(p2)
    vals.update(v2)
    return ClaimResult("C4", protocol, combine(parts.values()), "; ".join(meas + m2), "; ".join(ivs + i2), n + n2,
                       parts, vals)


def claim_c5(df: pd.DataFrame, cfg) -> ClaimResult:
    c = cfg.C5
    g = select(df, c.problem, c.method, None, dts=[c.dt])
    n, k = len(g), int(g["solver_converged"].astype(bool).sum()) if len(g) else 0
    state = NOT_RUN if n == 0 else YES if k == n else NO if k == 0 else MIXED
    its = ", ".join(str(int(i)) for i in g["iterations"]) if n else ""
    meas = f"converged {k}/{n}" + (f" (iterations {its})" if n else "")
    return ClaimResult("C5", TASK_DEFAULT, combine([state]), meas, _fmt_iv(*wilson(k, n, float(cfg.level))), n,
                       {"converges": state}, {"k": k, "n": n})


def primal_flat(trace: Sequence[Mapping], last_iterates: int, flat_ratio: float) -> tuple[bool | None, float]:
    """Whether ``‖c‖∞`` before the last ``last_iterates`` entries of ``trace`` stays ≥ ``flat_ratio`` × its
    first value; with the ratio min/first (None, nan when the trace is too short or has no residuals)."""
    p = np.array([math.nan if e.get("primal_residual") is None else float(e["primal_residual"]) for e in trace])
    before = p[:max(len(p) - last_iterates, 0)]
    before = before[np.isfinite(before)]
    if before.size < 2 or before[0] <= 0:
        return None, math.nan
    ratio = float(before.min() / before[0])
    return ratio >= flat_ratio, ratio


def claim_c6(df: pd.DataFrame, cfg, traces: Mapping[str, Sequence[Mapping]] | None) -> ClaimResult:
    c = cfg.C6
    g = select(df, c.problem, c.method, None, dts=[c.dt])
    if g.empty:
        parts = {"converges": NOT_RUN, "about 30 iterations": NOT_RUN, "primal flat until the end": NOT_RUN}
        return ClaimResult("C6", TASK_DEFAULT, NOT_RUN, "not run", "—", 0, parts, {})
    run = g.sort_values(["date", "key"], na_position="first").iloc[-1]  # the newest: the figure's run
    converged, its = bool(run["solver_converged"]), int(run["iterations"])
    lo_it, hi_it = (int(v) for v in c.iterations)
    trace = None if traces is None else traces.get(run["key"])
    flat, ratio = (None, math.nan) if trace is None else primal_flat(trace, int(c.last_iterates), float(c.flat_ratio))
    if not converged:  # the iteration count and the trace's shape are claims about a converged run
        parts = {"converges": NO, "about 30 iterations": NOT_RUN, "primal flat until the end": NOT_RUN}
    else:
        parts = {"converges": YES, "about 30 iterations": YES if lo_it <= its <= hi_it else NO,
                 "primal flat until the end": NOT_RUN if flat is None else YES if flat else NO}
    flat_txt = ("trace not available" if trace is None else
                f"min ‖c‖∞ before the last {int(c.last_iterates)} iterates = {_g(ratio)} × the first")
    meas = f"{'converged' if converged else run['status']} in {its} iterations; {flat_txt}"
    k = int(converged)
    return ClaimResult("C6", TASK_DEFAULT, combine(parts.values()), meas, _fmt_iv(*wilson(k, 1, float(cfg.level))), 1, parts,
                       {"iterations": its, "flat_ratio": ratio, "key": run["key"]})


def load_config(path: str | Path = CONFIG):
    return OmegaConf.load(path)


def read_as(cfg, reading: str):
    """``cfg`` with every method whose solvers are the placeholder ``IDDP`` made the reading's: its solver,
    and its integrator through the reading's ``integrators`` map (Table I's default Euler row integrates
    Euler's scheme in inverse-dynamics rows, ``euler_inverse``)."""
    r = cfg.readings[reading]
    out = OmegaConf.create(OmegaConf.to_container(cfg))
    subs = dict(r.get("integrators") or {})
    for m in [*out.methods.values(), out.C5.method, out.C6.method]:
        if list(m.solvers) == [IDDP]:
            m.solvers = [str(r.solver)]
            m.integrator = subs.get(str(m.integrator), str(m.integrator))
    return out


def evaluate(df: pd.DataFrame, cfg=None, traces: Mapping[str, Sequence[Mapping]] | None = None) -> list[ClaimResult]:
    """Every claim under every protocol of ``cfg`` (C1–C4), then C5 and C6 (task defaults); the claims on
    IDDP once per reading of ``cfg.readings``, C2 (Crocoddyl alone) once. Ordered claim, protocol, reading."""
    cfg = load_config() if cfg is None else cfg
    seeds = range(int(cfg.seeds.start), int(cfg.seeds.stop))
    if len(df):
        df = df.assign(_protocol=df["run_name"].map(collect.protocol_of_name))  # parsed once, not per method
    out = []
    for i, reading in enumerate(cfg.readings):
        rc = read_as(cfg, str(reading))
        for protocol in cfg.protocols:
            runs = {name: select(df, rc.problem, m, str(protocol), rc.dts, seeds) for name, m in rc.methods.items()}
            mine = [claim_c1(runs, rc, str(protocol)), claim_c3(runs, rc, str(protocol)),
                    claim_c4(runs, rc, str(protocol))]
            out += [replace(r, reading=str(reading)) for r in mine]
            if i == 0:
                out.append(claim_c2(runs, rc, str(protocol)))
        out += [replace(claim_c5(df, rc), reading=str(reading)), replace(claim_c6(df, rc, traces), reading=str(reading))]
    order = {"protocols": {str(p): k for k, p in enumerate([*cfg.protocols, TASK_DEFAULT])},
             "readings": {str(r): k for k, r in enumerate([*cfg.readings, NO_READING])}}
    return sorted(out, key=lambda r: (r.claim, order["protocols"][r.protocol], order["readings"][r.reading]))


def load_traces(df: pd.DataFrame, records_dir: str | Path, cfg=None) -> dict[str, list]:
    """The traces the claims read (C6's run of every reading), from ``records_dir/<key>.json``; missing files
    are skipped."""
    cfg = load_config() if cfg is None else cfg
    keys = []
    for reading in cfg.readings:
        c6 = read_as(cfg, str(reading)).C6
        g = select(df, c6.problem, c6.method, None, dts=[c6.dt])
        keys += list(g["key"]) if len(g) else []
    out = {}
    for key in keys:
        try:
            out[key] = json.loads((Path(records_dir) / f"{key}.json").read_text())["trace"]
        except (OSError, json.JSONDecodeError, KeyError):
            continue
    return out


# -- rendering -------------------------------------------------------------------------------------------

def markdown(results: Sequence[ClaimResult], level: float = 0.95) -> str:
    """The claims table: claim, the paper's sentence, protocol, IDDP (the reading), measurement, interval, n,
    verdict."""
    esc = lambda s: str(s).replace("|", "\\|")  # noqa: E731
    lines = [f"| claim | the paper | protocol | IDDP | measurement | {100 * level:g} % interval | n | verdict |",
             "|---|---|---|---|---|---|---:|---|"]
    for r in results:
        lines.append("| " + " | ".join(esc(x) for x in (r.claim, CLAIMS[r.claim], r.protocol, r.reading,
                                                          r.measurement, r.interval, r.n, f"**{r.verdict}**")) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from runners.reporting import tables

    ap = argparse.ArgumentParser(prog="python -m runners.reporting.claims", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", default=str(collect.DEFAULT_OUT))
    ap.add_argument("--records", default=str(collect.DEFAULT_RECORDS))
    ap.add_argument("--config", default=str(CONFIG))
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--seeds", default=None, metavar="START:STOP",
                    help="judge the claims on START <= seed < STOP instead of the config's `seeds`")
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    if args.seeds is not None:
        try:
            start, stop = (int(v) for v in args.seeds.split(":"))
        except ValueError:
            print(f"--seeds must be START:STOP with integers, got {args.seeds!r}", file=sys.stderr)
            return 2
        if not 0 <= start < stop:
            print(f"--seeds needs 0 <= START < STOP, got {args.seeds!r}", file=sys.stderr)
            return 2
        cfg.seeds.start, cfg.seeds.stop = start, stop
    df = tables.load_runs(args.runs, args.records)
    text = markdown(evaluate(df, cfg, load_traces(df, args.records, cfg)), float(cfg.level))
    records._atomic_write(Path(args.out), lambda f: f.write(text.encode()))
    print(text, end="")
    print(f"-> {args.out} ({len(df)} runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
