"""Tables I–III are a pure function of the collected records: known inputs, known cells.

Records are made by hand (schema-valid, written with `runners.records.write_record`) and
collected with `runners.reporting.collect.load_records`, so the tables are tested on exactly what
the real pipeline hands them.
"""
import math

import pandas as pd
import pytest

from runners import records

from runners.reporting import collect, tables
from runners.reporting.tables import DTS, NOT_RUN, PAPER_METHODS, fmt_sig

PAIR = {m.name: (m.solver, m.integrator) for m in PAPER_METHODS}
ABSENT = object()  # a metric the record does not have (made before the metric existed)


def make_record(method: str, dt: float, seed: int, *, status="converged", success=True, cost=1.0,
                energy=1.0, cv=0.0, iterations=10, wall=0.5, extra: str | None = None,
                date="2026-01-01T00:00:00+00:00", problem="ur5_waypoints", version="v1", power=ABSENT,
                converged=None) -> dict:
    """A schema-valid record; ``power`` defaults to ``energy / dt`` (the identity of the two residuals).
    ``extra`` (the run name's overrides) defaults to the tables' protocol on the UR5 task, none elsewhere."""
    solver, integrator = PAIR.get(method, method.split("+"))
    if extra is None:
        extra = f"[protocol={tables.PROTOCOL}]" if problem == tables.PROBLEM and tables.PROTOCOL != "regularized" else ""
    config = {"problem": problem, "integrator": integrator, "solver": solver, "dt": dt, "seed": seed,
              "N": round(1.0 / dt), "options": {"solver": {"max_iter": 500}, "extra": extra}}
    rec = {
        "key": records.record_key(config, version), "run_name": records.run_name(problem, integrator, solver, dt, seed)
        + extra, "config": config, "status": status, "success": success,
        "solver_converged": status == "converged" if converged is None else converged, "iterations": iterations,
        "cost": None if status == "error" else cost, "max_constraint_violation": None if status == "error" else cv,
        "constraint_errors": {}, "max_dynamics_defect": 0.0, "initial_state_defect": 0.0,
        "energy_residual": None if status == "error" else energy, "final_joint_speed": 0.0,
        "wall_time_s": wall, "solve_time_s": wall, "time_per_iter_s": wall / max(iterations, 1), "trace": [],
        "message": "RuntimeError: boom" if status == "error" else "",
        "provenance": {"date": date, "git_sha": "abc", "code_version": version, "hostname": "h", "cpu": "cpu",
                       "n_cpus": 2, "packages": {"numpy": "2"}},
    }
    if power is not ABSENT:
        rec["power_residual"] = power
    elif status != "error":
        rec["power_residual"] = energy / dt
    return rec


def frame(tmp_path, recs) -> pd.DataFrame:
    d = tmp_path / "rec"
    for r in recs:
        records.write_record(d / f"{r['key']}.json", r)
    return collect.load_records(d)


def cell(t: tables.Table, method: str, dt: float) -> str:
    row = [m.name for m in PAPER_METHODS].index(method)
    return t.rows[row][2 + list(DTS).index(dt)]


@pytest.fixture
def grid(tmp_path):
    """10 seeds: IDDP/Euler solves all, Croco/RK4 solves seeds 0-2 at 100 ms and nothing else is run
    except Croco/Euler at 50 ms (seed 0 hits max_iter, seed 1 raises, seeds 2-9 solve)."""
    recs = [make_record("iddp_euler", dt, s, cost=1.0 + s, energy=float(s)) for dt in DTS for s in range(10)]
    recs += [make_record("croco_rk4", 0.1, s, success=s < 3, cv=0.0 if s < 3 else 2e-2) for s in range(10)]
    recs += [make_record("croco_euler", 0.05, 0, status="max_iter", success=False, iterations=500),
             make_record("croco_euler", 0.05, 1, status="error", success=False)]
    recs += [make_record("croco_euler", 0.05, s) for s in range(2, 10)]
    return frame(tmp_path, recs)


def test_table1_proportions_not_run_and_errors(grid):
    t = tables.table1_success(grid)
    assert [r[:2] for r in t.rows] == [["IDDP", "Euler"], ["IDDP", "Variational"], ["IDDP (paper §II)", "Euler"],
                                       ["IDDP (paper §II)", "Variational"], ["Croco", "Euler"], ["Croco", "RK4"]]
    assert t.header == ["Method", "integrator", "10 ms", "20 ms", "50 ms", "100 ms"]
    assert all(cell(t, "iddp_euler", dt) == "1.00" for dt in DTS)
    assert cell(t, "croco_rk4", 0.1) == "0.30"
    assert cell(t, "croco_euler", 0.05) == "0.80 [1 error]"
    assert cell(t, "iddp_variational", 0.01) == NOT_RUN
    assert cell(t, "croco_rk4", 0.01) == NOT_RUN
    assert "over 10 runs (seeds 0–9)" in t.title
    data = t.data.set_index(["method", "dt"])
    assert data.loc[("croco_rk4", 0.1), "n_success"] == 3
    assert data.loc[("croco_rk4", 0.1), "solver_converged_rate"] == 1.0
    assert math.isnan(data.loc[("iddp_variational", 0.02), "success_rate"])
    assert all(c for row in t.rows for c in row), "no blank cell"
    assert "solved = converged and every hard constraint" in t.title


def test_table1_headline_is_the_solvers_convergence(grid, tmp_path):
    """The paper's criterion: Croco/RK4 at 100 ms converged on all 10 seeds though only 3 met the constraints."""
    t = tables.table1(grid)
    assert "proportion of converged instances" in t.title and "the paper's criterion" in t.title
    assert cell(t, "croco_rk4", 0.1) == "1.00"
    assert cell(t, "croco_euler", 0.05) == "0.80 [1 error]"  # max_iter and error do not count
    d = t.data.set_index(["method", "dt"]).loc[("croco_rk4", 0.1)]
    assert (d["rate"], d["n_converged"], d["n_success"], d["success_rate"]) == (1.0, 10, 3, 0.3)
    # a run that says it converged though the strict score fails it counts here, and only here
    df = frame(tmp_path / "conv", [make_record("iddp_euler", 0.1, s, status="max_iter", success=False, converged=s < 2)
                                   for s in range(4)])
    assert cell(tables.table1(df), "iddp_euler", 0.1) == "0.50"
    assert cell(tables.table1_success(df), "iddp_euler", 0.1) == "0.00"
    with pytest.raises(ValueError, match="scoring must be one of"):
        tables.table1(grid, scoring="cost")


def test_table1_uncommon_count_is_spelled_out(tmp_path):
    recs = [make_record("iddp_euler", 0.1, s) for s in range(4)] + [make_record("iddp_euler", 0.05, 0)]
    recs += [make_record("iddp_euler", 0.05, 1, status="max_iter", success=False)]
    t = tables.table1(frame(tmp_path, recs))
    assert cell(t, "iddp_euler", 0.1) == "1.00"
    assert cell(t, "iddp_euler", 0.05) == "0.50 (1/2)"


def test_table2_failures_render_as_failures(grid, tmp_path):
    t = tables.table2(grid)
    assert cell(t, "iddp_euler", 0.01) == "1.000"  # seed 0: cost 1.0, three decimals
    assert cell(t, "croco_euler", 0.05) == "fail (max_iter)"
    assert cell(t, "croco_rk4", 0.1) == "1.000"
    assert cell(t, "croco_euler", 0.1) == NOT_RUN
    assert "seed 0" in t.title
    err = tables.table2(frame(tmp_path / "e", [make_record("croco_euler", 0.05, 0, status="error", success=False),
                                               make_record("croco_rk4", 0.05, 0, success=False, cv=2.5e-2, cost=8.5)]))
    assert cell(err, "croco_euler", 0.05) == "fail (error)"
    assert cell(err, "croco_rk4", 0.05) == "fail (constraints 2.5e-02, cost 8.500)"
    assert all(c for row in err.rows for c in row)


def test_table3_mean_std_over_instances(grid):
    t = tables.table3_energy_residual(grid)
    # energies 0..9: mean 4.5, sample std 3.03
    assert cell(t, "iddp_euler", 0.02) == "4.50 (3.03)"
    # Croco/Euler 50 ms: the error run has no trajectory (9 values of 1.0)
    assert cell(t, "croco_euler", 0.05) == "1.00 (0) (n=9) [1 error]"
    assert cell(t, "iddp_variational", 0.05) == NOT_RUN
    d = t.data.set_index(["method", "dt"])
    assert d.loc[("iddp_euler", 0.02), "residual_mean"] == pytest.approx(4.5)
    assert d.loc[("iddp_euler", 0.02), "residual_std"] == pytest.approx(pd.Series(range(10)).std())
    assert "work–energy residual" in t.title


def test_table3_headline_is_the_power_residual(grid, tmp_path):
    t = tables.table3(grid)
    assert "power residual Σ_k |ΔE_m,k/Δt − P_k|" in t.title
    assert cell(t, "iddp_euler", 0.02) == "225 (151)"  # energies 0..9 over Δt = 20 ms: × 50
    assert cell(t, "croco_euler", 0.05) == "20.0 (0) (n=9) [1 error]"
    # records made before the metric existed: "not computed", never 0; the work–energy table still has them
    recs = [make_record("iddp_euler", 0.1, s, status="diverged", success=False, power=None) for s in range(2)]
    for r in recs:
        r["energy_residual"] = None  # a non-finite trajectory: both residuals null
    assert cell(tables.table3(frame(tmp_path / "nan", recs)), "iddp_euler", 0.1) == "fail (no trajectory)"
    recs = [make_record("iddp_euler", 0.1, s, energy=2.0) for s in range(3)]
    for r in recs[:2]:
        del r["power_residual"]
    mixed = frame(tmp_path / "mixed", recs)
    assert cell(tables.table3(mixed), "iddp_euler", 0.1) == "20.0 (–) (n=1)"
    d = tables.table3(mixed).data.set_index(["method", "dt"]).loc[("iddp_euler", 0.1)]
    assert d["n_not_computed"] == 2 and d["n_values"] == 1
    for r in recs:
        r.pop("power_residual", None)
    none = frame(tmp_path / "none", recs)
    assert cell(tables.table3(none), "iddp_euler", 0.1) == "not computed"
    assert cell(tables.table3_energy_residual(none), "iddp_euler", 0.1) == "2.00 (0)"
    with pytest.raises(ValueError, match="metric must be one of"):
        tables.table3(grid, metric="cost")


def test_only_protocol_runs_newest_first(tmp_path):
    recs = [make_record("iddp_euler", 0.1, 0, success=False, status="max_iter", extra="[solver.max_iter=3]"),
            make_record("iddp_euler", 0.1, 1, success=False, status="max_iter", date="2026-01-01T00:00:00+00:00"),
            make_record("iddp_euler", 0.1, 1, success=True, date="2026-02-01T00:00:00+00:00", version="v2")]
    df = frame(tmp_path, recs)
    t = tables.table1(df)
    assert cell(t, "iddp_euler", 0.1) == "1.00"  # seed 0 ran with extra options: left out; seed 1: newest
    assert tables.table1(df, any_options=True).data.set_index(["method", "dt"]).loc[("iddp_euler", 0.1), "n_runs"] == 2
    other = frame(tmp_path / "o", [make_record("iddp_euler", 0.1, 0, problem="acrobot")])
    assert cell(tables.table1(other), "iddp_euler", 0.1) == NOT_RUN
    # another protocol's run (no override: the task YAML's defaults, `regularized`) is not the tables' protocol
    assert tables.PROTOCOL == "paper" and f"protocol `{tables.PROTOCOL}`" in t.title
    reg = frame(tmp_path / "r", [make_record("iddp_euler", 0.1, 0, extra=""),
                                 make_record("iddp_euler", 0.1, 1, extra="[protocol=workspace]")])
    assert cell(tables.table1(reg), "iddp_euler", 0.1) == NOT_RUN
    assert list(tables.protocol_runs(reg, protocol="regularized")["seed"]) == [0]
    assert list(tables.protocol_runs(reg, protocol="workspace")["seed"]) == [1]


def test_empty_frame_gives_not_run_everywhere(tmp_path):
    (tmp_path / "none").mkdir()
    df = collect.load_records(tmp_path / "none")
    for fn in tables.TABLES.values():
        t = fn(df)
        assert {c for row in t.rows for c in row[2:]} == {NOT_RUN}


def test_renderings_are_deterministic_and_titled(grid, tmp_path):
    written = tables.write_tables(grid, tmp_path / "out")
    for name, t in written.items():
        md = (tmp_path / "out" / f"{name}.md").read_text()
        tex = (tmp_path / "out" / f"{name}.tex").read_text()
        csv = pd.read_csv(tmp_path / "out" / f"{name}.csv")
        assert md.splitlines()[0] == f"**{t.title}**"
        assert tex.splitlines()[0] == f"% {t.title}" and r"\begin{tabular}{llrrrr}" in tex
        assert len(csv) == len(PAPER_METHODS) * len(DTS) and csv["cell"].notna().all()
        assert md == tables.to_markdown(tables.TABLES[name](grid))  # same input, same bytes
    assert r"ur5\_waypoints" in (tmp_path / "out" / "table1.tex").read_text()


@pytest.mark.parametrize("x, text", [(5.8123, "5.81"), (10.94, "10.9"), (14.5, "14.5"), (0.0123, "0.0123"),
                                     (1234.4, "1234"), (4.03e42, "4.0e42"), (1.26e43, "1.3e43"), (0.0, "0"),
                                     (5.44e-3, "5.4e-3"), (9.96e5, "1.0e6")])
def test_significant_digit_format(x, text):
    assert fmt_sig(x) == text


def test_table_rows_match_method_configs():
    from omegaconf import OmegaConf

    for m in (*tables.PAPER_METHODS, *tables.PEER_METHODS):
        cfg = OmegaConf.load(records.ROOT / "configs" / "method" / f"{m.name}.yaml")
        assert [dict(d) for d in cfg.defaults] == [{"override /solver": m.solver}, {"override /integrator": m.integrator}]


# -- published numbers ---------------------------------------------------------------------------------------

def published_cell(name: str, method: str, integrator: str, dt_label: str) -> str:
    pub = tables.read_published(name)
    row = pub[(pub["method"] == method) & (pub["integrator"] == integrator)]
    assert len(row) == 1, (name, method, integrator)
    return row.iloc[0][dt_label]


def test_published_tables_parse_with_the_papers_layout():
    for name in ("table1", "table2", "table3"):
        pub = tables.read_published(name)
        assert list(pub.columns) == ["method", "integrator", "10 ms", "20 ms", "50 ms", "100 ms"]
        assert list(pub["integrator"]) == ["Euler", "Variational", "Euler", "RK4"]
        assert [m.split(" ")[0] for m in pub["method"]] == ["IDDP", "IDDP", "Croco", "Croco"]
        for _, row in pub.iterrows():
            for col in pub.columns[2:]:
                tables.parse_published(row[col])  # every cell parses (or is N/A)


def test_published_values_in_the_right_cells():
    assert published_cell("table1", "IDDP (ours)", "Euler", "10 ms") == "1.0"
    assert published_cell("table1", "Croco", "RK4", "100 ms") == "0.3"
    assert published_cell("table1", "Croco", "RK4", "10 ms") == "0.7"
    assert published_cell("table1", "Croco", "Euler", "100 ms") == "0.8"
    assert published_cell("table2", "IDDP", "Euler", "50 ms") == "1.200"
    assert published_cell("table2", "Croco", "Euler", "50 ms") == "6.017"
    assert published_cell("table2", "IDDP", "Variational", "100 ms") == "1.181"
    assert published_cell("table2", "Croco", "RK4", "20 ms") == "N/A"
    assert tables.parse_published(published_cell("table3", "Croco", "Euler", "100 ms")) == (4.0e42, 1.3e43)
    assert tables.parse_published(published_cell("table3", "IDDP", "Variational", "100 ms")) == (3.09, 1.88)
    assert tables.parse_published(published_cell("table3", "IDDP", "Euler", "10 ms")) == (5.81, 3.35)
    assert tables.parse_published(published_cell("table3", "Croco", "RK4", "50 ms")) is None


def test_a_method_yaml_with_a_table_row_is_a_table_row(tmp_path):
    """Adding a method is its YAML: the tables read their rows from configs/method/*.yaml."""
    from conftest import write_method_yaml

    write_method_yaml(tmp_path, "mine_rk4", "mine", "rk4", "Mine", "peer", 2)
    write_method_yaml(tmp_path, "other_euler", "other", "euler", "Other", "peer", 1)
    (tmp_path / "hidden.yaml").write_text("# @package _global_\ndefaults:\n  - override /solver: x\n")
    groups = tables.load_methods(tmp_path)
    assert list(groups) == ["peer"]
    assert [(m.name, m.label, m.solver, m.integrator) for m in groups["peer"]] == [
        ("other_euler", "Other", "other", "euler"), ("mine_rk4", "Mine", "mine", "rk4")]


def test_the_method_registry_is_read_again_when_a_yaml_changes(tmp_path):
    """`load_methods` keeps its parse per directory state: a new, edited or removed YAML is seen at once."""
    from conftest import write_method_yaml

    write_method_yaml(tmp_path, "a_euler", "a", "euler", "A", "peer", 1)
    assert [m.name for m in tables.load_methods(tmp_path)["peer"]] == ["a_euler"]
    write_method_yaml(tmp_path, "b_rk4", "b", "rk4", "B", "peer", 0)
    assert [m.name for m in tables.load_methods(tmp_path)["peer"]] == ["b_rk4", "a_euler"]
    write_method_yaml(tmp_path, "b_rk4", "b", "rk4", "B, renamed", "paper", 0)
    groups = tables.load_methods(tmp_path)
    assert [m.label for m in groups["paper"]] == ["B, renamed"] and [m.name for m in groups["peer"]] == ["a_euler"]
    groups["peer"] = ()  # a caller's copy: the cached parse is not changed
    (tmp_path / "b_rk4.yaml").unlink()
    assert list(tables.load_methods(tmp_path)) == ["peer"]


def test_the_tables_protocol_is_the_one_the_table1_experiment_sweeps(tmp_path):
    """`PROTOCOL` is read from configs/experiment/table1.yaml; an experiment that sets none reads `regularized`
    (the task YAML's defaults, the runs without overrides)."""
    assert tables.table_protocol() == tables.PROTOCOL == "paper"
    bare = tmp_path / "table1.yaml"
    bare.write_text("hydra:\n  sweeper:\n    params:\n      dt: 0.1\n")
    assert tables.table_protocol(bare) == "regularized"
    assert collect.protocol_of_name("ur5_waypoints-euler-iddp-dt0.1-seed0") == "regularized"
