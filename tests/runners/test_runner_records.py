"""Record schema, atomic IO, cache keys, run names (runners/records.py) and collection (runners/reporting/collect.py)."""
import copy
import json
import math

import numpy as np
import pytest

from runners import records
from runners.reporting.collect import load_records
from runners.records import RecordError, read_record, record_key, run_name, write_record


def make_record(**over) -> dict:
    rec = {
        "key": "k" * 64, "run_name": "acrobot-euler-iddp-dt0.1-seed0",
        "config": {"problem": "acrobot", "integrator": "euler", "solver": "iddp", "dt": 0.1, "seed": 0, "N": 10,
                   "options": {"solver": {"max_iter": 3}}},
        "status": "max_iter", "success": False, "solver_converged": False, "iterations": 3,
        "cost": 1.5, "max_constraint_violation": 0.25, "constraint_errors": {"upright": 0.25, "at_rest": 0.125},
        "max_dynamics_defect": 1e-3, "initial_state_defect": 0.0, "energy_residual": np.float64(0.5),
        "final_joint_speed": 0.125, "wall_time_s": 0.5, "time_per_iter_s": 0.5 / 3,
        "trace": [{"primal_residual": 1.0, "dual_residual": 0.5, "mu": 10.0, "alpha": np.nan}],
        "message": "", "provenance": {"date": "2026-01-01T00:00:00+00:00", "git_sha": "abc"},
    }
    rec.update(over)
    return rec


def test_roundtrip_nan_to_null(tmp_path):
    path = tmp_path / "r.json"
    write_record(path, make_record(cost=float("nan"), final_joint_speed=np.inf))
    raw = json.loads(path.read_text())  # strict JSON: no NaN literals
    assert raw["cost"] is None and raw["final_joint_speed"] is None and raw["trace"][0]["alpha"] is None
    assert raw["energy_residual"] == 0.5 and type(raw["energy_residual"]) is float
    assert read_record(path) == raw
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]  # no temp file left behind


@pytest.mark.parametrize("mutate, message", [
    (lambda r: r.pop("energy_residual"), "missing required key 'energy_residual'"),
    (lambda r: r["config"].pop("seed"), "missing required key 'config.seed'"),
    (lambda r: r.update(iterations=3.0), "key 'iterations' must be int"),
    (lambda r: r.update(iterations=True), "key 'iterations' must be int"),
    (lambda r: r.update(success="yes"), "key 'success' must be bool"),
    (lambda r: r.update(cost="1.5"), "key 'cost' must be int or float or null"),
    (lambda r: r.update(status="ok"), "key 'status' must be one of"),
    (lambda r: r.update(power_residual="5"), "key 'power_residual' must be int or float or null"),
    (lambda r: r["trace"][0].pop("mu"), "missing required key 'trace[0].mu'"),
])
def test_read_rejects_bad_records_naming_the_key(tmp_path, mutate, message):
    rec = records.to_jsonable(make_record())
    mutate(rec)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(rec))
    with pytest.raises(RecordError, match=message.replace("[", r"\[").replace("]", r"\]")) as e:
        read_record(path)
    assert str(path) in str(e.value)
    with pytest.raises(RecordError):  # and write_record refuses to write it
        write_record(tmp_path / "out.json", rec)
    assert not (tmp_path / "out.json").exists()


def test_record_without_a_newer_metric_reads_as_not_computed(tmp_path):
    """An older record (no ``power_residual``) is valid and collects as NaN, never as 0; a newer one
    keeps its value, and a null (non-finite trajectory) is NaN too."""
    old = make_record(key="a" * 64)
    assert "power_residual" not in old
    write_record(tmp_path / "a.json", old)
    write_record(tmp_path / "b.json", make_record(key="b" * 64, power_residual=5.0,
                                                  config={**old["config"], "seed": 1}))
    write_record(tmp_path / "c.json", make_record(key="c" * 64, power_residual=float("nan"),
                                                  config={**old["config"], "seed": 2}))
    df = load_records(tmp_path).set_index("key")
    assert df["power_residual"].dtype == "float64"
    assert math.isnan(df.loc["a" * 64, "power_residual"]) and math.isnan(df.loc["c" * 64, "power_residual"])
    assert df.loc["b" * 64, "power_residual"] == 5.0
    assert df.loc["a" * 64, "energy_residual"] == 0.5


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path):
    path = tmp_path / "r.json"
    write_record(path, make_record(cost=1.0))

    def crash(f):
        f.write(b'{"partial": ')
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        records._atomic_write(path, crash)
    assert read_record(path)["cost"] == 1.0
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_record_key_is_canonical_and_sensitive():
    cfg = {"problem": "ur5_waypoints", "dt": 0.05, "seed": 3, "options": {"solver": {"a": 1, "b": [1, 2]}}}
    reordered = {"options": {"solver": {"b": [1, 2], "a": 1}}, "seed": 3, "dt": 0.05, "problem": "ur5_waypoints"}
    k = record_key(cfg, version="v1")
    assert len(k) == 64 and k == record_key(reordered, version="v1")
    assert k != record_key({**cfg, "seed": 4}, version="v1")
    assert k != record_key({**cfg, "dt": 0.1}, version="v1")
    other = copy.deepcopy(cfg)
    other["options"]["solver"]["a"] = 2
    assert k != record_key(other, version="v1")
    assert k != record_key(cfg, version="v2")
    assert record_key(cfg) == record_key(cfg)  # the process's code version, cached


def test_source_hash_sees_uncommitted_edits(tmp_path):
    for d in records.SOURCE_DIRS:
        if d.endswith(".py"):
            (tmp_path / d).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / d).write_text("x = 1\n")
        else:
            (tmp_path / d).mkdir()
            (tmp_path / d / "m.py").write_text("x = 1\n")
    (tmp_path / "runners" / "tables.py").write_text("x = 1\n")
    (tmp_path / "solvers" / "__pycache__").mkdir()
    h0 = records.source_hash(tmp_path)
    (tmp_path / "solvers" / "__pycache__" / "m.cpython-311.pyc").write_bytes(b"junk")
    (tmp_path / "README.md").write_text("docs")
    assert records.source_hash(tmp_path) == h0  # bytecode and non-source files do not count
    (tmp_path / "solvers" / "m.py").write_text("x = 2\n")
    assert records.source_hash(tmp_path) != h0
    (tmp_path / "solvers" / "m.py").write_text("x = 1\n")
    assert records.source_hash(tmp_path) == h0
    (tmp_path / "runners" / "tables.py").write_text("x = 3\n")
    assert records.source_hash(tmp_path) == h0  # reporting code does not change what a run computes
    (tmp_path / "runners" / "metrics.py").write_text("x = 3\n")
    assert records.source_hash(tmp_path) != h0
    (tmp_path / "runners" / "metrics.py").write_text("x = 1\n")
    (tmp_path / "integrators" / "new.py").write_text("")
    assert records.source_hash(tmp_path) != h0


def test_git_sha_from_the_git_directory(tmp_path):
    sha = "0123456789abcdef0123456789abcdef01234567"
    git = tmp_path / ".git"
    (git / "refs" / "heads").mkdir(parents=True)
    assert records.git_sha(tmp_path) is None  # no HEAD yet
    (git / "HEAD").write_text("ref: refs/heads/main\n")
    (git / "packed-refs").write_text(f"# pack-refs with: peeled\n{sha} refs/heads/main\n")
    assert records.git_sha(tmp_path) == sha
    loose = "f" * 40
    (git / "refs" / "heads" / "main").write_text(loose + "\n")
    assert records.git_sha(tmp_path) == loose  # a loose ref wins over packed-refs
    (git / "HEAD").write_text(sha + "\n")  # detached
    assert records.git_sha(tmp_path) == sha
    assert records.git_sha(tmp_path / "nowhere") is None


def test_run_name_is_deterministic():
    assert run_name("ur5_waypoints", "euler", "iddp", 0.05, 3) == "ur5_waypoints-euler-iddp-dt0.05-seed3"
    a = run_name("acrobot", "rk4", "iddp", 0.1, 0, {"solver.mu_init": "100", "problem.T": "2.0"})
    b = run_name("acrobot", "rk4", "iddp", 0.1, 0, {"problem.T": "2.0", "solver.mu_init": "100"})
    assert a == b == "acrobot-rk4-iddp-dt0.1-seed0[problem.T=2.0,solver.mu_init=100]"


def test_record_key_misses_when_a_package_version_changes(monkeypatch):
    cfg = {"problem": "acrobot", "dt": 0.1, "seed": 0}
    key = record_key(cfg, version="v1")
    assert record_key(cfg, version="v1", stack=records.stack_versions()) == key
    real = records._version
    for pkg in records.PACKAGES:
        monkeypatch.setattr(records, "_version", lambda p, pkg=pkg: "0.0.0-other" if p == pkg else real(p))
        records._stack.cache_clear()
        assert record_key(cfg, version="v1") != key, pkg
        assert records.provenance()["packages"][pkg] == "0.0.0-other"  # the key hashes what provenance shows
    monkeypatch.setattr(records, "_version", real)
    records._stack.cache_clear()
    assert record_key(cfg, version="v1") == key


def test_provenance_fields():
    prov = records.provenance()
    assert set(prov["packages"]) == {*records.PACKAGES, "python"}
    assert {"pin", "crocoddyl", "mim-solvers", "casadi", "numpy", "numba"} <= set(records.PACKAGES)
    assert prov["packages"]["numpy"] == np.__version__
    assert prov["code_version"] == records.code_version()
    assert prov["date"].endswith("+00:00") and prov["hostname"] and prov["cpu"]


def test_load_records_one_row_per_run_and_newest_code_version(tmp_path):
    old = make_record(key="a" * 64, provenance={"date": "2026-01-01T00:00:00+00:00"}, cost=9.0)
    new = make_record(key="b" * 64, provenance={"date": "2026-02-01T00:00:00+00:00"}, cost=1.0)
    seed1 = make_record(key="c" * 64, config={**old["config"], "seed": 1}, status="error", cost=None,
                        constraint_errors={}, message="RuntimeError: x")
    for r in (old, new, seed1):
        write_record(tmp_path / f"{r['key']}.json", r)
    (tmp_path / "x.npz").write_bytes(b"")  # trajectories beside the records are not records
    df = load_records(tmp_path)
    assert len(df) == 2
    assert df["seed"].tolist() == [0, 1] and df["cost"].iloc[0] == 1.0 and math.isnan(df["cost"].iloc[1])
    assert df["status"].tolist() == ["max_iter", "error"]
    assert df["constraint_error.upright"].iloc[0] == 0.25 and math.isnan(df["constraint_error.upright"].iloc[1])
    assert df["n_trace"].tolist() == [1, 1]
    assert df["success"].dtype == bool and df["iterations"].dtype == np.int64
    assert len(load_records(tmp_path, latest_only=False)) == 3
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(RecordError, match="broken.json"):
        load_records(tmp_path)


def test_load_records_empty_dir(tmp_path):
    df = load_records(tmp_path)
    assert len(df) == 0 and {"problem", "dt", "seed", "cost", "success", "n_trace"} <= set(df.columns)
