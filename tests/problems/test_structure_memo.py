"""The per-process memo of one-stage derivative functions (`problems.ocp._ONE_STAGE`): OCPs of one
structure share them, other structures never do, and what is served is what the OCP would derive."""
from __future__ import annotations

import json

import numpy as np

from integrators.euler import SemiImplicitEuler
from integrators.variational import VariationalIntegrator
from problems import codegen
from problems import ocp as ocp_module
from problems import ur5_waypoints
from problems.spec import transcribe


def _ocp(seed, integrator, dt=0.1, **kw):
    return transcribe(ur5_waypoints.build(seed=seed, **kw), integrator, dt)


def test_seeds_and_time_steps_share_a_structure_integrators_do_not():
    a, b = _ocp(0, SemiImplicitEuler()), _ocp(5, SemiImplicitEuler(), dt=0.05)
    c = _ocp(0, VariationalIntegrator())
    d = _ocp(0, SemiImplicitEuler(), limits=("effort",), velocity_weight=0.0)  # one more constraint block
    assert a.structure_key == b.structure_key
    assert len({a.structure_key, c.structure_key, d.structure_key}) == 3
    assert a.batched_derivatives.one_stage(True)[0] is b.batched_derivatives.one_stage(True)[0]
    assert c.batched_derivatives.one_stage(True)[0] is not a.batched_derivatives.one_stage(True)[0]


def test_served_functions_are_what_the_ocp_derives():
    """An OCP served from the memo evaluates to its own freshly derived functions (random point)."""
    first = _ocp(1, VariationalIntegrator())
    first.batched_derivatives.one_stage(True)  # fills the memo
    other = _ocp(7, VariationalIntegrator(), dt=0.05)
    served, _ = other.batched_derivatives.one_stage(True)
    fresh, _ = other.batched_derivatives.symbolic(True)
    rng = np.random.default_rng(0)
    sp = other.space
    args = [rng.standard_normal(sp.nx), rng.standard_normal(other.nu), rng.standard_normal(sp.nx),
            other.stage_params[3], rng.standard_normal(other.nc)]
    for got, ref in zip(served(*args), fresh(*args)):
        assert np.array_equal(np.asarray(got), np.asarray(ref))  # same graph, same evaluator: bit-equal
    assert len([k for k in ocp_module._ONE_STAGE if k[3] == other.structure_key]) >= 1


def _flags(lib) -> str:
    return json.loads(codegen.sidecar_path(lib).read_text())["inputs"]["flags"]


def test_a_process_holding_the_large_flags_library_loads_the_fast_one_once_published(tmp_path, monkeypatch, capsys):
    """A structure whose stage derivatives are above `LARGE_FUNCTION` is served at `LARGE_FLAGS` first; once the
    background build has published the `BACKGROUND_FLAGS` library, the next OCP of that structure in the same process
    (a sweep worker's next run) gets it, with bit-equal outputs."""
    monkeypatch.setenv(codegen.BACKGROUND_ENV, "1")
    first = transcribe(ur5_waypoints.build(seed=2), SemiImplicitEuler(), 0.1, compile=True, cache_dir=str(tmp_path))
    stage_sym, _ = first.batched_derivatives.symbolic(True)
    monkeypatch.setattr(codegen, "LARGE_FUNCTION", stage_sym.n_instructions() - 1)  # the stage function is "large"
    slow, _ = first.batched_derivatives.one_stage(True)
    name = slow.name()
    assert _flags(first.libraries[name]) == codegen.LARGE_FLAGS and codegen.BACKGROUND_BUILDS
    codegen.wait_background_builds()
    second = transcribe(ur5_waypoints.build(seed=4), SemiImplicitEuler(), 0.05, compile=True, cache_dir=str(tmp_path))
    fast, _ = second.batched_derivatives.one_stage(True)
    assert fast is not slow and _flags(second.libraries[name]) == codegen.BACKGROUND_FLAGS
    assert f"loaded the {codegen.BACKGROUND_FLAGS} library" in capsys.readouterr().err
    rng = np.random.default_rng(1)
    sp = second.space
    for t in (0, 3):
        args = [rng.standard_normal(sp.nx), rng.standard_normal(second.nu), rng.standard_normal(sp.nx),
                second.stage_params[t], rng.standard_normal(second.nc)]
        for a, b in zip(slow(*args), fast(*args)):
            assert np.array_equal(np.asarray(a), np.asarray(b))
    third = transcribe(ur5_waypoints.build(seed=6), SemiImplicitEuler(), 0.1, compile=True, cache_dir=str(tmp_path))
    assert third.batched_derivatives.one_stage(True)[0] is fast  # nothing pending any more
