"""Two processes writing one ``records_dir`` at once lose nothing and corrupt nothing.

1. Two writer processes drive the real write path (`runners.solve._finish`: trajectory, record,
   run-directory copies) over overlapping and distinct keys, many times, with payloads that name
   their writer, while reading back every file of the shared directory after each write.
2. Two real sweeps (`runners.solve -m`, acrobot, one iteration) with overlapping seeds share one
   records directory and one fresh code-generation cache.
"""
import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from problems import codegen
from runners.records import read_record

ROOT = Path(__file__).resolve().parents[2]
N = 200  # stages of the fake trajectories; with a 400-entry trace a record is ~60 kB: not one write() call

WRITER = textwrap.dedent('''
    import json, sys, time
    from pathlib import Path
    import numpy as np
    from runners.records import read_record
    from runners.solve import _finish

    tag, cache, out, go = float(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), Path(sys.argv[4])
    keys = json.loads(sys.argv[5])
    N = {N}

    class Result:
        xs, us = np.full((N + 1, 4), tag), np.full((N, 1), tag)

    def record(key):
        return {{"key": key, "run_name": "r-" + key,
                "config": {{"problem": "p", "integrator": "i", "solver": "s", "dt": 0.1, "seed": 0, "N": N,
                           "options": {{}}}},
                "status": "max_iter", "success": False, "solver_converged": False, "iterations": 400,
                "cost": tag, "max_constraint_violation": tag, "constraint_errors": {{"c": tag}},
                "max_dynamics_defect": tag, "initial_state_defect": 0.0, "energy_residual": tag,
                "final_joint_speed": tag, "wall_time_s": tag, "time_per_iter_s": tag, "message": "",
                "trace": [{{"primal_residual": tag, "dual_residual": tag, "mu": tag, "alpha": tag}}] * 400}}

    problems = []
    while not go.exists():
        time.sleep(0.001)
    for rnd in range(6):
        for key in keys:
            run_dir = out / f"{{rnd}}-{{key}}"
            _finish(record(key), Result, cache, run_dir)
            if read_record(run_dir / "record.json")["cost"] != tag:
                problems.append(f"{{run_dir}}: record of another writer")
            with np.load(run_dir / "trajectory.npz") as z:
                if set(np.unique(z["xs"])) != {{tag}}:
                    problems.append(f"{{run_dir}}: trajectory of another writer")
            for p in cache.glob("*.json"):  # every visible shared file is complete
                try:
                    read_record(p)
                    with np.load(p.with_suffix(".npz")) as z:
                        if z["xs"].shape != (N + 1, 4) or len(np.unique(z["xs"])) != 1:
                            problems.append(f"{{p}}: torn trajectory")
                except Exception as e:
                    problems.append(f"{{p}}: {{type(e).__name__}}: {{e}}")
    (out / "problems.json").write_text(json.dumps(problems))
''').format(N=N)


def test_two_writers_lose_nothing_and_corrupt_nothing(tmp_path):
    cache, go = tmp_path / "records", tmp_path / "go"
    (tmp_path / "writer.py").write_text(WRITER)
    shared = [f"shared{i}" for i in range(4)]
    plan = {1.0: shared + ["only1-a", "only1-b"], 2.0: ["only2-a", "only2-b"] + shared[::-1]}
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = {tag: subprocess.Popen([sys.executable, str(tmp_path / "writer.py"), str(tag), str(cache),
                                    str(tmp_path / f"w{tag:g}"), str(go), json.dumps(keys)],
                                   cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for tag, keys in plan.items()}
    time.sleep(3.0)  # both have imported runners.solve and wait on `go`: their writes overlap
    go.touch()
    for tag, p in procs.items():
        _, err = p.communicate(timeout=240)
        assert p.returncode == 0, err[-3000:]
        assert json.loads((tmp_path / f"w{tag:g}" / "problems.json").read_text()) == [], tag
    expected = set(shared) | {k for keys in plan.values() for k in keys}
    assert {p.stem for p in cache.glob("*.json")} == expected
    assert {p.stem for p in cache.glob("*.npz")} == expected
    assert [p.name for p in cache.iterdir() if p.suffix not in (".json", ".npz")] == [], "temporary files left"
    for key in expected:
        rec = read_record(cache / f"{key}.json")
        with np.load(cache / f"{key}.npz") as z:
            tags = set(np.unique(z["xs"])) | set(np.unique(z["us"]))
        owners = {t for t, keys in plan.items() if key in keys}
        assert rec["cost"] in owners and len(tags) == 1 and tags <= owners, key
        assert len(rec["trace"]) == 400
    for tag, keys in plan.items():  # each writer's run directories hold its own results
        assert len(list((tmp_path / f"w{tag:g}").glob("*/record.json"))) == 6 * len(keys)


def _sweep(tmp: Path, name: str, seeds: str, env: dict) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "runners.solve", "-m", "problem=acrobot", "dt=0.1", f"seed={seeds}",
           "solver.max_iter=1", "verbose=false", f"records_dir={tmp / 'records'}", f"hydra.sweep.dir={tmp / name}"]
    return subprocess.Popen(cmd, cwd=tmp, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_two_concurrent_sweeps_share_records_and_codegen_cache(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "IDDP_BENCH_CACHE": str(tmp_path / "casadi")}
    procs = [_sweep(tmp_path, "a", "0,1,2", env), _sweep(tmp_path, "b", "1,2,3", env)]
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, out[-2000:] + err[-3000:]
    recs = {p.stem: read_record(p) for p in (tmp_path / "records").glob("*.json")}
    assert sorted(r["config"]["seed"] for r in recs.values()) == [0, 1, 2, 3]
    for key, rec in recs.items():
        assert rec["status"] == "max_iter" and rec["iterations"] == 1, rec["message"][:500]
        with np.load(tmp_path / "records" / f"{key}.npz") as z:
            assert z["xs"].shape == (rec["config"]["N"] + 1, 4) and np.isfinite(z["xs"]).all()
    for name, seeds in (("a", {0, 1, 2}), ("b", {1, 2, 3})):
        runs = [read_record(p) for p in (tmp_path / name).glob("*/record.json")]
        assert {r["config"]["seed"] for r in runs} == seeds and {r["key"] for r in runs} <= set(recs)
    # both sweeps built (or raced to build) the same libraries: each one verifies
    libs = sorted((tmp_path / "casadi").glob("*.so"))
    assert libs and [p.name for p in (tmp_path / "casadi").iterdir()
                     if p.suffix not in (".so", ".json") and p.name != ".locks"] == []
    for lib in libs:
        assert codegen.verify(lib, json.loads(codegen.sidecar_path(lib).read_text())["inputs"]) is None
