"""The robustness summary (runners/reporting/robustness.py): Wilson intervals, protocol matching, cell counts."""
import pytest
from omegaconf import OmegaConf

from runners import records
from runners.reporting.robustness import protocol_of, protocol_overrides, summarize, wilson_interval


def test_wilson_interval_closed_form():
    # k = n = 10: lower bound n/(n + z²) = 10/13.8415 (the p = 1 case of the score interval)
    lo, hi = wilson_interval(10, 10)
    assert lo == pytest.approx(10 / (10 + 1.959964 ** 2), rel=1e-9) and hi == pytest.approx(1.0, abs=1e-15)
    lo, hi = wilson_interval(5, 10)  # symmetric about 1/2
    assert lo == pytest.approx(1 - hi, abs=1e-12) and lo == pytest.approx(0.236593, abs=1e-6)
    assert wilson_interval(0, 0) != wilson_interval(0, 0)  # nan: no runs, no interval


def _ur5_options(**over):
    cfg = OmegaConf.to_container(OmegaConf.load(records.ROOT / "configs" / "problem" / "ur5_waypoints.yaml"))
    cfg.update(over)
    return cfg


def test_protocol_is_read_from_the_problem_options():
    protos = protocol_overrides()
    assert set(protos) >= {"paper", "regularized", "workspace"}
    assert protocol_of(_ur5_options(), protos) == "regularized"  # the task's YAML defaults
    assert protocol_of(_ur5_options(velocity_weight=0.0), protos) == "paper"
    ws = _ur5_options(velocity_weight=0.0, q0=[0.0] * 6, waypoint_spread=3.14159, terminal_rest="ee_velocity")
    assert protocol_of(ws, protos) == "workspace"  # the most specific match, not "paper"
    assert protocol_of(_ur5_options(velocity_weight=0.3), protos) is None


def test_summary_counts_failures_as_failures():
    protos = protocol_overrides()
    opts = _ur5_options(velocity_weight=0.0)

    def rec(seed, status, success, it):
        return {"config": {"problem": "ur5_waypoints", "solver": "iddp", "integrator": "euler", "dt": 0.05,
                           "seed": seed, "options": {"problem": opts}},
                "status": status, "success": success, "iterations": it, "solve_time_s": 0.1}

    rows = summarize([rec(0, "converged", True, 40), rec(1, "converged", True, 60), rec(2, "max_iter", False, 500),
                      rec(3, "converged", False, 30)], protos)
    assert len(rows) == 1
    r = rows[0]
    assert (r["protocol"], r["n"], r["solved"]) == ("paper", 4, 2)
    assert r["median_iter"] == 50  # of the solved runs only
    assert r["failures"] == {"constraints": 1, "max_iter": 1}


def test_each_initial_guess_is_its_own_cell():
    protos = protocol_overrides()

    def rec(seed, guess, success):
        opts = _ur5_options(velocity_weight=0.0, initial_guess=guess)
        return {"config": {"problem": "ur5_waypoints", "solver": "iddp", "integrator": "euler", "dt": 0.05,
                           "seed": seed, "options": {"problem": opts}},
                "status": "converged" if success else "max_iter", "success": success, "iterations": 40,
                "solve_time_s": 0.1}

    old = rec(2, "rest", False)
    del old["config"]["options"]["problem"]["initial_guess"]  # a record from before the key: the rest guess
    rows = summarize([rec(0, "rest", True), rec(1, "waypoint_ik", True), rec(0, "waypoint_ik", True), old], protos)
    by_guess = {r["guess"]: (r["n"], r["solved"]) for r in rows}
    assert by_guess == {"rest": (2, 1), "waypoint_ik": (2, 2)}
    assert [r["guess"] for r in rows] == ["rest", "waypoint_ik"]


def test_name_overrides_inverts_run_name():
    extra = {"protocol": "workspace", "problem.q0": [0.0, 0.5], "solver.mu_init": 100.0}
    name = records.run_name("ur5_waypoints", "euler", "iddp", 0.05, 3, extra)
    assert records.name_overrides(name) == {"problem.q0": "[0,0.5]", "protocol": "workspace", "solver.mu_init": "100"}
    assert records.name_overrides(records.run_name("ur5_waypoints", "euler", "iddp", 0.05, 3)) == {}


def test_a_solver_option_override_is_its_own_row():
    protos = protocol_overrides()

    def rec(seed, extra, success):
        name = records.run_name("ur5_waypoints", "euler", "iddp", 0.05, seed, {"protocol": "paper", **extra})
        return {"run_name": name,
                "config": {"problem": "ur5_waypoints", "solver": "iddp", "integrator": "euler", "dt": 0.05,
                           "seed": seed, "options": {"problem": _ur5_options(velocity_weight=0.0),
                                                     "solver": extra}},
                "status": "converged" if success else "max_iter", "success": success, "iterations": 40,
                "solve_time_s": 0.1}

    scaled = {"solver.dynamics_row_scaling": "jacobian"}
    rows = summarize([rec(0, {}, False), rec(0, scaled, True), rec(1, scaled, True)], protos)
    assert [(r["variant"], r["n"], r["solved"]) for r in rows] == [
        ("—", 1, 0), ("solver.dynamics_row_scaling=jacobian", 2, 2)]
