"""Every experiment and method config composes; methods are (solver, integrator) pairs whose runs
have the same record key however they are launched; the sweep grids are the tables' grids; the
progress line counts right."""
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from runners import progress, records

from runners.reporting import figures, tables

CONFIGS = records.ROOT / "configs"
#: the sweeps of `python -m runners.solve -m +experiment=X` (global-package configs); other files of the
#: folder (regress.yaml, bench.yaml) are read by their own runners
EXPERIMENTS = sorted(p.stem for p in (CONFIGS / "experiment").glob("*.yaml")
                     if p.read_text().startswith("# @package _global_"))
METHODS = sorted(p.stem for p in (CONFIGS / "method").glob("*.yaml"))


def _compose(overrides):
    with initialize_config_dir(str(CONFIGS), version_base="1.3"):
        return compose("config", overrides=list(overrides), return_hydra_config=True)


def _method_pair(method: str) -> tuple[str, str]:
    cfg = OmegaConf.load(CONFIGS / "method" / f"{method}.yaml")
    pairs = {k: v for entry in cfg.defaults for k, v in entry.items()}  # [{override /solver: x}, ...]
    return pairs["override /solver"], pairs["override /integrator"]


def _require_plugins(**choices):
    for group, name in choices.items():
        if not (CONFIGS / group / f"{name}.yaml").exists():
            pytest.skip(f"configs/{group}/{name}.yaml is not written yet")


def _params(experiment: str) -> dict:
    cfg = _compose([f"+experiment={experiment}"])
    return {k: str(v) for k, v in cfg.hydra.sweeper.params.items()}


def _values(spec: str) -> list[str]:
    from hydra.core.override_parser.overrides_parser import OverridesParser

    ov = OverridesParser.create().parse_override(f"x={spec}")
    return list(ov.sweep_string_iterator()) if ov.is_sweep_override() else [ov.get_value_element_as_str()]


def _run_identity(cfg) -> dict:
    """What the record key of runners/solve.py is computed from (minus N, a function of T and dt)."""
    hc = cfg.hydra
    choices = {g: str(hc.runtime.choices[g]) for g in ("problem", "integrator", "solver")}
    options = {g: OmegaConf.to_container(cfg[g], resolve=True) for g in ("problem", "integrator", "solver")}
    return {**choices, "dt": float(cfg.dt), "seed": int(cfg.seed), "options": options}


def test_experiment_list_is_complete():
    assert set(EXPERIMENTS) >= {"table1", "table2", "table3", "figure1", "figure2", "peers", "quick"}
    assert set(METHODS) >= {"iddp_euler", "iddp_variational", "croco_euler", "croco_rk4", "csqp_euler",
                            "ipopt_euler", "ipopt_variational", "fatrop_euler", "fatrop_variational"}


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiment_composes_with_every_launcher(experiment):
    cfg = _compose([f"+experiment={experiment}"])
    assert cfg.verbose is False, "sweeps keep per-iteration output quiet"
    assert cfg.hydra.runtime.choices["hydra/launcher"] == "local"
    assert cfg.hydra.launcher.n_jobs == -1 and "joblib" in cfg.hydra.launcher._target_
    assert set(cfg.hydra.sweeper.params) >= {"method", "dt", "seed"}
    slurm = _compose([f"+experiment={experiment}", "hydra/launcher=slurm"])
    assert "SlurmLauncher" in slurm.hydra.launcher._target_
    for key in ("partition", "timeout_min", "cpus_per_task", "mem_gb", "array_parallelism"):
        assert key in slurm.hydra.launcher, key
    assert slurm.hydra.sweeper.params == cfg.hydra.sweeper.params


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_job_of_the_sweep_composes(experiment):
    params = _params(experiment)
    problem = _compose([f"+experiment={experiment}"]).hydra.runtime.choices["problem"]
    for method in _values(params["method"]):
        solver, integrator = _method_pair(method)
        _require_plugins(problem=problem, solver=solver, integrator=integrator)
        for dt in _values(params["dt"])[:1]:
            cfg = _compose([f"+experiment={experiment}", f"method={method}", f"dt={dt}", "seed=0"])
            ch = cfg.hydra.runtime.choices
            assert (ch["problem"], ch["solver"], ch["integrator"]) == (problem, solver, integrator)
            assert cfg.solver._target_ and cfg.integrator._target_ and cfg.problem._target_


@pytest.mark.parametrize("method", METHODS)
def test_method_is_its_solver_integrator_pair(method):
    solver, integrator = _method_pair(method)
    _require_plugins(solver=solver, integrator=integrator)
    via_method = _compose([f"method={method}", "dt=0.05", "seed=3"])
    direct = _compose([f"solver={solver}", f"integrator={integrator}", "dt=0.05", "seed=3"])
    assert _run_identity(via_method) == _run_identity(direct)


def test_run_identity_does_not_depend_on_the_launcher():
    _require_plugins(solver="crocoddyl_fddp", integrator="rk4")
    base = ["+experiment=table1", "method=croco_rk4", "dt=0.05", "seed=3"]
    ids = [_run_identity(_compose(base + extra)) for extra in
           ([], ["hydra/launcher=slurm"], ["hydra/launcher=basic"], ["hydra.launcher.n_jobs=1"])]
    ids.append(_run_identity(_compose(["solver=crocoddyl_fddp", "integrator=rk4", "dt=0.05", "seed=3"])))
    assert all(i == ids[0] for i in ids)


def test_grids_are_the_tables_grids():
    t1 = _params("table1")
    assert _values(t1["method"]) == [m.name for m in tables.PAPER_METHODS]
    assert [float(d) for d in _values(t1["dt"])] == list(tables.DTS)
    assert [int(s) for s in _values(t1["seed"])] == list(tables.SEEDS)
    assert _params("table3") == t1
    t2 = _params("table2")
    assert _values(t2["seed"]) == [str(tables.TABLE2_SEED)] and t2["method"] == t1["method"]
    peers = _params("peers")
    assert _values(peers["method"]) == [m.name for m in tables.PEER_METHODS]
    assert (peers["dt"], peers["seed"]) == (t1["dt"], t1["seed"])
    for spec in figures.TRACE_FIGURES:
        p = _params(spec.name)
        assert _method_pair(_values(p["method"])[0]) == (spec.solver, spec.integrator)
        assert (float(p["dt"]), int(p["seed"])) == (spec.dt, spec.seed)
        assert _compose([f"+experiment={spec.name}"]).hydra.runtime.choices["problem"] == spec.problem
    quick = _params("quick")
    assert set(_values(quick["dt"])) <= {str(d) for d in tables.DTS}


def test_user_overrides_replace_the_experiment_grid():
    t1 = _params("table1")
    assert progress.sweep_size(t1, []) == 240  # 6 methods x 4 dt x 10 seeds (one protocol)
    assert progress.sweep_size(t1, ["seed=range(20)", "dt=0.01,0.03"]) == 6 * 20 * 2
    assert progress.sweep_size(t1, ["+experiment=table1", "solver.max_iter=3"]) == 240
    assert progress.sweep_size(_params("quick"), []) == 24
    assert progress.sweep_size(_params("peers"), []) == 10 * 4 * 10  # 10 peer methods x 4 dt x 10 seeds
    assert progress.sweep_size(_params("claims"), ["seed=range(0,5)"]) == 3 * 6 * 4 * 5  # protocols x methods x dt
    assert progress.sweep_size({}, ["seed=0,1", "dt=0.1"]) == 2


def test_progress_line():
    entries = [{"success": True, "status": "converged", "cached": True},
               {"success": False, "status": "max_iter", "cached": False},
               {"success": False, "status": None, "cached": False},
               {"success": False, "status": "error", "cached": False}]
    counts = progress.tally(entries)
    assert counts == {"done": 4, "ok": 1, "failed": 3, "error": 2, "cached": 1, "rejected": 0}
    line = progress.progress_line(counts, 10, 40.0, "run-x: solved")
    assert line == ("[sweep 4/10 40%] ok 1 | failed 3 (error 2) | cached 1 | elapsed 40s | ETA 1m00s "
                    "| run-x: solved")
    counts = progress.tally(entries + [{"success": False, "status": "rejected", "cached": False}])
    assert counts == {"done": 5, "ok": 1, "failed": 3, "error": 2, "cached": 1, "rejected": 1}
    assert "failed 3 (error 2) | rejected 1 | cached 1" in progress.progress_line(counts, 10, 50.0)
    assert progress.progress_line(counts, None, 5.0).startswith("[sweep 5/?] ")
    assert [progress.format_duration(s) for s in (None, 5, 65, 3725)] == ["?", "5s", "1m05s", "1h02m"]


def test_progress_state_files(tmp_path: Path):
    d = tmp_path / progress.PROGRESS_DIR
    progress.write_json_atomic(d / progress.META, {"total": 3, "start": 0.0})
    progress.write_json_atomic(d / "job-000001.json", {"success": True, "status": "converged", "cached": False})
    (d / "job-000002.json").write_text("{half")  # a file being written by another process: skipped
    meta, entries = progress.read_state(d)
    assert meta["total"] == 3 and len(entries) == 1
    # read again (from this process's cache of parsed files): the finished file now counts, a rewritten
    # one is read anew, and changing a returned entry changes nothing for the next reader
    progress.write_json_atomic(d / "job-000002.json", {"success": False, "status": "max_iter", "cached": False})
    entries[0]["success"] = False
    progress.write_json_atomic(d / "job-000001.json", {"success": True, "status": "converged", "cached": True})
    meta, entries = progress.read_state(d)
    assert [(e["status"], e["success"], e["cached"]) for e in entries] == [
        ("converged", True, True), ("max_iter", False, False)]
    assert progress.tally(progress.read_state(d)[1])["cached"] == 1
