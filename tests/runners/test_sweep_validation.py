"""The up-front sweep validation composes a cover of the batch's ``key=value`` pairs, and still
refuses an uncomposable override before any job runs."""
from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

from runners.sweep_validation import covering_jobs, override_pairs

ROOT = Path(__file__).resolve().parents[2]


def _grid(**values):
    keys = list(values)
    return [[f"{k}={v}" for k, v in zip(keys, combo)] for combo in itertools.product(*values.values())]


def test_cover_contains_every_pair_and_is_small():
    batch = _grid(method=[f"m{i}" for i in range(10)], dt=[0.01, 0.02, 0.05, 0.1], seed=range(10))
    picked = covering_jobs(batch)
    every = set().union(*(override_pairs(j) for j in batch))
    assert set().union(*(override_pairs(j) for j in picked)) == every
    # each pick brings at least one new pair; 10 values of the longest key force at least 10 picks
    assert 10 <= len(picked) <= len(every) and len(picked) < len(batch) / 10
    assert picked[0] == batch[0]


def test_pairs_keep_prefixes_and_values_with_equal_signs():
    assert override_pairs(["+experiment=peers", "solver.options={a: 1}", "x=a=b", "~limits"]) == {
        ("+experiment", "peers"), ("solver.options", "{a: 1}"), ("x", "a=b"), ("~limits", "")}


def test_single_job_batch_is_validated():
    assert covering_jobs([["seed=0"]]) == [["seed=0"]]
    assert covering_jobs([]) == []


def test_an_unknown_method_deep_in_the_sweep_is_refused_before_any_run(tmp_path):
    """The bad value is the last of its key: only the cover's composition can catch it up front."""
    rec = tmp_path / "rec"
    proc = subprocess.run([sys.executable, "-m", "runners.solve", "-m", "problem=acrobot", "dt=0.1",
                           "seed=0,1,2", "method=iddp_variational,no_such_method", f"records_dir={rec}",
                           f"hydra.sweep.dir={tmp_path / 'sweep'}", "hydra/launcher=basic"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode != 0
    assert "no_such_method" in proc.stderr + proc.stdout
    assert not rec.exists()  # nothing was solved
