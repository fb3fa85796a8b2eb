"""Nothing lost, resumable: a killed sweep re-run computes only the missing runs; the records of a
sweep are the same whichever launcher made them.

The sweeps run on a frozen copy of the sources (``problems/ integrators/ solvers/ runners/
configs/`` copied into a temporary directory), so the code-version part of the record keys
cannot change under the test.
"""
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SWEEP = ("problem=ur5_waypoints", "solver=iddp", "integrator=euler", "solver.max_iter=3", "seed=0,1", "dt=0.05,0.1",
         "verbose=false")
NAMES = {f"ur5_waypoints-euler-iddp-dt{dt}-seed{s}[solver.max_iter=3]" for dt in ("0.05", "0.1") for s in (0, 1)}


@pytest.fixture(scope="module")
def src(tmp_path_factory) -> Path:
    dst = tmp_path_factory.mktemp("frozen")
    for d in ("problems", "integrators", "solvers", "runners", "configs"):
        shutil.copytree(ROOT / d, dst / d, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def _cmd(src: Path, rec: Path, sweep_dir: Path, *extra: str) -> tuple[list[str], dict]:
    cmd = [sys.executable, "-m", "runners.solve", "-m", *SWEEP, *extra, f"records_dir={rec}",
           f"hydra.sweep.dir={sweep_dir}"]
    env = {**os.environ, "PYTHONPATH": str(src)}
    return cmd, env


def sweep(src: Path, rec: Path, sweep_dir: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd, env = _cmd(src, rec, sweep_dir, *extra)
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=src, env=env, timeout=240)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return proc


def outcome(stdout: str) -> tuple[set[str], set[str]]:
    """(computed, cached) run names from the per-run summary lines of runners/solve.py."""
    done = set(re.findall(r"^\[done\] (\S+):", stdout, re.M))
    cached = set(re.findall(r"^\[cached\] (\S+):", stdout, re.M))
    return done, cached


def names_by_key(rec: Path) -> dict[str, str]:
    import json

    return {p.stem: json.loads(p.read_text())["run_name"] for p in rec.glob("*.json")}


def test_killed_sweep_resumes_with_only_the_missing_runs(src, tmp_path):
    rec = tmp_path / "rec"
    # 1. start the sweep (basic launcher: one process) and kill it once two records exist
    cmd, env = _cmd(src, rec, tmp_path / "s1")
    proc = subprocess.Popen(cmd, cwd=src, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 180
    while len(list(rec.glob("*.json"))) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    survivors = names_by_key(rec)  # every visible record is complete (atomic writes): it validates
    assert 2 <= len(survivors) <= 4 and set(survivors.values()) <= NAMES
    mtimes = {k: (rec / f"{k}.json").stat().st_mtime_ns for k in survivors}

    # 2. re-run the same sweep: the survivors are cache hits, the rest is computed
    out = sweep(src, rec, tmp_path / "s2").stdout
    done, cached = outcome(out)
    assert cached == set(survivors.values())
    assert done == NAMES - cached
    assert {k: (rec / f"{k}.json").stat().st_mtime_ns for k in survivors} == mtimes, "cached records untouched"
    last = [line for line in out.splitlines() if line.startswith("[sweep 4/4 100%]")]
    assert len(last) == 1 and f"| cached {len(survivors)} |" in last[0], out[-1500:]

    # 3. lose two records: exactly those two are recomputed
    keys = sorted(names_by_key(rec))
    lost = {names_by_key(rec)[k] for k in keys[:2]}
    for k in keys[:2]:
        (rec / f"{k}.json").unlink()
    out = sweep(src, rec, tmp_path / "s3").stdout
    done, cached = outcome(out)
    assert done == lost and cached == NAMES - lost
    assert "[sweep] finished: 4 runs" in out and "2 from the cache" in out


def test_records_do_not_depend_on_the_launcher(src, tmp_path):
    rec = tmp_path / "rec"
    out = sweep(src, rec, tmp_path / "joblib", "hydra/launcher=local", "hydra.launcher.n_jobs=2").stdout
    assert outcome(out) == (NAMES, set())
    assert "(launcher: local)" in out and "[sweep 4/4 100%]" in out
    keys = set(names_by_key(rec))
    out = sweep(src, rec, tmp_path / "basic", "hydra/launcher=basic").stdout
    assert outcome(out) == (set(), NAMES), "the basic launcher finds every joblib record in the cache"
    assert set(names_by_key(rec)) == keys
