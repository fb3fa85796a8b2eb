"""Run records: schema, atomic IO, cache keys, run names and provenance.

A record is one JSON object per run (see `REQUIRED`). Records are written
atomically (temp file in the same directory, then ``os.replace``) so a crashed
or interrupted sweep never leaves a half-written record, and validated on load.

The cache key of a run is ``sha256(canonical JSON of the resolved config + code
version + numeric stack)``; the code version is a hash of the working-tree sources
that compute a result (`SOURCE_DIRS`), so an uncommitted edit invalidates cached
records too, and the numeric stack is the installed version of every package in
`PACKAGES` (and Python's), the same list the provenance block records: a record
made with another Pinocchio, CasADi, NumPy… is recomputed, not reused.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import socket
import tempfile
from datetime import datetime, timezone
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from solvers.result import STATUSES

ROOT = Path(__file__).resolve().parent.parent
#: source directories whose content is part of the code version
#: the code that computes a record: problems, integrators, solvers, and the parts of runners/
#: that solve, score and replay a run. Reporting code (tables, figures, report, progress,
#: regress, bench) is deliberately left out: editing a table format must not invalidate the cache.
SOURCE_DIRS = ("problems", "integrators", "solvers", "runners/solve.py", "runners/metrics.py", "runners/records.py",
               "runners/physics/replay.py", "runners/physics/mujoco_model.py")
#: the numeric stack: packages that compute a record (dynamics, solvers, code generation, linear
#: algebra, compiled kernels, robot models, the MuJoCo replay). Their versions are part of every
#: record key and of its provenance block.
PACKAGES = ("pin", "crocoddyl", "mim-solvers", "casadi", "numpy", "numba", "scipy", "example-robot-data", "mujoco")

_NUM = (int, float, type(None))  # a metric may be null (error record, NaN)
#: required top-level keys and their JSON types
REQUIRED: dict[str, tuple[type, ...]] = {
    "key": (str,),
    "run_name": (str,),
    "config": (dict,),
    "status": (str,),
    "success": (bool,),
    "solver_converged": (bool,),
    "iterations": (int,),
    "cost": _NUM,
    "max_constraint_violation": _NUM,
    "constraint_errors": (dict,),
    "max_dynamics_defect": _NUM,
    "initial_state_defect": _NUM,
    "energy_residual": _NUM,
    "final_joint_speed": _NUM,
    "wall_time_s": _NUM,
    "time_per_iter_s": _NUM,
    "trace": (list,),
    "message": (str,),
    "provenance": (dict,),
}
#: numeric metrics added after records were first written: optional, so that an older record stays
#: readable; a record without one reads as NaN ("not computed"), never as 0 (`runners.reporting.collect`)
OPTIONAL_METRICS: tuple[str, ...] = ("solve_time_s", "power_residual")
#: the numeric metrics of a record (null allowed)
NUMERIC_METRICS: tuple[str, ...] = (*(k for k, t in REQUIRED.items() if t is _NUM), *OPTIONAL_METRICS)
#: required keys of ``record["config"]``
CONFIG_REQUIRED: dict[str, tuple[type, ...]] = {
    "problem": (str,), "integrator": (str,), "solver": (str,), "dt": (float, int), "seed": (int,),
    "N": (int, type(None)), "options": (dict,),
}
#: keys every trace entry carries (null where a solver has no such notion)
TRACE_KEYS = ("primal_residual", "dual_residual", "mu", "alpha")


class RecordError(ValueError):
    """A record file that does not follow the schema."""


# -- JSON -----------------------------------------------------------------------------------------

def to_jsonable(obj: Any) -> Any:
    """Plain JSON types: numpy scalars/arrays unwrapped, NaN and ±inf → None, tuples → lists."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


def canonical_json(obj: Any) -> str:
    return json.dumps(to_jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()  # what a plain open() would give (mkstemp makes 0600 files)


def _atomic_write(path: Path, write) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json_atomic(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as JSON, atomically (for small state files that are not records)."""
    text = json.dumps(to_jsonable(obj)) + "\n"
    _atomic_write(Path(path), lambda f: f.write(text.encode()))


def record_json(record: dict, source: str = "record") -> tuple[dict, bytes]:
    """``(plain, text)``: the record in plain JSON types, validated, and its file content (what
    `write_record` writes; for writing one record to several places, converted once)."""
    record = to_jsonable(record)
    validate_record(record, source=source)
    return record, (json.dumps(record, indent=1, sort_keys=True, allow_nan=False) + "\n").encode()


def write_record(path: str | os.PathLike, record: dict | bytes) -> None:
    """Validate ``record`` and write it as JSON, atomically (no partial file is ever visible);
    ``bytes``: the text `record_json` made of it."""
    text = record if isinstance(record, bytes) else record_json(record, source=str(path))[1]
    _atomic_write(Path(path), lambda f: f.write(text))


def write_trajectory(path: str | os.PathLike, xs: np.ndarray, us: np.ndarray) -> None:
    """``xs``, ``us`` as an ``.npz`` next to the record (atomic too)."""
    _atomic_write(Path(path), lambda f: np.savez(f, xs=np.asarray(xs, float), us=np.asarray(us, float)))


def validate_record(record: Any, source: str = "record") -> dict:
    """Raise `RecordError` naming the first missing or mistyped key."""
    if not isinstance(record, dict):
        raise RecordError(f"{source}: a record is a JSON object, got {type(record).__name__}")
    for where, obj, schema in (("", record, REQUIRED), ("config.", record.get("config"), CONFIG_REQUIRED)):
        for key, types in schema.items():
            if key not in obj:
                raise RecordError(f"{source}: missing required key {where + key!r}")
            val = obj[key]
            ok = isinstance(val, types) and not (isinstance(val, bool) and bool not in types)
            if not ok:
                names = " or ".join("null" if t is type(None) else t.__name__ for t in types)
                raise RecordError(f"{source}: key {where + key!r} must be {names}, got {type(val).__name__} {val!r:.80}")
    for key in OPTIONAL_METRICS:  # absent is fine (older record); present must be a number or null
        val = record.get(key)
        if key in record and (isinstance(val, bool) or not isinstance(val, _NUM)):
            raise RecordError(f"{source}: key {key!r} must be int or float or null, got {type(val).__name__} {val!r:.80}")
    if record["status"] not in STATUSES:
        raise RecordError(f"{source}: key 'status' must be one of {list(STATUSES)}, got {record['status']!r}")
    for i, entry in enumerate(record["trace"]):
        if not isinstance(entry, dict):
            raise RecordError(f"{source}: trace[{i}] must be an object")
        for key in TRACE_KEYS:
            if key not in entry:
                raise RecordError(f"{source}: missing required key 'trace[{i}].{key}'")
    return record


def read_record(path: str | os.PathLike) -> dict:
    """Load and validate one record."""
    path = Path(path)
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise RecordError(f"{path}: not valid JSON ({e})") from e
    return validate_record(record, source=str(path))


def read_keys(records_dir: str | os.PathLike, keys) -> list[dict]:
    """The records ``<key>.json`` of ``records_dir`` for ``keys`` (missing or unreadable ones skipped)."""
    out = []
    for k in keys:
        try:
            out.append(json.loads((Path(records_dir) / f"{k}.json").read_text()))
        except (OSError, json.JSONDecodeError):
            continue
    return out


def read_records(records_dir: str | os.PathLike) -> list[dict]:
    """Every ``*.json`` record of ``records_dir``, validated, in file-name order."""
    return [read_record(p) for p in sorted(Path(records_dir).glob("*.json"))]


# -- keys, names, provenance --------------------------------------------------------------------

def _git_dir(root: Path) -> Path | None:
    dot = root / ".git"
    if dot.is_dir():
        return dot
    if dot.is_file():  # worktree / submodule: "gitdir: <path>"
        text = dot.read_text().strip()
        if text.startswith("gitdir:"):
            p = Path(text.split(":", 1)[1].strip())
            return p if p.is_absolute() else (root / p).resolve()
    return None


def git_sha(root: Path = ROOT) -> str | None:
    """The checked-out commit (what ``git rev-parse HEAD`` prints), read from ``.git`` directly."""
    gd = _git_dir(Path(root))
    if gd is None:
        return None
    try:
        head = (gd / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head or None
        ref = head.split(":", 1)[1].strip()
        common = gd
        if (gd / "commondir").is_file():
            common = (gd / (gd / "commondir").read_text().strip()).resolve()
        for base in (gd, common):
            if (base / ref).is_file():
                return (base / ref).read_text().strip()
        packed = common / "packed-refs"
        if packed.is_file():
            for line in packed.read_text().splitlines():
                parts = line.split()
                if len(parts) == 2 and parts[1] == ref:
                    return parts[0]
    except OSError:
        return None
    return None  # a fresh repository without commits


def source_hash(root: Path = ROOT, dirs: tuple[str, ...] = SOURCE_DIRS) -> str:
    """sha256 over (relative path, content) of every ``*.py`` under ``dirs`` (folders or files)."""
    h = hashlib.sha256()
    root = Path(root)
    for d in dirs:
        files = [root / d] if (root / d).is_file() else sorted((root / d).rglob("*.py"))
        for f in files:
            if "__pycache__" in f.parts:
                continue
            h.update(f.relative_to(root).as_posix().encode() + b"\0")
            h.update(f.read_bytes() + b"\0")
    return h.hexdigest()


@lru_cache(maxsize=None)
def code_version(root: Path = ROOT) -> str:
    """Hash of the source files that compute a result (``problems/ integrators/ solvers/ runners/``).

    The git SHA is deliberately not part of it: a commit that only touches docs or
    tables must not invalidate every cached record. The SHA is kept in provenance.
    """
    return f"src-{source_hash(root)[:16]}"


@lru_cache(maxsize=None)
def _stack() -> tuple[tuple[str, str | None], ...]:
    return tuple({**{p: _version(p) for p in PACKAGES}, "python": platform.python_version()}.items())


def stack_versions() -> dict[str, str | None]:
    """Installed version of every package of `PACKAGES` (None if absent), and Python's (read once per process)."""
    return dict(_stack())


def record_key(resolved_config: dict, version: str | None = None, stack: dict | None = None) -> str:
    """sha256 of the canonical JSON of the resolved config, the code version and the numeric stack."""
    version = code_version() if version is None else version
    stack = stack_versions() if stack is None else stack
    payload = {"config": resolved_config, "code_version": version, "stack": stack}
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_fmt(v) for v in value) + "]"
    return str(value)


def run_name(problem: str, integrator: str, solver: str, dt: float, seed: int, extra: dict | None = None) -> str:
    """``ur5_waypoints-euler-iddp-dt0.05-seed3``, plus ``[k=v,…]`` (sorted) for other parameters."""
    name = f"{problem}-{integrator}-{solver}-dt{_fmt(float(dt))}-seed{seed}"
    if extra:
        name += "[" + ",".join(f"{k}={_fmt(extra[k])}" for k in sorted(extra)) + "]"
    return name


def name_overrides(run_name: str) -> dict[str, str]:
    """The ``[k=v,…]`` part of a `run_name` as a dict (values as written; commas inside ``[…]`` values kept)."""
    if not run_name.endswith("]") or "[" not in run_name:
        return {}
    body = run_name[run_name.index("[") + 1:-1]
    items, depth, cur = [], 0, ""
    for ch in body:
        if ch == "," and depth == 0:
            items.append(cur)
            cur = ""
            continue
        depth += (ch == "[") - (ch == "]")
        cur += ch
    items.append(cur)
    return dict(kv.partition("=")[::2] for kv in items if kv)


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(pkg: str) -> str | None:
    try:
        return metadata.version(pkg)
    except metadata.PackageNotFoundError:
        return None


def provenance() -> dict:
    """Where and with what a record was produced."""
    return {
        "packages": stack_versions(),
        "git_sha": git_sha(),
        "code_version": code_version(),
        "cpu": _cpu_model(),
        "n_cpus": os.cpu_count(),
        "hostname": socket.gethostname(),
        "platform": platform.platform(),
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
