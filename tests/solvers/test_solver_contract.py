"""The plug-in contract (solvers/base.py): options as a dataclass whose defaults are the YAML's, the
harness times `run()` only, and solvers see the OCP, never an integrator."""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
from hydra.utils import get_class
from omegaconf import OmegaConf

import solvers.base as base
from runners.bench import group_config
from integrators.euler import SemiImplicitEuler
from problems import acrobot
from solvers.result import Result

ROOT = Path(__file__).resolve().parents[2]
SOLVER_YAMLS = sorted((ROOT / "configs" / "solver").glob("*.yaml"))


def _composed(path: Path) -> dict:
    """A solver YAML with its ``defaults`` merged under it, as the bench and Hydra compose it."""
    return OmegaConf.to_container(group_config("solver", path.stem))


@pytest.mark.parametrize("path", SOLVER_YAMLS, ids=lambda p: p.stem)
def test_yaml_keys_are_options_and_base_yaml_defaults_are_the_dataclass_defaults(path):
    cfg = _composed(path)
    cls = get_class(cfg.pop("_target_"))
    fields = {f.name: f for f in dataclasses.fields(cls.Options)}
    assert set(cfg) <= set(fields), f"{path.name}: keys without an option: {sorted(set(cfg) - set(fields))}"
    solver = cls(**cfg)  # validated on construction
    assert dataclasses.asdict(solver.opt) == {**dataclasses.asdict(cls.Options()), **cfg}
    if "defaults" not in OmegaConf.load(path):  # a base YAML: its values are the dataclass defaults
        defaults = cls.Options()
        for key, value in cfg.items():
            assert getattr(defaults, key) == value, f"{path.name}: {key} = {value!r}, dataclass default {getattr(defaults, key)!r}"


@pytest.mark.parametrize("path", SOLVER_YAMLS, ids=lambda p: p.stem)
def test_a_bad_option_fails_on_construction_naming_it(path):
    cls = get_class(_composed(path)["_target_"])
    with pytest.raises(ValueError, match="not_an_option"):
        cls(not_an_option=1)


def test_solvers_do_not_import_or_inspect_integrators():
    for f in sorted((ROOT / "solvers").glob("*.py")):
        text = f.read_text()
        assert "integrators" not in text, f"{f.name} names the integrators package"
        assert not re.search(r"^\s*(from|import)\s+integrators", text, re.M), f"{f.name} imports integrators"
        assert not re.search(r"integrator\.(explicit|step|residual|initial_state|state_space)\b", text), \
            f"{f.name} inspects the integrator object"


def test_the_harness_times_run_only(monkeypatch):
    """A fake clock that only the plug-in's phases advance: the recorded solve time is run()'s alone."""
    now = [0.0]
    monkeypatch.setattr(base.time, "perf_counter", lambda: now[0])

    class Plugin(base.Solver):
        name = "clocked"
        transcription = "native"

        def prepare(self, problem, callback=None):
            now[0] += 100.0  # model building, code generation: untimed
            self.guess = (problem.xs0, problem.us0)

        def run(self):
            now[0] += 2.5

        def result(self):
            now[0] += 50.0  # post-processing: untimed
            return Result("converged", *self.guess, iterations=1)

    spec = acrobot.build()
    res = Plugin().solve_problem(spec, SemiImplicitEuler(), 0.1)
    assert res.timings["solve"] == 2.5
    assert res.xs.shape == (round(spec.T / 0.1) + 1, spec.x0.size)
    np.testing.assert_array_equal(res.xs[0], spec.x0)  # the shared guess: x0 held


def test_plugins_keep_no_stopwatch():
    """Only the harness's sequence (solvers/base.py:Solver.solve_problem) reads a clock; IDDP's phase
    breakdown comes from a clock the caller passes in (runners/bench.py:PhaseClock)."""
    for f in sorted((ROOT / "solvers").glob("*.py")):
        if f.name == "base.py":
            continue
        text = f.read_text()
        assert not re.search(r"perf_counter|time\.time\(|^import time|^from time import", text, re.M), f.name


def test_the_phase_clock_is_the_callers():
    from integrators.euler import SemiImplicitEuler as Euler
    from runners.bench import PhaseClock
    from solvers.iddp import IDDP

    spec = acrobot.build()
    solver = IDDP(compile=False, max_iter=3)
    assert solver.solve_problem(spec, Euler(), 0.1).timings.keys() == {"solve"}
    solver.phase_clock = PhaseClock()
    res = solver.solve_problem(spec, Euler(), 0.1)
    assert {"derivatives", "backward_pass", "line_search"} <= set(res.timings) <= set(solver.phase_clock.totals) | {"solve"}
    assert sum(v for k, v in res.timings.items() if k != "solve") <= res.timings["solve"]


def test_only_a_processs_first_prepare_of_a_solver_takes_the_compile_lock(monkeypatch, tmp_path):
    """`solvers.base.first_prepare`: the first prepare of each solver holds its lock (other workers' first prepares
    wait for its numba compile), later ones do not wait."""
    from problems import codegen
    from solvers import base

    taken = []
    exclusive = codegen.exclusive

    def recording(lock):
        taken.append(lock.name)
        return exclusive(tmp_path / lock.name)

    monkeypatch.setattr(codegen, "exclusive", recording)
    monkeypatch.setattr(base, "_PREPARED", set())
    for name in ("ddp", "ddp", "iddp", "ddp"):
        with base.first_prepare(name):
            pass
    where = base._numba_cache_id()
    assert taken == [f"first-prepare-ddp-{where}.lock", f"first-prepare-iddp-{where}.lock"]
    with pytest.raises(RuntimeError):  # a failed first prepare is not counted: the next one takes the lock again
        with base.first_prepare("csqp"):
            raise RuntimeError("prepare failed")
    with base.first_prepare("csqp"):
        pass
    assert taken[2:] == [f"first-prepare-csqp-{where}.lock"] * 2
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))  # another numba cache: another lock
    assert base._numba_cache_id() != where
