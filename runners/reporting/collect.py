"""Gather run records into one table (one row per run).

    python -m runners.reporting.collect [records_dir] [out.parquet] [--all]

Defaults: ``results/records`` → ``results/runs.parquet``. Every record is
validated on load (a malformed file is an error naming it). Config columns
(problem, integrator, solver, dt, seed, N) are flattened next to every scalar
metric, ``n_trace`` and a few provenance fields; per-term constraint errors
become ``constraint_error.<term>`` columns.

Records of the same configuration produced by different code versions (the
cache key includes the code version, so an edit leaves the old records in
place) are reduced to the newest one unless ``--all`` / ``latest_only=False``.
"""
from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

import pandas as pd

from runners import records

CONFIG_COLUMNS = ("problem", "integrator", "solver", "dt", "seed", "N")
METRIC_COLUMNS = ("status", "success", "solver_converged", "iterations", *records.NUMERIC_METRICS)
PROVENANCE_COLUMNS = ("date", "git_sha", "code_version", "hostname", "cpu")
COLUMNS = ("key", "config_key", "run_name", *CONFIG_COLUMNS, *METRIC_COLUMNS, "n_trace", "message",
           *PROVENANCE_COLUMNS)
_DTYPES = {
    "dt": "float64", "seed": "int64", "N": "Int64", "iterations": "int64", "n_trace": "int64",
    "success": "bool", "solver_converged": "bool",
    **{c: "float64" for c in records.NUMERIC_METRICS},
}
DEFAULT_RECORDS = records.ROOT / "results" / "records"
DEFAULT_OUT = records.ROOT / "results" / "runs.parquet"


def config_key(config: dict) -> str:
    """Hash of the resolved config alone (same run, any code version)."""
    return hashlib.sha256(records.canonical_json(config).encode()).hexdigest()


def default_options(df: pd.DataFrame) -> pd.Series:
    """Rows run with the configs' options only: a run name carries ``[k=v,…]`` for any other
    override (`records.run_name`), and the tables and figures use only the former by default."""
    return ~df["run_name"].str.contains("[", regex=False)


def protocol_of_name(run_name: str) -> str | None:
    """``regularized`` for a run without overrides (the task YAML's defaults), ``P`` for exactly
    ``[protocol=P]``, else None (a run with other overrides belongs to no protocol's tables)."""
    items = records.name_overrides(run_name)
    if not items:
        return "regularized"
    return items["protocol"] if set(items) == {"protocol"} else None


def protocol_options(df: pd.DataFrame, protocol: str) -> pd.Series:
    """Rows run under ``protocol`` with the configs' options otherwise (see `protocol_of_name`)."""
    return df["run_name"].map(protocol_of_name) == protocol


def record_row(rec: dict) -> dict:
    cfg, prov = rec["config"], rec["provenance"]
    row = {"key": rec["key"], "config_key": config_key(cfg), "run_name": rec["run_name"]}
    row.update({c: cfg[c] for c in CONFIG_COLUMNS})
    row.update({c: rec.get(c) for c in METRIC_COLUMNS})  # older records may lack newer metrics
    row["n_trace"] = len(rec["trace"]) or int(rec.get("trace_omitted", 0))  # a frozen record (runners.reporting.reference) drops its trace
    row["message"] = rec["message"]
    row.update({c: prov.get(c) for c in PROVENANCE_COLUMNS})
    for term, err in sorted(rec["constraint_errors"].items()):
        row[f"constraint_error.{term}"] = err
    row.update(replay_columns(rec.get("replay")))
    return row


#: scalar replay metrics kept as columns: (column, variant, key in the replay record)
REPLAY_COLUMNS = (("replay_waypoint_error", "feedback", "replay_waypoint_error"),
                  ("replay_waypoint_error_ff", "feedforward", "replay_waypoint_error"),
                  ("replay_tracking_error", "feedback", "replay_tracking_error"),
                  ("replay_energy_residual", "feedback", "replay_energy_residual"),
                  ("replay_foot_slip", "feedback", "replay_foot_slip"))


def replay_columns(replay: dict | None) -> dict:
    """The MuJoCo replay's headline numbers (NaN when the run was not replayed)."""
    out = {}
    for col, variant, key in REPLAY_COLUMNS:
        v = ((replay or {}).get(variant) or {}).get(key)
        out[col] = float(v) if isinstance(v, (int, float)) else float("nan")
    return out


def load_records(records_dir: str | Path = DEFAULT_RECORDS, latest_only: bool = True) -> pd.DataFrame:
    """All ``*.json`` records of ``records_dir`` as a typed DataFrame, sorted by config."""
    return records_frame(records.read_records(records_dir), latest_only)


def records_frame(recs: list[dict], latest_only: bool = True) -> pd.DataFrame:
    """`load_records` of records already read."""
    rows = [record_row(r) for r in recs]
    df = pd.DataFrame(rows, columns=None if rows else list(COLUMNS))
    for col in COLUMNS:
        if col not in df:
            df[col] = None
    extra = sorted(c for c in df.columns if c.startswith("constraint_error."))
    replay = [c for c, _, _ in REPLAY_COLUMNS if c in df.columns]
    df = df[list(COLUMNS) + replay + extra]
    for col, dtype in _DTYPES.items():
        df[col] = df[col].astype(dtype)
    for col in extra:
        df[col] = df[col].astype("float64")
    if latest_only and len(df):
        df = df.sort_values(["config_key", "date", "key"]).drop_duplicates("config_key", keep="last")
    return df.sort_values(["problem", "integrator", "solver", "dt", "seed", "run_name", "key"]).reset_index(drop=True)


def collect(records_dir: str | Path = DEFAULT_RECORDS, out: str | Path = DEFAULT_OUT,
            latest_only: bool = True) -> pd.DataFrame:
    df = load_records(records_dir, latest_only=latest_only)
    records._atomic_write(Path(out), lambda f: df.to_parquet(f, index=False))
    return df


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runners.reporting.collect", description=__doc__.split("\n\n")[0])
    ap.add_argument("records_dir", nargs="?", default=str(DEFAULT_RECORDS))
    ap.add_argument("out", nargs="?", default=str(DEFAULT_OUT))
    ap.add_argument("--all", action="store_true", help="keep records of older code versions too")
    args = ap.parse_args(argv)
    if not Path(args.records_dir).is_dir():
        print(f"records_dir {args.records_dir!r} is not a directory", file=sys.stderr)
        return 2
    try:
        df = collect(args.records_dir, args.out, latest_only=not args.all)
    except records.RecordError as e:
        print(f"invalid record: {e}", file=sys.stderr)
        return 1
    counts = df["status"].value_counts().to_dict() if len(df) else {}
    print(f"{len(df)} runs ({', '.join(f'{k}: {v}' for k, v in sorted(counts.items())) or 'none'}) -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
