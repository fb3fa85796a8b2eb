"""Progress of a Hydra sweep on the terminal: runs done / total, failures so far, ETA.

Registered in ``configs/config.yaml`` (``hydra.callbacks.progress``), so every
``python -m runners.solve -m ...`` prints, after each finished run, one line::

    [sweep 37/160 23%] ok 30 | failed 7 (error 2) | cached 12 | elapsed 1m12s | ETA 3m54s | <run name>: solved

Launchers run jobs in other processes (joblib workers, SLURM array tasks), so the
state lives in files, not in memory: ``on_multirun_start`` (submitting process)
writes ``<sweep dir>/.progress/meta.json`` (total number of runs, start time), and
each ``on_job_end`` (whatever process ran the job) writes its own
``.progress/<job num>.json`` atomically, then counts the files. No locks, no shared
memory; a job never waits for another. For launchers whose jobs do not share the
submitting terminal (submitit), a thread of the submitting process prints the same
line whenever the count changes. ``on_multirun_end`` prints the final tally.

The total is computed like Hydra's basic sweeper does (the cartesian product of
``hydra.sweeper.params`` and the command-line sweeps, command line winning); with
another sweeper it is unknown and the line shows ``done/?``.

A run counts as *failed* when its record says ``success: false`` (``error`` when
the status is ``error``, or when no fresh record was written at all); *cached*
when its record was reused from ``records_dir`` rather than computed; *rejected*
when `runners.solve` refused its configuration (it writes ``rejected.json`` in the
run dir instead of a record). ``on_multirun_end`` lists the rejected runs and exits 2.
"""
from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from runners.records import write_json_atomic

PROGRESS_DIR = ".progress"
META = "meta.json"
#: a job whose configuration runners.solve rejected (it writes REJECTED_FILE instead of a record)
REJECTED_STATUS, REJECTED_FILE = "rejected", "rejected.json"

# Wall-clock (epoch) time is used on purpose: start and end of a sweep are compared across
# processes and machines (SLURM), where perf_counter/monotonic clocks are not comparable. These
# times only feed the ETA; solve times are measured with perf_counter in runners/solve.py.
_now = time.time

#: the submitit watcher thread of this (submitting) process; module-level so the callback,
#: which Hydra pickles into every worker, holds no thread
_watcher: dict[str, Any] = {}


# -- pure helpers (tested) ---------------------------------------------------------------------------

def _resolved(value):
    """A sweep value with its interpolations resolved (``${methods:paper}``, runners/methods.py)."""
    if isinstance(value, str) and "${" in value:
        from runners import methods

        methods.register_resolver()
        try:
            return OmegaConf.create({"v": value})["v"]
        except Exception:  # noqa: BLE001 — an interpolation only the running app can resolve
            return value
    return value


def sweep_size(params: dict[str, str] | None, overrides: list[str]) -> int | None:
    """Number of jobs Hydra's basic sweeper makes of ``hydra.sweeper.params`` + command-line
    ``overrides`` (later wins per key); None if an override cannot be enumerated."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    lines = [f"{k}={_resolved(v)}" for k, v in (params or {}).items()] + list(overrides)
    try:
        parsed = OverridesParser.create().parse_overrides(lines)
    except Exception:  # noqa: BLE001 — e.g. an interval sweep for another sweeper
        return None
    sizes: dict[str, int] = {}
    for ov in parsed:
        key = ov.get_key_element()
        if ov.is_sweep_override():
            if not ov.is_discrete_sweep():
                return None
            sizes[key] = len(list(ov.sweep_string_iterator()))
        else:
            sizes[key] = 1
    return math.prod(sizes.values())


def format_duration(seconds: float | None) -> str:
    """``45s``, ``3m05s``, ``1h02m``; ``?`` when unknown."""
    if seconds is None or not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


def tally(entries: list[dict]) -> dict[str, int]:
    """Counts of finished runs: done, ok, failed, error, cached, rejected (bad configuration, not run)."""
    rejected = [e for e in entries if e.get("status") == REJECTED_STATUS]
    ran = [e for e in entries if e.get("status") != REJECTED_STATUS]
    return {
        "done": len(entries),
        "ok": sum(bool(e.get("success")) for e in ran),
        "failed": sum(not e.get("success") for e in ran),
        "error": sum(e.get("status") in ("error", None) for e in ran),
        "cached": sum(bool(e.get("cached")) for e in ran),
        "rejected": len(rejected),
    }


def progress_line(counts: dict[str, int], total: int | None, elapsed: float, last: str | None = None) -> str:
    """The one-line summary; ETA = elapsed / done x remaining (runs in flight are counted as not done)."""
    done = counts["done"]
    if total:
        head = f"[sweep {done}/{total} {100 * done // total}%]"
        eta = elapsed / done * (total - done) if done else None
    else:
        head, eta = f"[sweep {done}/?]", None
    rejected = f" | rejected {counts['rejected']}" if counts.get("rejected") else ""
    line = (f"{head} ok {counts['ok']} | failed {counts['failed']} (error {counts['error']}){rejected} | "
            f"cached {counts['cached']} | elapsed {format_duration(elapsed)} | ETA {format_duration(eta)}")
    return f"{line} | {last}" if last else line


# -- files --------------------------------------------------------------------------------------------

#: the job files this process has read: path -> ((inode, mtime, size), entry). Every finished job
#: counts all the files, so without it a sweep of n runs parses n²/2 files (measured: 21 ms a job on
#: average over the 400 runs of `peers`, and growing with the sweep); a rewritten file (the atomic
#: rename gives it a new inode) is read again.
_ENTRIES: dict[str, tuple[tuple[int, int, int], dict]] = {}


def read_state(progress_dir: Path) -> tuple[dict | None, list[dict]]:
    """(meta, finished-job entries) of a sweep's ``.progress`` directory."""
    meta_path = progress_dir / META
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError):
        meta = None
    entries = []
    for path in _job_files(progress_dir):
        try:
            st = os.stat(path)
            signature = (st.st_ino, st.st_mtime_ns, st.st_size)
            hit = _ENTRIES.get(path)
            if hit is not None and hit[0] == signature:
                entries.append(dict(hit[1]))  # a copy: the caller may change it
                continue
            with open(path) as f:
                entry = json.loads(f.read())
        except (OSError, json.JSONDecodeError):  # e.g. a file another process is writing: not cached
            continue
        _ENTRIES[path] = (signature, entry)
        entries.append(dict(entry))
    return meta, entries


def _job_files(progress_dir: Path) -> list[str]:
    """The finished-job files of a ``.progress`` directory (``job-<num>.json``), in job order."""
    try:
        names = sorted(e.name for e in os.scandir(progress_dir) if e.name.startswith("job-") and e.name.endswith(".json"))
    except OSError:
        return []
    return [os.path.join(progress_dir, name) for name in names]


def _record_state(output_dir: Path, job_start: float, records_dir: Path | None) -> dict:
    """status / success / cached of the record this job wrote (``record.json`` in its run dir)."""
    rec_path = output_dir / "record.json"
    try:
        if rec_path.stat().st_mtime < job_start:  # left over from an earlier sweep in the same dir
            return {"status": None, "success": False, "cached": False, "run_name": None}
        rec = json.loads(rec_path.read_text())
    except (OSError, json.JSONDecodeError):
        return {"status": None, "success": False, "cached": False, "run_name": None}
    cached = False
    if records_dir is not None and rec.get("key"):
        try:  # a cache hit leaves records_dir/<key>.json untouched: older than this job
            cached = (records_dir / f"{rec['key']}.json").stat().st_mtime < job_start
        except OSError:
            cached = False
    return {"status": rec.get("status"), "success": bool(rec.get("success")), "cached": cached,
            "run_name": rec.get("run_name")}


class SweepProgress(Callback):
    """Hydra callback printing one progress line per finished run of a multirun."""

    def __init__(self, watch_interval_s: float = 5.0) -> None:
        self.watch_interval_s = float(watch_interval_s)
        self._job_start: dict[Any, float] = {}

    # submitting process ------------------------------------------------------------------------
    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        progress_dir = Path(str(config.hydra.sweep.dir)) / PROGRESS_DIR
        progress_dir.mkdir(parents=True, exist_ok=True)
        for old in _job_files(progress_dir):  # a reused sweep dir starts from zero
            os.unlink(old)
            _ENTRIES.pop(old, None)
        params = config.hydra.sweeper.get("params")
        params = OmegaConf.to_container(params, resolve=False) if OmegaConf.is_config(params) else dict(params or {})
        sweeper = str(config.hydra.sweeper.get("_target_", ""))
        total = sweep_size(params, list(config.hydra.overrides.task)) if sweeper.endswith("BasicSweeper") else None
        write_json_atomic(progress_dir / META, {"total": total, "start": _now()})
        print(f"[sweep] {total if total is not None else '?'} runs -> {config.hydra.sweep.dir} "
              f"(launcher: {config.hydra.runtime.choices.get('hydra/launcher')})", flush=True)
        if "submitit" in str(config.hydra.launcher.get("_target_", "")):
            self._start_watcher(progress_dir)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        stop = _watcher.pop("stop", None)
        if stop is not None:
            stop.set()
        meta, entries = read_state(Path(str(config.hydra.sweep.dir)) / PROGRESS_DIR)
        if meta is None:
            return
        c = tally(entries)
        print(f"[sweep] finished: {c['done']} runs in {format_duration(_now() - meta['start'])}: "
              f"{c['ok']} succeeded, {c['failed']} failed ({c['error']} errors), {c['cached']} from the cache; "
              f"records in {next((e['records_dir'] for e in entries if e.get('records_dir')), '?')}", flush=True)
        rejected = [e for e in entries if e.get("status") == REJECTED_STATUS]
        if rejected:
            lines = [f"  {' '.join(e.get('overrides') or [])}: {e.get('error')}" for e in rejected]
            print(f"[sweep] {len(rejected)} run(s) rejected for their configuration (nothing computed for them; "
                  "every other run's record is written):\n" + "\n".join(lines), file=sys.stderr, flush=True)
            raise SystemExit(2)

    def _start_watcher(self, progress_dir: Path) -> None:
        stop = threading.Event()
        _watcher["stop"] = stop

        def watch() -> None:
            seen = -1
            while not stop.wait(self.watch_interval_s):
                meta, entries = read_state(progress_dir)
                if meta is not None and len(entries) != seen:
                    seen = len(entries)
                    print(progress_line(tally(entries), meta["total"], _now() - meta["start"]), flush=True)

        threading.Thread(target=watch, name="sweep-progress", daemon=True).start()

    # any process that runs a job ---------------------------------------------------------------
    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._job_start[_job_id(config)] = _now()

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        progress_dir = Path(str(config.hydra.sweep.dir)) / PROGRESS_DIR
        if not (progress_dir / META).exists():  # a single run (not a multirun): nothing to report
            return
        start = self._job_start.pop(_job_id(config), 0.0)
        records_dir = _records_dir(config)
        output_dir = Path(str(config.hydra.runtime.output_dir))
        entry = _record_state(output_dir, start, records_dir)
        entry["records_dir"] = None if records_dir is None else str(records_dir)
        if job_return.status != JobStatus.COMPLETED:
            entry.update(status=None, success=False)
        rejection = _rejection(output_dir, start)
        if rejection is not None:
            entry.update(status=REJECTED_STATUS, success=False, **rejection)
        entry["job"] = int(config.hydra.job.get("num") or 0)
        write_json_atomic(progress_dir / f"job-{entry['job']:06d}.json", entry)
        meta, entries = read_state(progress_dir)
        why = "tolerance" if entry["status"] == "converged" else entry["status"] or "no record"
        outcome = "solved" if entry["success"] else f"fail ({why})"
        if rejection is not None:
            outcome = f"rejected: {rejection['error']}"
        last = f"{entry['run_name'] or config.hydra.job.get('override_dirname')}: {outcome}"
        print(progress_line(tally(entries), meta["total"] if meta else None,
                            _now() - (meta["start"] if meta else start), last), flush=True)


def _rejection(output_dir: Path, job_start: float) -> dict | None:
    """``{"error", "overrides"}`` if this job's configuration was rejected (written by runners.solve)."""
    path = output_dir / REJECTED_FILE
    try:
        if path.stat().st_mtime < job_start:  # left over from an earlier sweep in the same dir
            return None
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _job_id(config: DictConfig) -> Any:
    return config.hydra.job.get("num"), config.hydra.runtime.get("output_dir")


def _records_dir(config: DictConfig) -> Path | None:
    try:
        value = config.get("records_dir")
    except Exception:  # noqa: BLE001 — an interpolation that cannot be resolved here
        return None
    return None if value is None else Path(str(value))
