"""The committed runs behind ``paper/REPORT.md``: ``results/reference/``.

    python -m runners.reporting.reference freeze [--records results/records]   # the records cache -> results/reference/
    python -m runners.reporting.reference report                               # paper/ from results/reference/ alone

``results/records/`` (the cache) is not in git; ``results/reference/records/`` is: one JSON per
run the report can read, **without its per-iteration trace** (about 2 kB instead of ~100 kB),
except the runs whose trace a claim reads (C6, `runners.reporting.claims.load_traces`), which are kept
whole. A slim record says so (``"trace_omitted": <iterations>``). ``report`` regenerates
``paper/REPORT.md``, ``paper/tables/table{1,2,3,4}.*``, ``paper/tables/claims.md`` and
``paper/tables/robustness.md`` from that directory only, so a fresh clone rebuilds them and
``git diff --exit-code paper/`` says whether the committed report is the one its runs give.
Figures are not regenerated (their pixels depend on the plotting stack).
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from runners import records

from runners.reporting import claims, collect, limits_report, report, robustness, tables

REFERENCE = records.ROOT / "results" / "reference"
ROBUSTNESS_OUT = tables.TABLES_DIR / "robustness.md"
#: seeds of the robustness table in the report: the paper's (0-9); the held-out table is separate
ROBUSTNESS_SEEDS = (0, 10)
ROBUSTNESS_HELDOUT_OUT = tables.TABLES_DIR / "robustness_heldout.md"
ROBUSTNESS_HELDOUT_SEEDS = (100, 200)


def slim(record: dict, keep_trace: bool) -> dict:
    """``record`` without its trace (unless ``keep_trace``), marked ``trace_omitted``."""
    out = dict(record)
    if not keep_trace:
        out["trace_omitted"] = len(out.get("trace", []))
        out["trace"] = []
    return out


def freeze(records_dir: str | Path = collect.DEFAULT_RECORDS, out_dir: str | Path = REFERENCE,
           merge: bool = False) -> int:
    """Copy the newest record of every configuration in ``records_dir`` to ``out_dir/records``
    (slim, except the traces a claim reads); replaces what was there, or, with ``merge``, adds the
    configurations the reference lacks and replaces the runs (same configuration, same name)
    ``records_dir`` holds a newer record of; the others stay (a machine that ran one experiment adds
    it without dropping the rest). Returns the count in the reference."""
    records_dir, dst = Path(records_dir), Path(out_dir) / "records"
    df = collect.load_records(records_dir)  # newest per configuration: what every table uses
    keep = set(claims.load_traces(df, records_dir))
    if merge and dst.exists():  # a run (configuration and name) is replaced only by a newer record of it
        ref_recs = records.read_records(dst)
        ref = {(collect.config_key(r["config"]), r["run_name"]): r for r in ref_recs}
        ref_configs = {ck for ck, _ in ref}
        newer = []
        for key, ck, name, date in zip(df["key"], df["config_key"], df["run_name"], df["date"]):
            old = ref.get((ck, name))
            if old is None and ck in ref_configs:
                continue  # the reference holds this configuration under another name: keep it as it is
            if old is None or str(date) > str(old.get("provenance", {}).get("date", "")):
                if old is not None:
                    (dst / f"{old['key']}.json").unlink()
                newer.append(key)
        keys = newer
    else:
        if dst.exists():
            shutil.rmtree(dst)
        dst.mkdir(parents=True)
        keys = list(df["key"])
    for key in keys:
        rec = json.loads((records_dir / f"{key}.json").read_text())
        text = json.dumps(slim(rec, key in keep), sort_keys=True)  # one line a record: ~2 kB
        (dst / f"{key}.json").write_text(text + "\n")
    return len(list(dst.glob("*.json")))


def regenerate(ref_dir: str | Path = REFERENCE, tables_dir: str | Path = tables.TABLES_DIR,
               report_out: str | Path = report.REPORT, protocol: str | Path = report.PROTOCOL) -> int:
    """``paper/`` tables, claims and report from ``ref_dir/records`` alone. Returns the run count."""
    recs = Path(ref_dir) / "records"
    if not recs.is_dir():
        raise FileNotFoundError(f"{recs} does not exist: run `python -m runners.reporting.reference freeze` first")
    recs_list = records.read_records(recs)  # read once: the DataFrame and the robustness summary
    df = collect.records_frame(recs_list)
    tables.write_tables(df, tables_dir)
    cfg = claims.load_config()
    Path(tables_dir, "claims.md").write_text(claims.markdown(claims.evaluate(df, cfg, claims.load_traces(df, recs, cfg)),
                                                             cfg.level))
    protocols = robustness.protocol_overrides()
    for seeds, out in ((ROBUSTNESS_SEEDS, Path(tables_dir) / ROBUSTNESS_OUT.name),
                       (ROBUSTNESS_HELDOUT_SEEDS, Path(tables_dir) / ROBUSTNESS_HELDOUT_OUT.name)):
        out.write_text(robustness.markdown(robustness.summarize(recs_list, protocols, range(*seeds))))
    Path(tables_dir, report.LIMITS_TABLE).write_text(
        limits_report.markdown(limits_report.summarize(limits_report.records_of(df, recs))))
    Path(report_out).write_text(report.build_report(df, recs, protocol=protocol, figure_notes=report.figure_notes(df)))
    return len(df)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runners.reporting.reference", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("freeze", help="results/records -> results/reference/records (slim)")
    f.add_argument("--records", default=str(collect.DEFAULT_RECORDS))
    f.add_argument("--out", default=str(REFERENCE))
    f.add_argument("--merge", action="store_true",
                   help="replace only the configurations found in --records, keep the reference's others")
    r = sub.add_parser("report", help="paper/REPORT.md and paper/tables/ from results/reference/")
    r.add_argument("--reference", default=str(REFERENCE))
    args = ap.parse_args(argv)
    if args.cmd == "freeze":
        n = freeze(args.records, args.out, merge=args.merge)
        print(f"-> {args.out}/records ({n} runs)")
    else:
        try:
            n = regenerate(args.reference)
        except FileNotFoundError as e:
            print(e, file=sys.stderr)
            return 2
        print(f"-> paper/REPORT.md, paper/tables/ from {args.reference} ({n} runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
