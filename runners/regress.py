"""Convergence regression check: run a fixed subset, compare with the committed baseline.

    python -m runners.regress              # run configs/experiment/regress.yaml, compare, exit 1 on a regression
    python -m runners.regress --update     # run and rewrite results/baseline/regress.json (prints the diff)
    python -m runners.regress --records D  # compare the records already in D (no solving)

Rules (tolerances in the experiment file): a run that succeeded must still succeed;
iterations may grow by at most max(2, 10 %); the task cost by at most 1e-6 relative;
the constraint violation must stay under the task tolerance. Improvements are
reported, never failures.
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENT = ROOT / "configs" / "experiment" / "regress.yaml"
BASELINE = ROOT / "results" / "baseline" / "regress.json"
#: what the baseline keeps of each run
FIELDS = ("status", "success", "iterations", "cost", "max_constraint_violation", "max_dynamics_defect",
          "primal_residual", "dual_residual")


@dataclass
class Row:
    run: str
    metric: str
    baseline: object
    now: object
    verdict: str  # "" | "regression" | "improvement"


def load_experiment(path: Path = EXPERIMENT) -> dict:
    cfg = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    if "regress" not in cfg or "sweeps" not in cfg["regress"]:
        raise SystemExit(f"{path}: expected a `regress.sweeps` list of override lists")
    return cfg["regress"]


def run_sweeps(sweeps: list[list[str]], records_dir: Path, launcher: str) -> None:
    """Each sweep is one Hydra multirun of runners.solve into ``records_dir`` (always recomputed)."""
    for i, overrides in enumerate(sweeps):
        cmd = [sys.executable, "-m", "runners.solve", "-m", *overrides, f"records_dir={records_dir}",
               "force=true", "verbose=false", f"hydra/launcher={launcher}",
               f"hydra.sweep.dir={records_dir.parent / 'multirun' / str(i)}"]
        print("$ " + " ".join(cmd[1:]), flush=True)
        proc = subprocess.run(cmd, cwd=ROOT)
        if proc.returncode != 0:
            raise SystemExit(f"regression sweep {i} failed to run (exit {proc.returncode}): {' '.join(overrides)}")


def summarize(records_dir: Path) -> dict[str, dict]:
    """Run name -> the baseline fields, from the records in ``records_dir``."""
    from runners.records import read_record

    out = {}
    for path in sorted(records_dir.glob("*.json")):
        rec = read_record(path)
        last = (rec.get("trace") or [{}])[-1]
        out[rec["run_name"]] = {
            "status": rec["status"], "success": bool(rec["success"]), "iterations": int(rec["iterations"]),
            "cost": _num(rec.get("cost")), "max_constraint_violation": _num(rec.get("max_constraint_violation")),
            "max_dynamics_defect": _num(rec.get("max_dynamics_defect")),
            "primal_residual": _num(last.get("primal_residual")), "dual_residual": _num(last.get("dual_residual")),
            "tolerance": _num(rec["config"].get("options", {}).get("problem", {}).get("tolerance")),
        }
    return out


def _num(x):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(x) else x


def compare(baseline: dict[str, dict], now: dict[str, dict], tol: dict) -> list[Row]:
    """Every metric of every baseline run, baseline → now, with regressions and improvements marked."""
    rows: list[Row] = []
    for name in sorted(set(baseline) | set(now)):
        b, n = baseline.get(name), now.get(name)
        if b is None:
            rows.append(Row(name, "run", "absent", "new", ""))
            continue
        if n is None:
            rows.append(Row(name, "run", "present", "missing", "regression"))
            continue
        for metric in FIELDS:
            bv, nv, verdict = b.get(metric), n.get(metric), ""
            if metric == "success" and bv and not nv:
                verdict = "regression"
            elif metric == "success" and not bv and nv:
                verdict = "improvement"
            elif metric == "iterations" and bv is not None and nv is not None:
                allowed = max(tol["iterations_abs"], math.ceil(tol["iterations_rel"] * bv))
                verdict = "regression" if nv > bv + allowed else ("improvement" if nv < bv else "")
            elif metric == "cost" and bv is not None and nv is not None and b.get("success"):
                rel = (nv - bv) / max(abs(bv), 1e-12)
                verdict = "regression" if rel > tol["cost_rel"] else ("improvement" if rel < -tol["cost_rel"] else "")
            elif metric == "max_constraint_violation" and b.get("success"):
                limit = n.get("tolerance") or b.get("tolerance") or tol["constraint_default"]
                if nv is None or nv > limit:
                    verdict = "regression"
            rows.append(Row(name, metric, bv, nv, verdict))
    return rows


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def render(rows: list[Row]) -> str:
    widths = [max(len(r.run) for r in rows), 24, 14, 14]
    lines = [f"{'run':<{widths[0]}}  {'metric':<{widths[1]}}  {'baseline':>{widths[2]}}  →  {'now':<{widths[3]}}  verdict"]
    for r in rows:
        mark = {"regression": "REGRESSION ✗", "improvement": "improved ✓"}.get(r.verdict, "")
        lines.append(f"{r.run:<{widths[0]}}  {r.metric:<{widths[1]}}  {_fmt(r.baseline):>{widths[2]}}  →  "
                     f"{_fmt(r.now):<{widths[3]}}  {mark}")
    return "\n".join(lines)


def _versions() -> dict:
    from runners.records import provenance

    p = provenance()
    return {"packages": p.get("packages"), "git_sha": p.get("git_sha"), "code_version": p.get("code_version"),
            "date": p.get("date")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--update", action="store_true", help="rewrite the baseline from this run")
    ap.add_argument("--records", type=Path, help="compare the records in this directory instead of solving")
    ap.add_argument("--baseline", type=Path, default=BASELINE)
    ap.add_argument("--experiment", type=Path, default=EXPERIMENT)
    ap.add_argument("--launcher", default="local", help="hydra/launcher for the sweeps (local = joblib, all cores)")
    args = ap.parse_args(argv)
    exp = load_experiment(args.experiment)
    tol = exp["tolerances"]
    if args.records is not None:
        now = summarize(args.records)
    else:
        with tempfile.TemporaryDirectory(prefix="iddp-regress-") as tmp:
            rec_dir = Path(tmp) / "records"
            run_sweeps(exp["sweeps"], rec_dir, args.launcher)
            now = summarize(rec_dir)
    if args.update:
        old = json.loads(args.baseline.read_text())["runs"] if args.baseline.exists() else {}
        if old:
            print(render(compare(old, now, tol)))
        args.baseline.parent.mkdir(parents=True, exist_ok=True)
        payload = {"made_with": _versions(), "tolerances": tol, "runs": now}
        args.baseline.write_text(json.dumps(payload, indent=1, sort_keys=True) + "\n")
        print(f"baseline written: {args.baseline} ({len(now)} runs)")
        return 0
    if not args.baseline.exists():
        print(f"no baseline at {args.baseline}: run `make regress-update` first", file=sys.stderr)
        return 2
    base = json.loads(args.baseline.read_text())
    rows = compare(base["runs"], now, tol)
    print(render(rows))
    bad = [r for r in rows if r.verdict == "regression"]
    better = [r for r in rows if r.verdict == "improvement"]
    print(f"\n{len(now)} runs, {len(bad)} regressions, {len(better)} improvements "
          f"(baseline made with {base.get('made_with', {}).get('git_sha', '?')})")
    regressed = {r.run for r in bad}
    for r in bad:
        print(f"REGRESSION: {r.run}: {r.metric} {_fmt(r.baseline)} → {_fmt(r.now)}", file=sys.stderr)
    # the plain closing line CI reads: runs without / with a regression
    print(f"regress: {len(set(base['runs']) | set(now)) - len(regressed)} passed, {len(regressed)} failed")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
