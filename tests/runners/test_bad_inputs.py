"""Bad inputs are refused before any work, naming the key; configs cannot run foreign code.

The battery runs in-process: Hydra's compose API (under the same guard as the command line,
`runners.targets.hydra_guard`) and the runner's job function `runners.solve.run_job`, with every
solver's ``solve_problem`` replaced by a tripwire. Two cases go through a real subprocess for the
exit-code path, one of them the ``_target_`` attack of issue 13 verbatim.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf, open_dict

from runners import solve as solve_app
from runners import targets
from runners.progress import REJECTED_FILE
from solvers.base import Solver

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"

# (overrides, substrings the message must contain: the key, and the value or what is allowed)
BATTERY = [
    # -- problem (task builders: problems/*.py, checked before anything is transcribed)
    (["problem.q0=[0,0,0]"], ["problem.q0 must have 6 entries (robot ur5: nq = 6)"]),
    (["problem.waypoint_spread=-1"], ["problem.waypoint_spread", ">= 0", "-1"]),
    (["problem.control_weight=nan"], ["problem.control_weight", "nan"]),
    (["problem.velocity_weight=-0.1"], ["problem.velocity_weight", ">= 0", "-0.1"]),
    (["problem.waypoint_times=[0.7,0.3]"], ["problem.waypoint_times", "0 < t0 < t1 < T=1"]),
    (["problem.waypoint_times=[0.3]"], ["problem.waypoint_times must have 2 entries"]),
    (["problem.tolerance=0"], ["problem.tolerance", "> 0"]),
    (["problem.ee_frame=nope"], ["problem.ee_frame", "'nope'"]),
    (["problem.effort=joules"], ["problem.effort", "gravity_compensated", "'joules'"]),
    (["problem.min_height=10"], ["problem.min_height=10"]),
    (["problem.T=abc"], ["problem.T", "'abc'"]),
    (["problem=acrobot", "problem.control_weight=-1"], ["problem.control_weight", "-1"]),
    (["problem=solo8_bowing", "integrator=variational_constrained", "problem.bow_time=2"],
     ["problem.bow_time", "(0, 1)", "2"]),
    (["problem=solo12_spin", "integrator=variational_constrained", "problem.yaw=inf"], ["problem.yaw", "inf"]),
    (["problem=solo12_spin", "integrator=variational_constrained", "problem.base_weight=nan"],
     ["problem.base_weight", "nan"]),
    # -- integrator (and task <-> integrator compatibility, declared by the task)
    (["problem=solo8_bowing", "integrator=euler"], ["problem=solo8_bowing", "integrator=euler",
                                                    "['variational_constrained']"]),
    (["problem=acrobot", "integrator=variational_constrained"], ["integrator=variational_constrained",
                                                                 "contact_frames", "'acrobot'"]),
    (["+integrator.order=2"], ["integrator", "order"]),
    # -- solver (option dataclasses / allowed keys of solvers/*.py)
    (["solver.mu_init=0"], ["solver.mu_init", "> 0", "got 0"]),
    (["solver.mu_init=-1"], ["solver.mu_init", "> 0", "got -1"]),
    (["solver.max_iter=-5"], ["solver.max_iter", "integer >= 0", "-5"]),
    (["solver.max_iter=2.5"], ["solver.max_iter", "integer", "2.5"]),
    (["solver.tol_primal=nan"], ["solver.tol_primal", "nan"]),
    (["solver.rho_increase=1"], ["solver.rho_increase", "> 1"]),
    (["solver.mu_max=1"], ["solver.mu_max", ">= 1e+08"]),  # mu_max >= mu_init (solver=iddp: 1e8)
    (["solver=iddp_paper", "solver.mu_max=1"], ["solver.mu_max", ">= 10"]),
    (["solver.compile=maybe"], ["solver.compile", "true or false", "'maybe'"]),
    (["solver.merit=foo"], ["solver.merit", "'foo'"]),
    (["solver=ddp", "solver.reg_increase=0.5"], ["solver.reg_increase", "0.5"]),
    (["solver=ddp", "solver.n_alphas=0"], ["solver.n_alphas", ">= 1", "0"]),
    (["solver=crocoddyl_fddp", "solver.th_stop=-1"], ["solver.th_stop", "> 0", "-1"]),
    (["solver=crocoddyl_fddp", "solver.nthreads=0"], ["solver.nthreads", ">= 1"]),
    (["solver=csqp", "solver.eps_abs=-1"], ["solver.eps_abs", ">= 0", "-1"]),
    (["solver=csqp", "integrator=rk4"], ["solver=csqp", "integrator=rk4", "['euler']"]),
    (["solver=ipopt", "solver.tol=0"], ["solver.tol", "> 0"]),
    (["solver=ipopt", "solver.options=3"], ["solver.options", "mapping", "3"]),
    (["solver=fatrop", "solver.max_iter=true"], ["solver.max_iter", "integer", "True"]),
    # -- method (a solver x integrator pair)
    (["method=croco_euler", "solver.penalty_weight=0"], ["solver.penalty_weight", "> 0"]),
    # -- top-level keys
    (["dt=1e-6"], ["dt=1e-06", "problem.T=1", "N = T/dt = 1e+06", "max_stages=5000", "dt >= T/max_stages = 0.0002"]),
    (["dt=0.05", "problem.T=0"], ["problem.T", "> 0", "got 0"]),
    (["dt=nan"], ["dt", "> 0", "nan"]),
    (["dt=0"], ["dt", "> 0"]),
    (["seed=1.5"], ["seed", "integer", "1.5"]),
    (["print_every=0"], ["print_every", ">= 1", "0"]),
    (["verbose=maybe"], ["verbose", "true or false", "'maybe'"]),
    (["force=2"], ["force", "true or false", "2"]),
    (["replay=bullet"], ["replay", "mujoco", "'bullet'"]),
    (["viz=matplotlib"], ["viz", "rerun", "'matplotlib'"]),
    (["records_dir=''"], ["records_dir", "''"]),
    (["max_stages=0"], ["max_stages", ">= 1", "0"]),
    # -- the _target_ allowlist (runners/targets.py), nested and hydra-level targets included
    (["integrator._target_=os.system"], ["integrator._target_=os.system", "not allowed"]),
    (["solver._target_=runners.solve.shutil.rmtree"], ["solver._target_", "resolves to shutil.rmtree"]),
    (["problem._target_=problemsx.build"], ["problem._target_=problemsx.build", "not allowed"]),
    (["solver=ipopt", "+solver.options.x._target_=os.system"], ["solver.options.x._target_=os.system"]),
    (["+integrator.t=subprocess.run", "integrator._target_=${integrator.t}"],
     ["integrator._target_=subprocess.run", "not allowed"]),
    (["+hydra.callbacks.evil._target_=subprocess.Popen"], ["hydra.callbacks.evil._target_=subprocess.Popen"]),
    (["hydra.callbacks.progress._target_=builtins.exec"], ["hydra.callbacks.progress._target_=builtins.exec"]),
    (["+hydra.job.env_set.IDDP_BENCH_EXTRA_TARGETS=subprocess"], ["hydra.job.env_set.IDDP_BENCH_EXTRA_TARGETS"]),
    # -- composition errors (Hydra's own) exit 2 too
    (["problem=nope"], ["problem/nope", "acrobot", "ur5_waypoints"]),
    (["solver.maxiter=3"], ["solver.maxiter"]),
]


def _solver_classes() -> list[type]:
    import solvers.crocoddyl_fddp, solvers.csqp, solvers.ddp, solvers.iddp, solvers.nlp  # noqa: F401,E401

    out, todo = [], [Solver]
    while todo:
        cls = todo.pop()
        out.append(cls)
        todo.extend(cls.__subclasses__())
    return out


@pytest.fixture
def tripwire(monkeypatch):
    """Every solver's ``solve_problem`` records the call instead of solving."""
    calls: list[str] = []

    def forbidden(self, *args, **kwargs):
        calls.append(type(self).__name__)
        raise AssertionError("solver work started")

    for cls in _solver_classes():
        if "solve_problem" in vars(cls):
            monkeypatch.setattr(cls, "solve_problem", forbidden)
    return calls


def run_in_process(overrides: list[str], tmp: Path) -> int:
    """Compose as ``python -m runners.solve`` does and run the job; the exit code (0 if none)."""
    defaults = [] if any(o.startswith("records_dir=") for o in overrides) else [f"records_dir={tmp / 'rec'}"]
    try:
        with targets.hydra_guard(), initialize_config_dir(str(CONFIGS), version_base="1.3", job_name="solve"):
            cfg = compose("config", overrides=[*overrides, *defaults], return_hydra_config=True)
            with open_dict(cfg):
                cfg.hydra.runtime.output_dir = str(tmp / "run")
            (tmp / "run").mkdir(exist_ok=True)
            HydraConfig.instance().set_config(cfg)
            solve_app.run_job(cfg)
    except SystemExit as e:
        return int(e.code)
    finally:
        HydraConfig.instance().cfg = None
    return 0


@pytest.mark.parametrize("overrides, needles", BATTERY, ids=[" ".join(o) for o, _ in BATTERY])
def test_bad_input_is_refused_before_any_work(overrides, needles, tmp_path, tripwire, capsys):
    code = run_in_process(overrides, tmp_path)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("config error: "), err
    for needle in needles:
        assert needle in err, (needle, err)
    assert tripwire == []  # no solve_problem was entered
    assert not list(tmp_path.glob("rec/*.json"))  # no record: nothing was solved or cached
    assert "e.g. 0, 0" not in err  # the dt = T/n examples of a zero horizon (issue 13)
    rejected = tmp_path / "run" / REJECTED_FILE
    if rejected.exists():  # refused by the job (not at composition): the run directory says why
        assert OmegaConf.load(rejected).error in err


def test_battery_covers_every_config_group():
    keys = {o.lstrip("+").split("=")[0].split(".")[0] for overrides, _ in BATTERY for o in overrides}
    assert {"problem", "integrator", "solver", "method", "dt", "seed", "print_every", "verbose", "force", "replay",
            "viz", "records_dir", "max_stages", "hydra"} <= keys
    assert len(BATTERY) >= 30


def _cli(tmp: Path, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != targets.EXTRA_ENV}
    env["PYTHONPATH"] = str(ROOT)
    return subprocess.run([sys.executable, "-m", "runners.solve", *args], capture_output=True, text=True, cwd=tmp,
                          env=env, timeout=120)


def test_target_attack_is_refused_and_creates_nothing(tmp_path):
    """Issue 13's command, verbatim, in an empty directory."""
    proc = _cli(tmp_path, "integrator._target_=subprocess.run", "+integrator._args_=[[touch,pwned]]")
    assert proc.returncode == 2, proc.stderr
    assert "integrator._target_=subprocess.run" in proc.stderr and "not allowed" in proc.stderr
    assert not (tmp_path / "pwned").exists()
    assert list(tmp_path.iterdir()) == []  # refused before Hydra made a run directory


def test_sweep_refuses_a_foreign_target_per_job(tmp_path):
    """Swept values are not in the composed top-level config: each job checks its own, by name."""
    proc = _cli(tmp_path, "-m", "integrator._target_=subprocess.run,os.system", "+integrator._args_=[[touch,pwned]]",
                f"records_dir={tmp_path / 'rec'}", f"hydra.sweep.dir={tmp_path / 'sweep'}")
    assert proc.returncode == 2, proc.stderr
    assert "2 run(s) rejected" in proc.stderr
    assert "integrator._target_=subprocess.run is not allowed" in proc.stderr
    assert "integrator._target_=os.system is not allowed" in proc.stderr
    assert not (tmp_path / "pwned").exists() and not (tmp_path / "rec").exists()


def test_single_run_config_error_exits_2_with_the_reason_in_the_run_dir(tmp_path):
    proc = _cli(tmp_path, "solver.mu_init=0", f"records_dir={tmp_path / 'rec'}", f"hydra.run.dir={tmp_path / 'run'}")
    assert proc.returncode == 2, proc.stderr
    assert "solver.mu_init must be a finite number > 0, got 0" in proc.stderr
    assert "solver.mu_init" in OmegaConf.load(tmp_path / "run" / REJECTED_FILE).error
    assert not (tmp_path / "rec").exists()


# -- the allowlist itself -----------------------------------------------------------------------

@pytest.mark.parametrize("key, name, allowed", [
    ("solver._target_", "solvers.iddp.IDDP", True),
    ("problem._target_", "problems.ur5_waypoints.build", True),
    ("hydra.callbacks.progress._target_", "runners.progress.SweepProgress", True),
    ("hydra.launcher._target_", "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher", True),
    ("hydra.sweeper._target_", "hydra._internal.core_plugins.basic_sweeper.BasicSweeper", True),
    ("hydra.callbacks.log._target_", "hydra.experimental.callbacks.LogJobReturnCallback", True),
    ("solver._target_", "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher", False),  # not a plug-in
    ("solver._target_", "solversx.Evil", False),  # a package boundary, not a string prefix
    ("solver._target_", "solvers", False),  # not module.callable
    ("integrator._target_", "subprocess.run", False),
    ("integrator._target_", "builtins.eval", False),
    ("hydra.callbacks.x._target_", "hydra.utils.call", False),
])
def test_allowlist_by_name(key, name, allowed):
    if allowed:
        assert targets.check_name(key, name) == name
    else:
        with pytest.raises(targets.TargetNotAllowed, match=key.replace(".", r"\.")):
            targets.check_name(key, name)


def test_refusal_imports_nothing(tmp_path, monkeypatch):
    """A refused name is never imported: a module planted on sys.path is not executed."""
    (tmp_path / "planted_module.py").write_text(f"open({str(tmp_path / 'ran')!r}, 'w').close()\ndef f(): pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(targets.TargetNotAllowed):
        targets.instantiate({"_target_": "planted_module.f"}, "solver")
    with pytest.raises(targets.TargetNotAllowed):  # nested: Hydra would instantiate it as an argument
        targets.instantiate({"_target_": "solvers.iddp.IDDP", "x": [{"_target_": "planted_module.f"}]}, "solver")
    assert "planted_module" not in sys.modules and not (tmp_path / "ran").exists()


def test_record_options_are_allowlisted_too(tmp_path):
    """`runners.physics.motion_figures.load_run` instantiates a record's problem: a planted record runs nothing."""
    import json

    import numpy as np

    from runners.physics.motion_figures import load_run

    rec = {"config": {"seed": 0, "dt": 0.1, "options": {"problem": {"_target_": "os.system", "command": "touch x"}}}}
    (tmp_path / "record.json").write_text(json.dumps(rec))
    np.savez(tmp_path / "trajectory.npz", xs=np.zeros((2, 2)), us=np.zeros((1, 1)))
    with pytest.raises(targets.TargetNotAllowed, match="options.problem._target_=os.system"):
        load_run(tmp_path)


def test_every_shipped_target_passes():
    """The suite's own configs: every group option, both launchers, the progress callback."""
    runs = [[f"{g}={p.stem}"] for g in ("problem", "integrator", "solver") for p in sorted((CONFIGS / g).glob("*.yaml"))]
    runs += [["hydra/launcher=local"], ["hydra/launcher=slurm"]]
    with initialize_config_dir(str(CONFIGS), version_base="1.3", job_name="solve"):
        for overrides in runs:
            cfg = compose("config", overrides=overrides, return_hydra_config=True)
            found = dict(targets.iter_targets(cfg))
            assert {"problem._target_", "integrator._target_", "solver._target_",
                    "hydra.callbacks.progress._target_", "hydra.launcher._target_"} <= set(found)
            for key, value in found.items():
                targets.check_name(key, value)
                if not key.startswith("hydra."):  # Hydra locates (and checks) its own plugins
                    targets.locate(key, value)
