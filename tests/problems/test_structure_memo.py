"""The per-process memo of one-stage derivative functions (`problems.ocp._ONE_STAGE`): OCPs of one
structure share them, other structures never do, and what is served is what the OCP would derive."""
from __future__ import annotations

import numpy as np

from integrators.euler import SemiImplicitEuler
from integrators.variational import VariationalIntegrator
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
