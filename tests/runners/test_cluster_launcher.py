"""The cluster path is a tested path.

* A two-run sweep through ``hydra/launcher=submitit_local``: the submitit code path a SLURM sweep
  takes (pickled jobs, one process per job, results collected by submitit), minus ``sbatch``.
* ``hydra/launcher=slurm`` (configs/hydra/launcher/slurm.yaml) composed with the keys a user sets,
  and handed to the real SlurmLauncher up to the point where it would call ``sbatch``: the
  batch script it would submit is checked line by line.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from runners.records import read_record

ROOT = Path(__file__).resolve().parents[2]


def test_submitit_local_sweep_writes_both_records(tmp_path):
    cmd = [sys.executable, "-m", "runners.solve", "-m", "hydra/launcher=submitit_local", "problem=acrobot", "dt=0.1",
           "seed=0,1", "solver.max_iter=1", "verbose=false", f"records_dir={tmp_path / 'records'}",
           f"hydra.sweep.dir={tmp_path / 'sweep'}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    # per-job progress lines are printed by the submitit worker processes (into their .submitit logs);
    # the launching process prints the header and the summary
    assert "(launcher: submitit_local)" in proc.stdout and "[sweep] finished: 2 runs" in proc.stdout
    recs = [read_record(p) for p in sorted((tmp_path / "records").glob("*.json"))]
    assert sorted(r["config"]["seed"] for r in recs) == [0, 1]
    for rec in recs:
        assert rec["status"] == "max_iter" and rec["iterations"] == 1 and rec["config"]["problem"] == "acrobot"
        assert (tmp_path / "records" / f"{rec['key']}.npz").is_file()
    runs = {read_record(p)["key"] for p in (tmp_path / "sweep").glob("*/record.json")}
    assert runs == {r["key"] for r in recs}
    # the jobs went through submitit: one result pickle per job
    assert len(list((tmp_path / "sweep" / ".submitit").glob("*/*_result.pkl"))) == 2


class _Submitted(Exception):
    """Raised in place of calling sbatch."""


def _compose(tmp_path: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return compose("config", overrides=["hydra/launcher=slurm", f"hydra.sweep.dir={tmp_path}", *overrides],
                       return_hydra_config=True)


def test_slurm_launcher_defaults_resolve(tmp_path):
    launcher = _compose(tmp_path).hydra.launcher
    assert launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    assert (launcher.partition, launcher.timeout_min, launcher.cpus_per_task, launcher.mem_gb,
            launcher.array_parallelism) == (None, 60, 1, 4, 64)
    assert launcher.submitit_folder == f"{tmp_path}/.submitit/%j"


def test_slurm_launcher_writes_the_batch_script_with_the_user_keys(tmp_path, monkeypatch):
    import submitit.slurm.slurm as slurm

    fake_bin = tmp_path / "bin"  # SlurmExecutor refuses to start without srun on PATH; it is never run
    fake_bin.mkdir()
    (fake_bin / "srun").write_text("#!/bin/sh\nexit 1\n")
    (fake_bin / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake_bin}{os.pathsep}{os.environ['PATH']}")
    scripts = []

    def submit(self, command):
        scripts.append(self._make_submission_file_text(command, "uid"))
        raise _Submitted

    monkeypatch.setattr(slurm.SlurmExecutor, "_submit_command", submit)
    cfg = _compose(tmp_path / "sweep", "hydra.launcher.partition=cpu", "hydra.launcher.timeout_min=30",
                   "hydra.launcher.cpus_per_task=2", "problem=acrobot")
    launcher = instantiate(cfg.hydra.launcher)
    launcher.setup(hydra_context=None, task_function=None, config=cfg)
    with pytest.raises(_Submitted):
        launcher.launch([["seed=0"], ["seed=1"]], initial_job_idx=0)
    (script,) = scripts
    lines = set(script.splitlines())
    for flag in ("--partition=cpu", "--time=30", "--cpus-per-task=2", "--mem=4GB", "--array=0-1%2", "--nodes=1"):
        assert f"#SBATCH {flag}" in lines, (flag, script)
    assert f"{tmp_path / 'sweep'}/.submitit/%j" in script and "-m submitit.core._submit" in script
