"""The convergence regression check: its comparison rules, and proof that it fails when it should."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from runners.regress import compare, load_experiment

ROOT = Path(__file__).resolve().parents[2]
TOL = load_experiment()["tolerances"]


def _run(**kw):
    base = {"status": "converged", "success": True, "iterations": 20, "cost": 1.0, "max_constraint_violation": 1e-9,
            "max_dynamics_defect": 1e-10, "primal_residual": 1e-9, "dual_residual": 1e-7, "tolerance": 1e-6}
    base.update(kw)
    return base


def _verdicts(b, n):
    return {(r.run, r.metric): r.verdict for r in compare({"r": b}, {"r": n}, TOL) if r.verdict}


def test_rules():
    assert _verdicts(_run(), _run()) == {}
    assert _verdicts(_run(), _run(success=False, status="max_iter")) == {("r", "success"): "regression"}
    assert _verdicts(_run(iterations=20), _run(iterations=22)) == {}  # + max(2, 10 %) allowed
    assert _verdicts(_run(iterations=20), _run(iterations=23)) == {("r", "iterations"): "regression"}
    assert _verdicts(_run(iterations=100), _run(iterations=110)) == {}
    assert _verdicts(_run(iterations=100), _run(iterations=111)) == {("r", "iterations"): "regression"}
    assert _verdicts(_run(iterations=20), _run(iterations=15)) == {("r", "iterations"): "improvement"}
    assert _verdicts(_run(cost=1.0), _run(cost=1.0 + 2e-6)) == {("r", "cost"): "regression"}
    assert _verdicts(_run(cost=1.0), _run(cost=1.0 + 5e-7)) == {}
    assert _verdicts(_run(), _run(max_constraint_violation=2e-6)) == {("r", "max_constraint_violation"): "regression"}
    assert _verdicts(_run(success=False), _run()) == {("r", "success"): "improvement"}
    missing = compare({"r": _run()}, {}, TOL)
    assert [(r.metric, r.verdict) for r in missing] == [("run", "regression")]


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    d = tmp_path_factory.mktemp("regress")
    rec = d / "records"
    cmd = [sys.executable, "-m", "runners.solve", "problem=ur5_waypoints", "integrator=euler", "solver=iddp",
           "dt=0.1", "seed=0", "solver.compile=false", "verbose=false", f"records_dir={rec}", f"hydra.run.dir={d / 'run'}"]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    baseline = d / "baseline.json"
    subprocess.run([sys.executable, "-m", "runners.regress", "--update", "--records", str(rec), "--baseline",
                    str(baseline)], cwd=ROOT, check=True, capture_output=True)
    return rec, baseline


def _check(rec, baseline):
    return subprocess.run([sys.executable, "-m", "runners.regress", "--records", str(rec), "--baseline", str(baseline)],
                          cwd=ROOT, capture_output=True, text=True)


def test_unchanged_results_pass(records):
    proc = _check(*records)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 regressions" in proc.stdout


def test_check_fails_against_a_baseline_demanding_fewer_iterations(records, tmp_path):
    rec, baseline = records
    data = json.loads(baseline.read_text())
    (name, run), = data["runs"].items()
    assert run["success"] and run["iterations"] > 5
    run["iterations"] = run["iterations"] - 5  # the baseline now claims 5 fewer iterations than we take
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(data))
    proc = _check(rec, edited)
    assert proc.returncode == 1
    assert f"REGRESSION: {name}: iterations" in proc.stderr
