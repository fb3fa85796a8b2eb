"""Where `make tables`' time goes: per experiment and per method, the core-seconds its runs took.

    python -m runners.reporting.timing [--out results/timing.md] [--top K]

Reads each experiment's manifest (`runners.manifest`: the record keys its sweep produced) and those
records' clocks: ``solve_time_s`` (the iterations) and ``wall_time_s`` (the whole plug-in call:
transcription, code loading, prepare and solve). Per method (solver × integrator × protocol) it
gives the runs, the solve and wall core-seconds, their share of the experiment, and the
median solve per run; per experiment, the span from the first run's start to the last run's
end (from the records' finish times), which is close to the sweep's elapsed time without
Hydra's start-up. What a run costs outside its wall clock (Hydra's per-job composition, the
MuJoCo replay, writing the record: ~0.15 s a job here) is the span's remainder.

Timings are of this machine at that hour: the file goes to ``results/`` (not ``paper/``), with the
CPU and the records' dates. A record missing from the cache is listed as missing, not as 0 s.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from runners import records
from runners.manifest import MANIFESTS, RECORDS

DEFAULT_OUT = records.ROOT / "results" / "timing.md"


@dataclass
class MethodTime:
    """The runs of one method within one experiment."""

    runs: int = 0
    solve_s: float = 0.0
    wall_s: float = 0.0
    solves: list[float] = field(default_factory=list)


@dataclass
class ExperimentTime:
    name: str
    methods: dict[str, MethodTime]
    missing: int
    span_s: float | None
    cpus: set[str]

    @property
    def wall_s(self) -> float:
        return sum(m.wall_s for m in self.methods.values())

    @property
    def solve_s(self) -> float:
        return sum(m.solve_s for m in self.methods.values())

    @property
    def runs(self) -> int:
        return sum(m.runs for m in self.methods.values())


def method_label(rec: dict) -> str:
    """``solver · integrator`` and the run name's overrides, ``[protocol=…,…]`` (`records.name_overrides`)."""
    c = rec["config"]
    overrides = records.name_overrides(rec.get("run_name", ""))
    return f"{c['solver']} · {c['integrator']}" + (f" [{','.join(f'{k}={v}' for k, v in overrides.items())}]"
                                                    if overrides else "")


def experiment_time(manifest: Path, records_dir: Path = RECORDS) -> ExperimentTime:
    """The clocks of the records ``manifest`` lists (a record not in ``records_dir`` counts as missing)."""
    m = json.loads(manifest.read_text())
    methods: dict[str, MethodTime] = {}
    missing, starts, ends, cpus = 0, [], [], set()
    for key in m["keys"]:
        path = records_dir / f"{key}.json"
        if not path.exists():
            missing += 1
            continue
        rec = json.loads(path.read_text())
        wall, solve = rec.get("wall_time_s"), rec.get("solve_time_s")
        t = methods.setdefault(method_label(rec), MethodTime())
        t.runs += 1
        t.wall_s += float(wall or 0.0)
        t.solve_s += float(solve or 0.0)
        t.solves.append(float(solve or 0.0))
        prov = rec.get("provenance", {})
        cpus.add(str(prov.get("cpu", "?")))
        if prov.get("date") and wall is not None:
            end = datetime.fromisoformat(prov["date"]).timestamp()
            ends.append(end)
            starts.append(end - float(wall))
    span = (max(ends) - min(starts)) if ends else None
    return ExperimentTime(m.get("experiment", manifest.stem), methods, missing, span, cpus)


def _pct(part: float, whole: float) -> str:
    return f"{100.0 * part / whole:.0f} %" if whole > 0 else "–"


def report(experiments: list[ExperimentTime], top: int | None = None) -> str:
    """Markdown: one summary table (every experiment), then each experiment's methods, costliest first."""
    total_wall = sum(e.wall_s for e in experiments)
    cpus = sorted(set().union(*(e.cpus for e in experiments))) if experiments else []
    lines = ["# Where the time of the sweeps goes", "",
             f"Core-seconds from the records' own clocks (CPU: {', '.join(cpus) or 'unknown'}); "
             "`wall` = transcription, code loading, prepare and solve; `span` = first run's start to last run's end.",
             "", "| experiment | runs | missing | solve [core-s] | wall [core-s] | share of all wall | span [s] |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for e in experiments:
        span = f"{e.span_s:.0f}" if e.span_s is not None else "–"
        lines.append(f"| {e.name} | {e.runs} | {e.missing} | {e.solve_s:.1f} | {e.wall_s:.1f} | "
                     f"{_pct(e.wall_s, total_wall)} | {span} |")
    for e in experiments:
        lines += ["", f"## {e.name}", "", "| method | runs | solve [core-s] | wall [core-s] | share of the experiment's wall "
                  "| median solve per run [s] |", "|---|---:|---:|---:|---:|---:|"]
        ranked = sorted(e.methods.items(), key=lambda kv: -kv[1].wall_s)
        for label, t in ranked[:top] if top else ranked:
            lines.append(f"| {label} | {t.runs} | {t.solve_s:.1f} | {t.wall_s:.1f} | {_pct(t.wall_s, e.wall_s)} | "
                         f"{statistics.median(t.solves):.3f} |")
        if top and len(ranked) > top:
            rest = ranked[top:]
            lines.append(f"| ({len(rest)} more) | {sum(t.runs for _, t in rest)} | {sum(t.solve_s for _, t in rest):.1f} "
                         f"| {sum(t.wall_s for _, t in rest):.1f} | {_pct(sum(t.wall_s for _, t in rest), e.wall_s)} | |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--manifests", type=Path, default=MANIFESTS)
    ap.add_argument("--records", type=Path, default=RECORDS)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--top", type=int, default=None, help="methods listed per experiment (default: all)")
    args = ap.parse_args(argv)
    if args.top is not None and args.top < 1:
        ap.error(f"--top must be >= 1, got {args.top}")
    manifests = sorted(args.manifests.glob("*.json"))
    if not manifests:
        print(f"no manifests in {args.manifests}: run `make tables` (or a sweep with `runners.manifest write`) first",
              file=sys.stderr)
        return 1
    experiments = [experiment_time(p, args.records) for p in manifests]
    text = report(experiments, args.top)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"-> {args.out} ({sum(e.runs for e in experiments)} runs, {sum(e.wall_s for e in experiments):.0f} core-s of wall)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
