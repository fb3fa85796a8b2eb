"""The limits table: solvers on the UR5 task with its torque, joint-speed and joint-position limits.

    python -m runners.reporting.limits_report [records_dir] [--out paper/tables/limits.md]

One row per solver × integrator × Δt over the records of ``protocol=limited`` (`+experiment=limits`):
solved (the harness's ``success``: converged, every waypoint, the dynamics **and every bound** met to
the task tolerance) with a 95 % Wilson interval, median iterations of the solved runs, median cost
of the solved runs, how many of them reach IPOPT's cost to 1e-4 (relative; the instances both
solve with the same integrator: a different value is another local minimum, or a penalty solver's
offset), the worst bound violation (``max_bound_violation``) over every run with a trajectory, and
the MuJoCo replay of the plan with the torque limits as the motors' ``ctrlrange``: the joint-speed
violation at the nodes (median and worst over the solved plans) and the median waypoint error, both with
the solver's feedback gains.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from runners import records
from runners.reporting.collect import protocol_of_name
from runners.reporting.robustness import DEFAULT_RECORDS, emit, wilson_interval

PROTOCOL = "limited"
PROBLEM = "ur5_waypoints"
#: the reference for the cost column: IPOPT (interior point, native bounds) with the same integrator
REFERENCE_SOLVER = "ipopt"
COST_RTOL = 1e-4
#: row order (solvers not listed come after, alphabetically)
ORDER = ("iddp_paper", "iddp", "iddp_feasible", "ipopt", "fatrop", "crocoddyl_fddp", "csqp", "ddp")


def limited_runs(recs: list[dict]) -> dict[tuple, dict]:
    """``{(solver, integrator, dt, seed): record}`` of the limited protocol, newest per key."""
    out: dict[tuple, dict] = {}
    for r in recs:
        cfg = r.get("config", {})
        if cfg.get("problem") != PROBLEM or protocol_of_name(r.get("run_name", "")) != PROTOCOL:
            continue
        key = (cfg["solver"], cfg["integrator"], round(float(cfg["dt"]), 9), int(cfg["seed"]))
        if key not in out or r.get("provenance", {}).get("date", "") >= out[key].get("provenance", {}).get("date", ""):
            out[key] = r
    return out


def records_of(df, records_dir: str | Path) -> list[dict]:
    """The records of the collected runs ``df`` that belong to the limited protocol (read from ``records_dir``)."""
    if df is None or len(df) == 0:
        return []
    return records.read_keys(records_dir, df.loc[df["run_name"].map(protocol_of_name) == PROTOCOL, "key"])


def _replay(rec: dict, key: str) -> float:
    fb = (rec.get("replay") or {}).get("feedback") or {}
    if key == "velocity_limit":
        return float((fb.get("replay_constraint_errors") or {}).get("velocity_limit", math.nan))
    return float(fb.get(key, math.nan))


def _finite(values) -> np.ndarray:
    a = np.asarray([v for v in values if v is not None], float)
    return a[np.isfinite(a)]


def summarize(recs: list[dict]) -> list[dict]:
    runs = limited_runs(recs)
    ref = {(i, dt, s): r for (sv, i, dt, s), r in runs.items() if sv == REFERENCE_SOLVER and r.get("success")}
    cells: dict[tuple, list] = {}
    for (sv, integ, dt, seed), r in runs.items():
        cells.setdefault((sv, integ, dt), []).append((seed, r))
    rank = {s: i for i, s in enumerate(ORDER)}
    rows = []
    for (sv, integ, dt), items in sorted(cells.items(), key=lambda kv: (rank.get(kv[0][0], len(ORDER)), kv[0])):
        solved = [(s, r) for s, r in items if r.get("success")]
        lo, hi = wilson_interval(len(solved), len(items))
        same = [abs(r["cost"] - ref[(integ, dt, s)]["cost"]) <= COST_RTOL * abs(ref[(integ, dt, s)]["cost"])
                for s, r in solved if (integ, dt, s) in ref]
        bound = _finite(r.get("max_bound_violation") for _, r in items)
        speed = _finite(_replay(r, "velocity_limit") for _, r in solved)
        wp = _finite(_replay(r, "replay_waypoint_error") for _, r in solved)
        its = _finite(r.get("iterations") for _, r in solved)
        costs = _finite(r.get("cost") for _, r in solved)
        rows.append(dict(
            solver=sv, integrator=integ, dt=dt, n=len(items), solved=len(solved), lo=lo, hi=hi,
            median_iter=float(np.median(its)) if its.size else math.nan,
            median_cost=float(np.median(costs)) if costs.size else math.nan,
            same_cost=sum(same), compared=len(same) if sv != REFERENCE_SOLVER else None,
            worst_bound=float(bound.max()) if bound.size else math.nan,
            replay_speed=float(np.median(speed)) if speed.size else math.nan,
            replay_speed_worst=float(speed.max()) if speed.size else math.nan,
            replay_waypoint_mm=1e3 * float(np.median(wp)) if wp.size else math.nan,
            failures=_failures(items)))
    return rows


def _failures(items) -> str:
    counts: dict[str, int] = {}
    for _, r in items:
        if r.get("success"):
            continue
        why = r.get("status", "?") if r.get("status") != "converged" else "limits/constraints"
        counts[why] = counts.get(why, 0) + 1
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) or "—"


def _num(x: float, fmt: str) -> str:
    return "—" if not math.isfinite(x) else format(x, fmt)


def markdown(rows: list[dict]) -> str:
    if not rows:
        return ("No run of `protocol=limited` in these records: `python -m runners.solve -m +experiment=limits` "
                "(or `make tables`).\n")
    head = ("| solver | integrator | Δt [ms] | solved | 95 % interval | median it. | median cost | cost = IPOPT's "
            "| worst bound violation | replay: speed violation [rad/s], median (worst) | replay: median waypoint error [mm] "
            "| failures |\n|---|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---|\n")
    lines = []
    for r in rows:
        same = "ref." if r["compared"] is None else f"{r['same_cost']}/{r['compared']}" if r["compared"] else "—"
        lines.append(f"| {r['solver']} | {r['integrator']} | {1000 * r['dt']:g} | {r['solved']}/{r['n']} | "
                     f"[{r['lo']:.2f}, {r['hi']:.2f}] | {_num(r['median_iter'], '.0f')} | "
                     f"{_num(r['median_cost'], '.4g')} | {same} | {_num(r['worst_bound'], '.1e')} | "
                     f"{_num(r['replay_speed'], '.2g')} ({_num(r['replay_speed_worst'], '.2g')}) | "
                     f"{_num(r['replay_waypoint_mm'], '.3g')} | {r['failures']} |")
    notes = ("\n`solved`: converged with every waypoint, the dynamics and every bound met to 1e-6 (the harness's "
             "`success`). `cost = IPOPT's`: solved instances whose cost is IPOPT's (same integrator, same seed, "
             f"solved by IPOPT) to {COST_RTOL:g} relative; the others end at another KKT point of the (non-convex) "
             "problem or, for a penalty solver, at a penalized optimum. `worst bound violation`: over every run with a trajectory (failures "
             "included). Replay columns: solved plans replayed in MuJoCo at 1 ms with the solver's feedback gains, the "
             "torques saturated at the motors' `ctrlrange` (the effort limits); a speed violation there is the "
             "tracking error of the feedback, not of the plan.\n")
    return head + "\n".join(lines) + "\n" + notes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runners.reporting.limits_report", description=__doc__.split("\n\n")[0])
    ap.add_argument("records_dir", nargs="?", default=str(DEFAULT_RECORDS))
    ap.add_argument("--out", default=None, help="also write the table to this Markdown file")
    args = ap.parse_args(argv)
    if not Path(args.records_dir).is_dir():
        print(f"records_dir {args.records_dir!r} is not a directory", file=sys.stderr)
        return 2
    return emit(markdown(summarize(records.read_records(args.records_dir))), args.out)


if __name__ == "__main__":
    sys.exit(main())
