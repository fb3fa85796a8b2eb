"""Rerun recordings (`runners.physics.rerun_log`), the viewer launcher, and ``replay=mujoco viz=rerun``
end to end through `runners.solve`."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from runners.physics import mujoco_model  # noqa: F401  (first: picks the offscreen GL before mujoco is imported)

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def read_rrd(path) -> dict:
    """``{entity path: {"rows", "timelines", "times" (distinct values of the time timeline), "iterations"}}``."""
    out = {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        e = out.setdefault(chunk.entity_path, {"rows": 0, "timelines": set(), "times": set(), "iterations": set()})
        e["rows"] += chunk.num_rows
        e["timelines"] |= set(chunk.timeline_names)
        for key, col in (("times", "time"), ("iterations", "iteration")):
            if col in batch.schema.names:
                e[key] |= set(batch.column(col).cast("int64").to_pylist())  # durations as ns ticks
    return out


@pytest.fixture(scope="module")
def ur5_small():
    from problems.ur5_waypoints import build

    spec = build(seed=0)
    robot = spec.robot
    N, dt = 10, 0.1
    qs = [spec.q0 + 0.3 * np.sin(np.pi * k / N) for k in range(N + 1)]
    xs = np.array([np.r_[q, np.zeros(robot.nv)] for q in qs])
    us = np.tile(robot.gravity_compensation(spec.q0), (N, 1))
    trace = [{"iter": i, "primal_residual": 10.0 ** -i, "dual_residual": 10.0 ** (1 - i), "mu": 10.0 * 2 ** i,
              "alpha": 1.0} for i in range(4)]
    trace.append({"iter": 4, "primal_residual": 1e-9, "dual_residual": 1e-7, "mu": 160.0, "alpha": None})
    return spec, xs, us, dt, trace


def test_recording_has_the_robot_targets_and_trace(ur5_small, tmp_path):
    from runners.physics.rerun_log import write_rrd

    spec, xs, us, dt, trace = ur5_small
    N = len(us)
    path = write_rrd(tmp_path / "trajectory.rrd", spec, xs, us, dt, trace=trace, title="test",
                     replay={"feedforward": xs[:, :spec.robot.nq] + 0.01})
    ents = read_rrd(path)
    for e in ("/world/robot/skeleton", "/world/robot/joints", "/world/plan/ee", "/world/targets", "/world/plan/path",
              "/world/robot/links/shoulder_pan_joint", "/world/replay/feedforward/skeleton",
              "/solver/primal_residual", "/solver/dual_residual", "/solver/mu", "/solver/alpha", "/controls/u0"):
        assert e in ents, (e, sorted(ents))
    skel = ents["/world/robot/skeleton"]
    assert len(skel["times"]) == N + 1 and skel["rows"] == N + 1  # one frame per node
    expected_ns = {round(k * dt * 1e9) for k in range(N + 1)}
    assert skel["times"] == expected_ns  # the time timeline is in seconds (ns ticks)
    assert len(ents["/world/replay/feedforward/skeleton"]["times"]) == N + 1
    assert len(ents["/controls/u0"]["times"]) == N
    for key in ("primal_residual", "dual_residual", "mu", "alpha"):
        e = ents[f"/solver/{key}"]
        assert e["timelines"] == {"iteration"} and e["iterations"] == set(range(len(trace)))
    assert any(name.startswith("/world/robot/links/shoulder_pan_joint/") for name in ents)  # its mesh (Asset3D)


def test_view_prints_the_command_without_a_display(ur5_small, tmp_path, capsys):
    from runners.physics import view
    from runners.physics.rerun_log import write_rrd

    spec, xs, us, dt, trace = ur5_small
    write_rrd(tmp_path / "trajectory.rrd", spec, xs, us, dt, trace=trace, meshes=False)
    assert view.main([str(tmp_path), "--print"]) == 0
    out = capsys.readouterr().out
    assert f"{tmp_path / 'trajectory.rrd'}" in out and "rerun" in out
    assert view.main([str(tmp_path / "missing")]) == 2


def _solve(tmp: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "runners.solve", *args, f"records_dir={tmp / 'rec'}", f"hydra.run.dir={tmp / 'run'}"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(cmd, capture_output=True, text=True, cwd=tmp, env=env, timeout=300)


def test_solve_with_replay_and_viz(tmp_path):
    """``replay=mujoco viz=rerun``: the record gets both replay variants, the run dir a .rrd with N+1 frames."""
    proc = _solve(tmp_path, "problem=acrobot", "dt=0.1", "solver.max_iter=3", "replay=mujoco", "viz=rerun")
    assert proc.returncode == 0, proc.stderr
    rec = json.loads((tmp_path / "run" / "record.json").read_text())
    rp = rec["replay"]
    assert rp["engine"] == "mujoco" and rp["sim_dt"] == 0.001
    for variant in ("feedback", "feedforward"):
        m = rp[variant]
        assert m["replay_steps"] == 10 * 100 and m["replay_feedback"] == (variant == "feedback")
        for key in ("replay_tracking_error", "replay_constraint_error", "replay_energy_residual"):
            assert key in m
        assert set(m["replay_constraint_errors"]) == {"upright", "at_rest"}
    ents = read_rrd(tmp_path / "run" / "trajectory.rrd")
    assert len(ents["/world/robot/skeleton"]["times"]) == rec["config"]["N"] + 1
    assert "/world/replay/feedback/skeleton" in ents
    assert len(ents["/solver/primal_residual"]["iterations"]) == len(rec["trace"])
    # the cached record (it has the replay) is reused, and the recording rewritten
    (tmp_path / "run" / "trajectory.rrd").unlink()
    proc = _solve(tmp_path, "problem=acrobot", "dt=0.1", "solver.max_iter=3", "replay=mujoco", "viz=rerun")
    assert proc.returncode == 0 and "cached:" in proc.stdout, proc.stdout + proc.stderr
    assert (tmp_path / "run" / "trajectory.rrd").is_file()


def test_bad_replay_or_viz_value_is_a_config_error(tmp_path):
    proc = _solve(tmp_path, "problem=acrobot", "replay=bullet")
    assert proc.returncode == 2 and "replay must be one of ['none', 'mujoco']" in proc.stderr
