"""Sweep manifests: let a fully cached experiment be skipped without launching it.

    python -m runners.manifest check <experiment> [args...]   # exit 0 = every run cached, skip the sweep
    python -m runners.manifest write <experiment> <sweep dir> [args...]

After an experiment's multirun, `write` lists the record keys its jobs produced (from the run
directories' record.json), with the code version, the numeric stack's versions and a hash of every config file and of the
sweep's extra arguments. `check` succeeds only if all of these are unchanged and every listed
record is still in the cache and not an error; anything else (a config edit, a code edit, a
deleted record, other ARGS) makes `make tables` launch the sweep, whose cache hits are then
per run as usual. A Hydra job costs ~0.3 s even when its record is cached: this is what lets a
second `make tables` finish in seconds.
"""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

from runners import records

ROOT = records.ROOT
MANIFESTS = ROOT / "results" / "manifests"
RECORDS = ROOT / "results" / "records"


def config_hash(args: list[str]) -> str:
    h = hashlib.sha256()
    for f in sorted((ROOT / "configs").rglob("*.yaml")):
        h.update(f.relative_to(ROOT).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    h.update("\0".join(args).encode())
    return h.hexdigest()[:24]


def write(experiment: str, sweep_dir: Path, args: list[str], manifests: Path = MANIFESTS) -> Path:
    keys = sorted({json.loads(p.read_text())["key"] for p in Path(sweep_dir).glob("*/record.json")})
    out = manifests / f"{experiment}.json"
    records.write_json_atomic(out, {"experiment": experiment, "code_version": records.code_version(),
                                    "stack": records.stack_versions(), "config_hash": config_hash(args),
                                    "keys": keys})
    return out


def check(experiment: str, args: list[str], manifests: Path = MANIFESTS, records_dir: Path = RECORDS) -> bool:
    path = manifests / f"{experiment}.json"
    if not path.exists():
        return False
    m = json.loads(path.read_text())
    # the listed keys were made with this code and this stack: another version means other keys
    if (m.get("code_version") != records.code_version() or m.get("stack") != records.stack_versions()
            or m.get("config_hash") != config_hash(args) or not m["keys"]):
        return False
    for key in m["keys"]:
        rec = records_dir / f"{key}.json"
        if not rec.exists() or json.loads(rec.read_text()).get("status") == "error":
            return False
    return True


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) >= 2 and argv[0] == "check":
        ok = check(argv[1], argv[2:])
        if ok:
            n = len(json.loads((MANIFESTS / f"{argv[1]}.json").read_text())["keys"])
            print(f"== make tables: experiment {argv[1]}: all {n} runs cached (results/manifests), not launched")
        return 0 if ok else 1
    if len(argv) >= 3 and argv[0] == "write":
        print(f"manifest: {write(argv[1], Path(argv[2]), argv[3:])}")
        return 0
    print("usage: python -m runners.manifest check <experiment> [args...] | write <experiment> <sweep dir> [args...]",
          file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
