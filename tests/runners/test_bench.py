"""`runners.bench`'s arithmetic and its report, on synthetic measurements (no timing here)."""
import json
import math

import pytest

from runners import bench


def test_loglog_slope_and_linear_fit_recover_known_laws():
    power = [(n, 2e-6 * n ** 1.5) for n in (10, 20, 50, 100, 1000)]
    assert bench.loglog_slope(power) == pytest.approx(1.5, abs=1e-12)
    assert bench.loglog_slope(power, n_min=100) == pytest.approx(1.5, abs=1e-12)
    affine = [(n, 5e-4 + 3e-5 * n) for n in (10, 20, 50, 100, 1000)]
    a, b = bench.linear_fit(affine)
    assert a == pytest.approx(5e-4, rel=1e-9) and b == pytest.approx(3e-5, rel=1e-9)
    assert bench.loglog_slope(affine) < 0.9  # a fixed cost bends the log-log line


def _row(label, dt, seed, per_iter, success=True):
    return {"label": label, "dt": dt, "N": round(1 / dt), "seed": seed, "rep": 0, "status": "converged",
            "success": success, "iterations": 10, "solve_s": 10 * per_iter, "per_iter_s": per_iter,
            "phases": {"derivatives": per_iter / 2, "backward_pass": per_iter / 4, "linear_rollout": 0.0,
                       "line_search": per_iter / 8}, "python_per_iter_s": 1.25 * per_iter}


def test_report_only_regenerates_bench_md_from_raw_measurements(tmp_path):
    cfg = {"problem": "ur5_waypoints", "seeds": [0, 1], "dts": [0.01, 0.1], "repeats": 1,
           "reference": "croco_fddp_euler",
           "entries": {"iddp_euler": {}, "iddp_variational": {}, "croco_fddp_euler": {}}}
    rows = []
    for seed in (0, 1):
        for dt, base in ((0.01, 3e-3), (0.1, 4e-4)):
            rows += [_row("iddp_euler", dt, seed, 0.8 * base), _row("iddp_variational", dt, seed, 1.2 * base),
                     _row("croco_fddp_euler", dt, seed, base, success=False)]
    scal = {"iddp_euler": [[n, 1e-5 + 3e-5 * n] for n in (10, 100, 1000)]}
    raw = tmp_path / "bench.json"
    solo = [{"problem": "solo12_spin", "dt": 0.02, "compiled": c, "threads": n, "status": "converged",
             "iterations": 5, "per_iter_s": t, "solve_s": 5 * t, "build_s": 0.0, "background_build_s": 0.0,
             "lanes": c, "lanes_build_s": 40.0 if c else float("nan"), "per_iter_runs_s": [t, t]}
            for c, n, t in ((True, 1, 0.022), (True, 2, 0.021), (False, 1, 0.2))]
    raw.write_text(json.dumps({"cfg": cfg, "rows": rows, "scaling": scal, "solo": solo, "elapsed_s": 60.0,
                               "date": "2026-12-13T04:00:00+00:00"}))
    out, figs = tmp_path / "BENCH.md", tmp_path / "figures"
    assert bench.main(["--report-only", "--raw", str(raw), "--out", str(out), "--figures", str(figs)]) == 0
    text = out.read_text()
    assert "2026-12-13 04:00 UTC" in text
    assert "per-iteration ratio IDDP-Euler / Crocoddyl-FDDP-Euler at N=100: 0.800" in text
    assert "per-iteration ratio IDDP-variational / Crocoddyl-FDDP-Euler at N=100: 1.200" in text
    slope = bench.loglog_slope([tuple(p) for p in scal["iddp_euler"]])
    assert f"slope iddp_euler: {slope:.3f} (all N)" in text and ("NOT linear" in text) == (abs(slope - 1) > 0.1)
    assert "| croco_fddp_euler | 0.0" in text and "| 0/4 | 4/4 |" in text
    # the breakdown: phases and total of the Python loop ("other" = total − phases), then the default loop's time
    assert "| iddp_euler | 100 | 1.200 | 0.600 | 0.000 | 0.300 | 0.900 | 3.000 | 2.400 |" in text
    # the Solo rows: the default (compiled, one thread) under the plain key a script reads back, the others named
    assert "solo12_spin ms per iteration: 22.000" in text
    assert "solo12_spin ms per iteration (2 threads): 21.000" in text
    assert "solo12_spin ms per iteration (CasADi VM): 200.000" in text
    assert ("| solo12_spin | 0.02 | compiled, 2 threads | 0.0 | 0.0 | 40.0 | converged | 5 | 21.000 | 0.105 "
            "| 21.000, 21.000 |") in text
    assert "| solo12_spin | 0.02 | VM | 0.0 | 0.0 | — | converged |" in text  # no lanes library in the VM
    assert (figs / "bench_scaling.png").exists() and (figs / "bench_profile.png").exists()
    assert math.isfinite(slope)


def test_bench_entries_are_the_method_registry(tmp_path):
    """A method YAML with a table_row is benchmarked with no other edit; explicit entries still win."""
    from conftest import write_method_yaml
    from runners import bench

    write_method_yaml(tmp_path, "toy_euler", "toy", "euler", "Toy", "peer", 1)
    write_method_yaml(tmp_path, "paper_rk4", "p", "rk4", "P", "paper", 1)
    got = bench.bench_entries({"methods": ["paper", "peer"], "options": {"toy_euler": {"x": 1}}}, tmp_path)
    assert got == {"paper_rk4": {"solver": "p", "integrator": "rk4", "options": None},
                   "toy_euler": {"solver": "toy", "integrator": "euler", "options": {"x": 1}}}
    assert bench.bench_entries({"entries": {"a": {"solver": "s", "integrator": "euler"}}}, tmp_path) == {
        "a": {"solver": "s", "integrator": "euler"}}


def test_every_bench_entry_instantiates():
    """The bench builds each registry method's solver from its YAML, extended ones (iddp_feasible on iddp)
    composed as Hydra composes them."""
    from omegaconf import OmegaConf

    from runners import bench

    cfg = OmegaConf.to_container(OmegaConf.load(bench.CONFIG), resolve=True)["bench"]
    entries = bench.bench_entries(cfg)
    assert {"iddp_euler", "croco_euler", "iddp_feasible_euler", "ipopt_euler"} <= set(entries)
    for label, e in entries.items():
        solver = bench.plugin("solver", e["solver"], e.get("options"))
        assert hasattr(solver, "solve_problem"), label
    assert bench.plugin("solver", "iddp_feasible").opt.rollout == "nonlinear"
