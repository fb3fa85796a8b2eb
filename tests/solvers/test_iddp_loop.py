"""IDDP's compiled loops (`solvers/iddp_loop.py`, and `solvers/iddp_filter_loop.py` for the default's filter
SQP) against its Python loop (`solvers/iddp.py:solve`).

Both call the same compiled C functions on the same inputs and the same numba kernels on the same
arrays, in the same order, and take their branches on the same comparisons: the iterates, multipliers,
gains and every trace entry must be equal, not close. The one exception is the trace's ``cost``, a
read-out summed in another order than NumPy's: within the bound of two summation orders,
2·(N + 1)·u·Σ|terms|."""
import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from integrators.variational import VariationalIntegrator
from problems import acrobot, ur5_waypoints
from problems.spec import initial_guess, transcribe
from runners.bench import group_config
from solvers import iddp, iddp_loop
from solvers.filter_line_search import FilterLineSearch


def _both(ocp, xs, us, **options):
    opt = iddp.IDDPOptions.from_dict(options)
    assert iddp_loop.unsupported(ocp, opt) is None
    seen = []
    compiled = iddp.solve(ocp, xs, us, opt, callback=seen.append)
    python = iddp.solve(ocp, xs, us, iddp.replace(opt, loop="python"))
    return python, compiled, seen


def _assert_same(python, compiled, ocp):
    assert (compiled.status, compiled.iterations, compiled.message) == (python.status, python.iterations, python.message)
    for key in ("xs", "us", "lams", "lamT", "K"):
        np.testing.assert_array_equal(getattr(compiled, key), getattr(python, key), err_msg=key)
    assert len(compiled.trace) == len(python.trace)
    u = np.finfo(float).eps / 2
    for a, b in zip(compiled.trace, python.trace):
        assert list(a) == list(b)
        assert {k: v for k, v in a.items() if k != "cost"} == pytest.approx(
            {k: v for k, v in b.items() if k != "cost"}, rel=0, abs=0, nan_ok=True)
        # the same N + 1 terms, each sum within γ_{N+1}·Σ|terms| of the exact one; the terms are squares (≥ 0),
        # so Σ|terms| is the cost itself
        assert abs(a["cost"] - b["cost"]) <= 2.01 * (ocp.N + 1) * u * abs(b["cost"])


@pytest.fixture(scope="module")
def acrobot_compiled(tmp_path_factory):
    cache = str(tmp_path_factory.mktemp("casadi"))
    spec = acrobot.build()
    return {name: transcribe(spec, integ, dt, compile=True, cache_dir=cache) for name, integ, dt in
            (("euler", SemiImplicitEuler(), 0.05), ("variational", VariationalIntegrator(), 0.1))}, spec


@pytest.mark.parametrize("integrator", ["euler", "variational"])
@pytest.mark.parametrize("options", [{}, {"merit": "pdal"}, {"rho_update": "unit_ratio"}, {"exact_hessian": False},
                                     {"rho_update": "step_length", "proximal_center": "every_step", "mu_init": 1e4},
                                     {"threads": 3}],
                         ids=["paper", "pdal", "unit_ratio", "gauss_newton", "step_length_every_step", "three_threads"])
def test_compiled_loop_gives_the_python_loops_solve(acrobot_compiled, integrator, options):
    """The acrobot swing-up from hanging (Euler 50 ms: 332 iterations; variational 100 ms: 53, μ from 10 to 1e8):
    BCL updates, backtracking and ρ changes on the way. With ``threads: 3`` the compiled loop evaluates the
    stage derivatives in three blocks on numba's threads (more blocks than this machine may have cores)."""
    ocps, spec = acrobot_compiled
    ocp = ocps[integrator]
    python, compiled, seen = _both(ocp, *initial_guess(spec, ocp), max_iter=400, **options)
    assert python.iterations >= 40
    assert len({(e["mu"], e["eta"], e["rho"]) for e in python.trace}) > 1  # the bookkeeping moved: it is compared too
    _assert_same(python, compiled, ocp)
    assert seen == compiled.trace[:-1]  # the callback got every iteration's entry, in order


def test_compiled_loop_on_the_paper_task():
    """The UR5 with the paper's effort-only cost (velocity_weight 0), Euler, 50 ms (150 iterations)."""
    spec = ur5_waypoints.build(seed=0, velocity_weight=0.0)
    ocp = transcribe(spec, SemiImplicitEuler(), 0.05, compile=True)
    python, compiled, _ = _both(ocp, *initial_guess(spec, ocp), max_iter=200)
    assert python.status == "converged"
    _assert_same(python, compiled, ocp)


def test_threads_must_be_a_positive_integer():
    for bad in (0, -1, 1.5):
        with pytest.raises(ValueError, match="solver.threads"):
            iddp.IDDPOptions.from_dict({"threads": bad}).validate()


def test_exit_codes_match_the_python_loop(acrobot_compiled):
    ocps, spec = acrobot_compiled
    ocp = ocps["euler"]
    guess = initial_guess(spec, ocp)
    capped = _both(ocp, *guess, max_iter=3)
    assert capped[1].status == "max_iter"
    _assert_same(capped[0], capped[1], ocp)
    # only full steps, a low ρ cap: the line search fails until ρ passes rho_max
    diverged = _both(ocp, *guess, alpha_min=1.0, rho_max=1e-4)
    assert diverged[1].status == "diverged" and "rho_max" in diverged[1].message
    _assert_same(diverged[0], diverged[1], ocp)


def test_options_outside_the_compiled_loop_run_the_python_loop(acrobot_compiled):
    ocps, spec = acrobot_compiled
    ocp = ocps["euler"]
    base = iddp.IDDPOptions()
    assert iddp_loop.unsupported(ocp, base) is None
    for change in ({"rollout": "nonlinear"}, {"verbose": True}, {"backend": "numpy"}, {"mu_dynamics_factor": 100.0},
                   {"hessian_multipliers": "estimate"}, {"multiplier_update": "primal"},
                   {"dynamics_row_scaling": "jacobian"}, {"loop": "python"}):
        assert iddp_loop.unsupported(ocp, iddp.replace(base, **change)) is not None, change
    assert iddp_loop.unsupported(ocp, base, clock=object()) is not None
    vm = transcribe(spec, SemiImplicitEuler(), 0.05)  # compile=False: no C functions to call
    assert "compile" in iddp_loop.unsupported(vm, base)
    with pytest.raises(ValueError, match="solver.loop"):
        iddp.IDDPOptions(loop="numba").validate()


def _default_options(**changes) -> dict:
    """`configs/solver/iddp.yaml` (the default, the filter SQP) as `IDDPOptions` keys, with ``changes``."""
    cfg = dict(group_config("solver", "iddp"))
    return {**{k: v for k, v in cfg.items() if k in iddp.IDDPOptions.__dataclass_fields__}, **changes}


class _FilterEvents:
    """Counts what the Python loop's filter did (so a test knows which branches its comparison covered)."""

    def __init__(self, monkeypatch):
        self.soc_accepted, self.filters = 0, []
        soc, init = FilterLineSearch._second_order_correction, FilterLineSearch.__init__
        events = self

        def counted_soc(filt, *args, **kw):
            ok = soc(filt, *args, **kw)
            events.soc_accepted += bool(ok)
            return ok

        def kept_init(filt, *args, **kw):
            init(filt, *args, **kw)
            events.filters.append(filt)

        monkeypatch.setattr(FilterLineSearch, "_second_order_correction", counted_soc)
        monkeypatch.setattr(FilterLineSearch, "__init__", kept_init)


@pytest.mark.parametrize("integrator", ["euler", "variational"])
@pytest.mark.parametrize("changes", [{}, {"filter_theta_norm": "l1", "filter_restoration": False,
                                      "filter_restoration_multiplier_max": 0.0},
                                     {"proximal_center": "bcl", "mu_init": 10.0, "rho_update": "unit_ratio"},
                                     {"filter_restoration_hessian": "gauss_newton", "rho_update": "always"},
                                     {"threads": 2}],
                         ids=["default", "l1_fallback", "bcl_unit_ratio", "gauss_newton_restoration", "two_threads"])
def test_filter_loop_gives_the_python_loops_solve(acrobot_compiled, integrator, changes, monkeypatch):
    """The default (filter line search, second-order corrections, every-step proximal centre, Crocoddyl's ρ rule)
    and variants of it, on the acrobot swing-up from hanging: the compiled filter loop's iterates are the
    Python loop's, bit for bit, also with the stage derivatives on two threads."""
    ocps, spec = acrobot_compiled
    ocp = ocps[integrator]
    events = _FilterEvents(monkeypatch)
    python, compiled, seen = _both(ocp, *initial_guess(spec, ocp), **_default_options(max_iter=400, **changes))
    # how a variant ends is not the point (the l1 variant without restoration stops at rho_max), that both loops
    # end alike is
    assert python.iterations >= 15
    _assert_same(python, compiled, ocp)
    assert seen == compiled.trace[:-1]
    if integrator == "euler" and not changes:  # the run whose comparison covers the corrections
        assert events.soc_accepted > 0


def test_filter_loop_through_restoration(monkeypatch):
    """A UR5 `workspace` instance (q0 = 0, waypoints anywhere: the kinematic singularities of
    PROTOCOL.md's tenth round) on which the default enters the feasibility restoration phase, leaves it
    and converges; the filter reset heuristic fires on the way. Same iterates in both loops."""
    spec = ur5_waypoints.build(seed=157, velocity_weight=0.0, q0=[0.0] * 6, waypoint_spread=3.14159,
                               terminal_rest="ee_velocity")
    ocp = transcribe(spec, VariationalIntegrator(), 0.01, compile=True)
    events = _FilterEvents(monkeypatch)
    python, compiled, _ = _both(ocp, *initial_guess(spec, ocp), **_default_options())
    assert python.status == "converged"
    assert sum(bool(e.get("restoration")) for e in python.trace) > 0
    assert sum(f.resets for f in events.filters) > 0, [f.resets for f in events.filters]
    _assert_same(python, compiled, ocp)


def test_failed_restoration_is_reported_alike():
    """A UR5 `workspace` instance on which the default's restoration phase ends in failure (ζ reaches its maximum
    short of feasibility): both loops stop with the same diverged status and message at the same iteration, with the
    same iterates. Seed 160 (of seeds 100–299, 160 and 204 end so with the stage-factor backward pass of
    2026-12-22; seed 145, PROTOCOL.md's thirteenth round, did with the gain-matrix pass and converges now: such an
    end depends on the rounding of the whole path)."""
    spec = ur5_waypoints.build(seed=160, velocity_weight=0.0, q0=[0.0] * 6, waypoint_spread=3.14159,
                               terminal_rest="ee_velocity")
    ocp = transcribe(spec, VariationalIntegrator(), 0.01, compile=True)
    python, compiled, _ = _both(ocp, *initial_guess(spec, ocp), **_default_options())
    assert python.status == "diverged" and "restoration failed" in python.message
    _assert_same(python, compiled, ocp)
