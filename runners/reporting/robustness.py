"""Summary of the robustness experiment (`configs/experiment/robustness.yaml`).

    python -m runners.reporting.robustness [records_dir] [--out paper/tables/robustness.md]

One row per protocol × initial guess × solver × variant × integrator × Δt over the UR5 records found
(the variant: the run's other overrides, e.g. ``solver.dynamics_row_scaling=jacobian``; ``—`` for none): runs,
solved (the solver converged with every hard constraint and the dynamics met to the
task tolerance) with a 95 % Wilson interval, median and 90th-percentile iterations of
the solved runs, median solve time, and the failure modes by status. A record's
protocol is read from its problem options: the protocol whose YAML
(`configs/protocol/*.yaml`) they match, so a run made with the equivalent overrides
counts too.
"""
from __future__ import annotations

import argparse
import math
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from runners import records

PROTOCOL_DIR = records.ROOT / "configs" / "protocol"
#: run-name overrides that are columns of their own, not part of a row's variant
_CELL_KEYS = ("protocol", "problem.initial_guess")
DEFAULT_RECORDS = records.ROOT / "results" / "records"


def wilson_interval(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion ``k/n`` (``(nan, nan)`` when ``n = 0``)."""
    if n == 0:
        return float("nan"), float("nan")
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def protocol_overrides(protocol_dir: Path = PROTOCOL_DIR) -> dict[str, dict]:
    """``{name: problem options the protocol sets}`` from the protocol YAMLs (with those of the limits
    group it selects, ``override /limits: <name>`` in its defaults, configs/limits/)."""
    out = {}
    for path in sorted(protocol_dir.glob("*.yaml")):
        cfg = OmegaConf.to_container(OmegaConf.load(path))
        over = {}
        for entry in cfg.get("defaults") or []:
            if isinstance(entry, dict) and "override /limits" in entry and entry["override /limits"]:
                lim = OmegaConf.to_container(OmegaConf.load(protocol_dir.parent / "limits" / f"{entry['override /limits']}.yaml"))
                over.update(lim.get("problem") or {})
        over.update(cfg.get("problem") or {})
        out[str(cfg.get("protocol_name", path.stem))] = over
    return out


def protocol_of(problem_options: dict, protocols: dict[str, dict]) -> str | None:
    """The most specific protocol whose every override the options match (None: no protocol matches);
    a run with limits (``problem.limits``) only matches a protocol that sets them."""
    best, size = None, -1
    for name, over in protocols.items():
        if problem_options.get("limits") and not over.get("limits"):
            continue
        if all(_same(problem_options.get(k), v) for k, v in over.items()) and len(over) > size:
            best, size = name, len(over)
    return best


def _same(a, b) -> bool:
    if isinstance(b, (list, tuple)):
        return isinstance(a, (list, tuple)) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(b, (int, float)) and isinstance(a, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=1e-15)
    return a == b


def summarize(recs: list[dict], protocols: dict[str, dict], seeds: range | None = None) -> list[dict]:
    """Rows of the summary table (see the module docstring), sorted; ``seeds``: only these instances."""
    latest: dict[str, dict] = {}  # one record per configuration: the newest (the key also hashes the code version)
    for rec in recs:
        if seeds is not None and rec["config"]["seed"] not in seeds:
            continue
        ck = records.canonical_json(rec["config"])
        if ck not in latest or rec.get("provenance", {}).get("date", "") >= latest[ck].get("provenance", {}).get("date", ""):
            latest[ck] = rec
    cells: dict[tuple, list[dict]] = defaultdict(list)
    for rec in latest.values():
        cfg = rec["config"]
        if cfg["problem"] != "ur5_waypoints":
            continue
        proto = protocol_of(cfg["options"]["problem"], protocols)
        if proto is None:
            continue
        guess = cfg["options"]["problem"].get("initial_guess", "rest")  # records older than the key: rest
        over = records.name_overrides(rec.get("run_name", ""))
        variant = ",".join(f"{k}={v}" for k, v in sorted(over.items()) if k not in _CELL_KEYS) or "—"
        cells[(proto, guess, cfg["solver"], variant, cfg["integrator"], float(cfg["dt"]))].append(rec)
    rows = []
    # within a protocol the default guess and the default options first
    for (proto, guess, solver, variant, integ, dt), rs in sorted(
            cells.items(), key=lambda kv: (kv[0][0], kv[0][1] != "rest", kv[0][2], kv[0][3] != "—", kv[0][3:])):
        solved = [r for r in rs if r["success"]]
        its = np.array([r["iterations"] for r in solved], float)
        times = np.array([r.get("solve_time_s") or float("nan") for r in solved], float)
        lo, hi = wilson_interval(len(solved), len(rs))
        fails = Counter(r["status"] if not r["success"] and r["status"] != "converged" else "constraints"
                        for r in rs if not r["success"])
        rows.append(dict(protocol=proto, guess=guess, solver=solver, variant=variant, integrator=integ, dt=dt,
                         n=len(rs), solved=len(solved),
                         lo=lo, hi=hi, median_iter=float(np.median(its)) if its.size else float("nan"),
                         p90_iter=float(np.percentile(its, 90)) if its.size else float("nan"),
                         median_time=float(np.nanmedian(times)) if its.size else float("nan"),
                         failures=dict(sorted(fails.items()))))
    return rows


def markdown(rows: list[dict]) -> str:
    head = ("| protocol | guess | solver | variant | integrator | Δt [ms] | solved | 95 % interval | median it. | p90 it. "
            "| median solve [s] | failures |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        fails = ", ".join(f"{k} {v}" for k, v in r["failures"].items()) or "—"
        lines.append(f"| {r['protocol']} | {r['guess']} | {r['solver']} | {r['variant']} | {r['integrator']} | {1000 * r['dt']:g} | "
                     f"{r['solved']}/{r['n']} | [{r['lo']:.2f}, {r['hi']:.2f}] | {r['median_iter']:.0f} | "
                     f"{r['p90_iter']:.0f} | {r['median_time']:.3f} | {fails} |")
    return head + "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runners.reporting.robustness", description=__doc__.split("\n\n")[0])
    ap.add_argument("records_dir", nargs="?", default=str(DEFAULT_RECORDS))
    ap.add_argument("--out", default=None, help="also write the table to this Markdown file")
    ap.add_argument("--seeds", default=None, metavar="START:STOP",
                    help="only the instances with START <= seed < STOP (e.g. 0:10, the paper's seeds; 100:200)")
    args = ap.parse_args(argv)
    if not Path(args.records_dir).is_dir():
        print(f"records_dir {args.records_dir!r} is not a directory", file=sys.stderr)
        return 2
    recs = records.read_records(args.records_dir)
    seeds = None
    if args.seeds:
        try:
            start, stop = (int(v) for v in args.seeds.split(":"))
        except ValueError:
            print(f"--seeds must be START:STOP with integers, got {args.seeds!r}", file=sys.stderr)
            return 2
        seeds = range(start, stop)
    return emit(markdown(summarize(recs, protocol_overrides(), seeds)), args.out)


def emit(text: str, out: str | None) -> int:
    """Print a summary table, and write it to ``out`` too (atomically) when given; exit code 0."""
    print(text, end="")
    if out:
        records._atomic_write(Path(out), lambda f: f.write(text.encode()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
