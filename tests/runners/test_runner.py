"""`python -m runners.solve` / `runners.reporting.collect` end to end, in subprocesses, on tiny budgets."""
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from runners.records import REQUIRED, TRACE_KEYS, read_record

ROOT = Path(__file__).resolve().parents[2]
FAST = ("problem=acrobot", "dt=0.1", "solver.max_iter=2", "print_every=1")

PLUGIN = textwrap.dedent('''
    """Test-only solver plug-ins."""
    import numpy as np
    from solvers.base import Solver
    from solvers.result import Result

    class _TestPlugin(Solver):
        """Takes the YAML's options of whatever solver it replaces (solver._target_=...) and ignores them."""
        def __init__(self, **options):
            self.options = options

    class Boom(_TestPlugin):
        name = "boom"
        def prepare(self, problem, callback=None):
            self.callback = callback
        def run(self):
            self.callback({"iter": 0, "primal_residual": 1.5, "dual_residual": float("nan"), "mu": 10.0, "alpha": 1.0})
            raise RuntimeError("solver blew up on purpose")
        def result(self):
            raise AssertionError("unreachable")

    class ClaimsConvergence(_TestPlugin):
        """Returns the initial guess and says it converged."""
        name = "liar"
        def prepare(self, problem, callback=None):
            self.guess = (problem.xs0, problem.us0)
        def run(self):
            pass
        def result(self):
            return Result("converged", *self.guess, iterations=0,
                          trace=[{"primal_residual": 0.0, "dual_residual": 0.0, "mu": float("nan"), "alpha": float("inf")}])

    class NeedsMissingLibrary(Solver):
        def __init__(self, **options):
            import not_an_installed_library_xyz  # noqa: F401
        def prepare(self, problem, callback=None):
            raise AssertionError("unreachable")
        run = result = prepare

    class BadShape(_TestPlugin):
        name = "bad_shape"
        def prepare(self, problem, callback=None):
            pass
        def run(self):
            pass
        def result(self):
            return Result("converged", np.zeros((3, 4)), np.zeros((2, 1)), iterations=1)
''')


#: `python -m runners.solve` in a process where importlib.metadata reports another NumPy version
OTHER_NUMPY = ("import runpy, sys\nfrom importlib import metadata\nreal = metadata.version\n"
               "metadata.version = lambda p: '0.0.0-other' if p == 'numpy' else real(p)\n"
               "runpy.run_module('runners.solve', run_name='__main__', alter_sys=True)")


def solve(tmp: Path, *args: str, run: str = "run", multirun: bool = False,
          launcher: tuple[str, ...] = ("-m", "runners.solve")) -> subprocess.CompletedProcess:
    cmd = [sys.executable, *launcher, *(["-m"] if multirun else []), *args,
           f"records_dir={tmp / 'rec'}", f"hydra.run.dir={tmp / run}", f"hydra.sweep.dir={tmp / 'sweep'}"]
    # the test-only plug-ins (PLUGIN) live outside the suite: allowlisted from the environment only
    env = {**os.environ, "PYTHONPATH": f"{tmp}:{ROOT}", "IDDP_BENCH_EXTRA_TARGETS": "test_plugins"}
    return subprocess.run(cmd, capture_output=True, text=True, cwd=tmp, env=env, timeout=300)


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("solve")
    proc = solve(tmp, *FAST)
    assert proc.returncode == 0, proc.stderr
    return tmp, proc


def test_record_has_every_key_with_its_type(first_run):
    tmp, proc = first_run
    rec = read_record(tmp / "run" / "record.json")  # validates the schema
    for key, types in REQUIRED.items():
        assert isinstance(rec[key], types), key
    cfg = rec["config"]
    assert (cfg["problem"], cfg["integrator"], cfg["solver"], cfg["dt"], cfg["seed"]) == ("acrobot", "euler", "iddp", 0.1, 0)
    T = cfg["options"]["problem"]["T"]
    assert cfg["N"] == round(T / 0.1)
    assert cfg["options"]["solver"]["max_iter"] == 2
    assert cfg["options"]["solver"]["_target_"] == "solvers.iddp.IDDP"
    assert rec["run_name"] == "acrobot-euler-iddp-dt0.1-seed0[solver.max_iter=2]"
    assert rec["status"] == "max_iter" and rec["iterations"] == 2
    assert rec["success"] is False and rec["solver_converged"] is False
    assert len(rec["key"]) == 64
    assert set(rec["constraint_errors"]) == {"upright", "at_rest"}
    assert rec["max_constraint_violation"] == max(rec["constraint_errors"].values())
    assert rec["max_constraint_violation"] > 1.0  # two iterations do not swing the acrobot up
    assert 0 < rec["solve_time_s"] <= rec["wall_time_s"]
    assert rec["time_per_iter_s"] == pytest.approx(rec["solve_time_s"] / 2)
    assert 0 < rec["wall_time_s"] < 60
    assert len(rec["trace"]) == 3  # 2 steps + the final evaluation
    for entry in rec["trace"]:
        assert set(TRACE_KEYS) <= set(entry)
    assert rec["trace"][-1]["alpha"] is None  # NaN in the solver trace → null
    prov = rec["provenance"]
    assert prov["packages"]["pin"] and prov["packages"]["casadi"] and prov["packages"]["python"]
    assert prov["cpu"] and prov["hostname"] and prov["date"][:2] == "20"
    # the same record in the cache, under its key; the trajectory beside both
    assert json.loads((tmp / "rec" / f"{rec['key']}.json").read_text()) == rec
    traj = np.load(tmp / "run" / "trajectory.npz")
    assert traj["xs"].shape == (cfg["N"] + 1, 4) and traj["us"].shape == (cfg["N"], 1)
    # progress lines (print_every=1) and the summary
    assert proc.stdout.count("[iddp] it=") == 2
    assert "status=max_iter success=False iters=2" in proc.stdout


def test_second_run_is_cached_and_force_recomputes(first_run):
    tmp, _ = first_run
    rec = json.loads((tmp / "run" / "record.json").read_text())
    again = solve(tmp, *FAST, run="run2")
    assert again.returncode == 0, again.stderr
    assert "cached" in again.stdout and "[iddp] it=" not in again.stdout
    assert json.loads((tmp / "run2" / "record.json").read_text()) == rec
    assert (tmp / "run2" / "trajectory.npz").exists()
    forced = solve(tmp, *FAST, "force=true", run="run3")
    assert forced.returncode == 0, forced.stderr
    assert "cached" not in forced.stdout and forced.stdout.count("[iddp] it=") == 2
    new = json.loads((tmp / "rec" / f"{rec['key']}.json").read_text())
    assert new["key"] == rec["key"] and new["wall_time_s"] != rec["wall_time_s"]
    # a different option is a different key
    other = solve(tmp, "problem=acrobot", "dt=0.1", "solver.max_iter=1", run="run4")
    assert other.returncode == 0 and "cached" not in other.stdout
    assert json.loads((tmp / "run4" / "record.json").read_text())["key"] != rec["key"]


def test_another_numeric_stack_misses_the_cache(first_run):
    """The same configuration under another (reported) NumPy version is solved again, under a new key."""
    tmp, _ = first_run
    rec = json.loads((tmp / "run" / "record.json").read_text())
    other = solve(tmp, *FAST, run="run_stack", launcher=("-c", OTHER_NUMPY))
    assert other.returncode == 0, other.stderr
    assert "cached" not in other.stdout and other.stdout.count("[iddp] it=") == 2
    new = json.loads((tmp / "run_stack" / "record.json").read_text())
    assert new["key"] != rec["key"] and new["provenance"]["packages"]["numpy"] == "0.0.0-other"
    assert new["config"] == rec["config"] and (tmp / "rec" / f"{rec['key']}.json").exists()


@pytest.mark.parametrize("args, needles", [
    (("problem=nope",), ["problem/nope", "acrobot", "ur5_waypoints"]),
    (("problem=acrobot", "dt=-1"), ["dt", "> 0"]),
    (("problem=acrobot", "dt=abc"), ["dt", "> 0"]),
    (("problem=acrobot", "dt=0.03"), ["dt=0.03", "problem.T", "whole number"]),
    (("problem=ur5_waypoints", "dt=0.2"), ["dt=0.2", "waypoint_0", "0.3"]),
    (("problem=acrobot", "seed=1.5"), ["seed", "integer", "1.5"]),
    (("problem=acrobot", "seed=abc"), ["seed", "integer", "abc"]),
    (("problem=acrobot", "+solver.bogus=1"), ["bogus", "allowed", "max_iter"]),
    (("problem=acrobot", "+problem.bogus=1"), ["problem", "bogus"]),
    (("problem=acrobot", "solver._target_=solvers.nope.Nope"), ["solver", "solvers.nope.Nope"]),
])
def test_bad_input_exits_nonzero_naming_the_key(tmp_path, args, needles):
    proc = solve(tmp_path, *args)
    assert proc.returncode != 0
    err = proc.stderr + proc.stdout
    for needle in needles:
        assert needle in err, (needle, err)
    assert not (tmp_path / "rec").exists() or not list((tmp_path / "rec").glob("*.json"))


def test_solver_exception_becomes_an_error_record(tmp_path):
    (tmp_path / "test_plugins.py").write_text(PLUGIN)
    args = ("problem=acrobot", "dt=0.1", "solver._target_=test_plugins.Boom")
    proc = solve(tmp_path, *args)
    assert proc.returncode == 1, proc.stderr  # the solver raised: exit 1, and the record says why
    assert "solver blew up on purpose" in proc.stderr
    rec = read_record(tmp_path / "run" / "record.json")
    assert rec["status"] == "error" and rec["success"] is False and rec["solver_converged"] is False
    assert rec["message"].startswith("RuntimeError: solver blew up on purpose")
    assert "test_plugins.py" in rec["message"]  # traceback tail
    assert rec["cost"] is None and rec["constraint_errors"] == {}
    assert rec["trace"] == [{"iter": 0, "primal_residual": 1.5, "dual_residual": None, "mu": 10.0, "alpha": 1.0}]
    assert (tmp_path / "rec" / f"{rec['key']}.json").exists()
    assert not (tmp_path / "run" / "trajectory.npz").exists()
    # an error record is not a cached success: the next run solves again
    again = solve(tmp_path, *args, run="run2")
    assert again.returncode == 1 and "cached" not in again.stdout
    assert "solver blew up on purpose" in again.stderr


def test_missing_solver_library_becomes_an_error_record(tmp_path):
    (tmp_path / "test_plugins.py").write_text(PLUGIN)
    proc = solve(tmp_path, "problem=acrobot", "dt=0.1", "solver._target_=test_plugins.NeedsMissingLibrary")
    assert proc.returncode == 1, proc.stderr
    rec = read_record(tmp_path / "run" / "record.json")
    assert rec["status"] == "error" and "not_an_installed_library_xyz" in rec["message"]
    assert rec["message"].startswith("building the run failed")
    assert rec["config"]["N"] == round(rec["config"]["options"]["problem"]["T"] / 0.1)
    assert rec["wall_time_s"] is None and rec["iterations"] == 0


def test_success_is_measured_not_taken_from_the_solver(tmp_path):
    (tmp_path / "test_plugins.py").write_text(PLUGIN)
    proc = solve(tmp_path, "problem=acrobot", "dt=0.1", "solver._target_=test_plugins.ClaimsConvergence")
    assert proc.returncode == 0, proc.stderr
    rec = read_record(tmp_path / "run" / "record.json")
    assert rec["status"] == "converged" and rec["solver_converged"] is True
    assert rec["success"] is False
    assert rec["constraint_errors"]["upright"] == pytest.approx(np.pi)  # still hanging at q = (π, 0)
    assert rec["trace"][0]["mu"] is None and rec["trace"][0]["alpha"] is None  # NaN, inf → null
    # a result of the wrong shape is recorded as an error, not a crash
    proc = solve(tmp_path, "problem=acrobot", "dt=0.1", "solver._target_=test_plugins.BadShape", run="run2")
    assert proc.returncode == 1, proc.stderr
    rec = read_record(tmp_path / "run2" / "record.json")
    assert rec["status"] == "error" and "evaluation of the returned trajectory failed" in rec["message"]


def test_multirun_then_collect(tmp_path):
    proc = solve(tmp_path, "problem=acrobot", "dt=0.1,0.2", "seed=0,1", "solver.max_iter=1", "verbose=false",
                 multirun=True)
    assert proc.returncode == 0, proc.stderr
    assert len(list((tmp_path / "rec").glob("*.json"))) == 4
    assert len(list((tmp_path / "sweep").glob("*/record.json"))) == 4
    out = tmp_path / "runs.parquet"
    # this checkout's runners (not whatever `runners` the interpreter has installed)
    col = subprocess.run([sys.executable, "-m", "runners.reporting.collect", str(tmp_path / "rec"), str(out)],
                         capture_output=True, text=True, cwd=tmp_path, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert col.returncode == 0, col.stderr
    df = pd.read_parquet(out)
    assert len(df) == 4
    assert sorted(zip(df["dt"], df["seed"])) == [(0.1, 0), (0.1, 1), (0.2, 0), (0.2, 1)]
    assert set(df["problem"]) == {"acrobot"} and set(df["status"]) == {"max_iter"}
    assert (df["n_trace"] == 2).all() and (df["iterations"] == 1).all()
    assert {"cost", "energy_residual", "power_residual", "max_dynamics_defect", "constraint_error.upright"} <= set(df.columns)
    assert df["success"].dtype == bool and df["cost"].dtype == float
    # every new record carries the power residual, Δt⁻¹ × the work–energy balance
    assert df["power_residual"].notna().all()
    assert (df["power_residual"] - df["energy_residual"] / df["dt"]).abs().max() <= 1e-9 * df["power_residual"].max()
    T = read_record(next((tmp_path / "rec").glob("*.json")))["config"]["options"]["problem"]["T"]
    assert (df["N"] == (T / df["dt"]).round().astype(int)).all()


def test_rejected_combination_does_not_stop_the_sweep(tmp_path):
    """dt=0.03 does not divide T = 1 s: that job is rejected, the other two are solved and
    recorded, and the sweep exits 2 at the end naming the rejected override and the key."""
    proc = solve(tmp_path, "problem=acrobot", "dt=0.1,0.03,0.2", "solver.max_iter=1", multirun=True)
    assert proc.returncode == 2, proc.stderr
    assert len(list((tmp_path / "rec").glob("*.json"))) == 2
    assert sorted(read_record(p)["config"]["dt"] for p in (tmp_path / "sweep").glob("*/record.json")) == [0.1, 0.2]
    assert "1 run(s) rejected" in proc.stderr and "dt=0.03" in proc.stderr and "problem.T" in proc.stderr
    assert "rejected 1" in proc.stdout
