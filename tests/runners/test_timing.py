"""`runners.reporting.timing`: the core-seconds of each experiment's runs, per method, from their records."""
import json
from datetime import datetime, timedelta, timezone

import pytest

from runners.reporting import timing

T0 = datetime(2026, 12, 21, 12, 0, 0, tzinfo=timezone.utc)


def _record(recs, key, solver, integrator, wall, solve, end_s, protocol="paper"):
    rec = {"key": key, "status": "converged", "config": {"solver": solver, "integrator": integrator},
           "run_name": f"ur5_waypoints-{integrator}-{solver}-dt0.01-seed0[protocol={protocol}]",
           "wall_time_s": wall, "solve_time_s": solve,
           "provenance": {"cpu": "TestCPU", "date": (T0 + timedelta(seconds=end_s)).isoformat()}}
    (recs / f"{key}.json").write_text(json.dumps(rec))


def test_sums_per_method_span_and_missing_records(tmp_path):
    recs, mans = tmp_path / "records", tmp_path / "manifests"
    recs.mkdir()
    mans.mkdir()
    _record(recs, "a", "iddp", "euler", wall=2.0, solve=1.5, end_s=10.0)    # started at 8 s
    _record(recs, "b", "iddp", "euler", wall=1.0, solve=0.5, end_s=12.0)
    _record(recs, "c", "crocoddyl_fddp", "rk4", wall=4.0, solve=3.75, end_s=20.0)
    (mans / "table1.json").write_text(json.dumps({"experiment": "table1", "keys": ["a", "b", "c", "gone"]}))
    e = timing.experiment_time(mans / "table1.json", recs)
    assert e.missing == 1 and e.runs == 3
    iddp = e.methods["iddp · euler [protocol=paper]"]
    assert (iddp.runs, iddp.wall_s, iddp.solve_s) == (2, 3.0, 2.0)
    assert e.wall_s == 7.0 and e.solve_s == 5.75
    assert e.span_s == pytest.approx(12.0)  # first start 8 s (a: 10 − 2), last end 20 s
    out = tmp_path / "timing.md"
    assert timing.main(["--manifests", str(mans), "--records", str(recs), "--out", str(out)]) == 0
    text = out.read_text()
    rows = [line for line in text.splitlines() if line.startswith("| crocoddyl") or line.startswith("| iddp")]
    # costliest method first, with its share of the experiment's wall (4 of 7 core-s) and the median solve
    assert rows[0] == "| crocoddyl_fddp · rk4 [protocol=paper] | 1 | 3.8 | 4.0 | 57 % | 3.750 |"
    assert rows[1] == "| iddp · euler [protocol=paper] | 2 | 2.0 | 3.0 | 43 % | 1.000 |"
    assert "| table1 | 3 | 1 | 5.8 | 7.0 | 100 % | 12 |" in text and "TestCPU" in text


def test_top_folds_the_rest_and_bad_arguments_are_refused(tmp_path, capsys):
    recs, mans = tmp_path / "records", tmp_path / "manifests"
    recs.mkdir()
    mans.mkdir()
    for i, solver in enumerate(["s1", "s2", "s3"]):
        _record(recs, solver, solver, "euler", wall=float(3 - i), solve=0.5, end_s=10.0 + i)
    (mans / "peers.json").write_text(json.dumps({"experiment": "peers", "keys": ["s1", "s2", "s3"]}))
    text = timing.report([timing.experiment_time(mans / "peers.json", recs)], top=1)
    assert "| s1 · euler [protocol=paper] | 1 |" in text and "s2 · euler" not in text
    assert "| (2 more) | 2 | 1.0 | 3.0 | 50 % | |" in text
    with pytest.raises(SystemExit):
        timing.main(["--manifests", str(mans), "--records", str(recs), "--top", "0"])
    assert "--top must be >= 1" in capsys.readouterr().err
    assert timing.main(["--manifests", str(tmp_path / "none"), "--out", str(tmp_path / "t.md")]) == 1
