"""IDDP's dynamics-row scaling (`solver.dynamics_row_scaling=jacobian`, `solvers/iddp.py:dynamics_row_scale`):
the factors are the row norms of ``∂F/∂y``; Euler's rows all have norm 1, so its iterates are unchanged."""
import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from integrators.variational import VariationalIntegrator
from problems import ur5_waypoints
from problems.spec import initial_guess, transcribe
from solvers import iddp

FEASIBLE = dict(rollout="nonlinear", multiplier_update="primal", mu_dynamics_factor=1e4, compile=False,
                backend="numpy", max_iter=6)


def test_row_scale_is_the_ratio_of_row_norms():
    Cy = np.zeros((2, 3, 4))
    Cy[0, 0, 1], Cy[1, 0, 3] = 2.0, -8.0  # row 0: max |.| = 8 over the stages
    Cy[1, 1, 0] = 0.5                      # row 1: 0.5
    # row 2: all zero -> factor 1 (nothing to scale)
    np.testing.assert_array_equal(iddp.dynamics_row_scale(Cy), [1.0, 16.0, 1.0])


def _ur5(integrator, dt=0.1):
    spec = ur5_waypoints.build(seed=1, velocity_weight=0.0)
    ocp = transcribe(spec, integrator, dt)
    return ocp, *initial_guess(spec, ocp)


def test_euler_rows_need_no_scaling_and_iterates_are_unchanged():
    ocp, xs, us = _ur5(SemiImplicitEuler())
    a = iddp.solve(ocp, xs, us, FEASIBLE)
    b = iddp.solve(ocp, xs, us, {**FEASIBLE, "dynamics_row_scaling": "jacobian"})
    # bit for bit: the factors are exactly 1 (the last entry's merit is nan, not compared)
    assert [e["merit"] for e in a.trace[:-1]] == [e["merit"] for e in b.trace[:-1]]
    assert [e["primal_residual"] for e in a.trace] == [e["primal_residual"] for e in b.trace]
    np.testing.assert_array_equal(a.xs, b.xs)


def test_variational_rows_are_scaled_and_reported_in_task_units():
    """The DEL rows (momenta, ∂/∂q⁺ ≈ M/Δt) get factors > 1, the kinematic rows (∂/∂q⁺ = I) keep the largest
    norm's; the stopping test's ‖c‖∞ and the returned multipliers are those of the unscaled rows."""
    ocp, xs, us = _ur5(VariationalIntegrator(), dt=0.05)
    nd = ocp.n_dynamics
    d = iddp.ReferenceBackend(ocp, iddp.IDDPOptions(**FEASIBLE)).derivatives(xs, us, np.zeros((ocp.N, ocp.nc)),
                                                                             np.zeros(ocp.nT))
    s = iddp.dynamics_row_scale(d.Cy[:, :nd])
    assert s.min() == 1.0 and s.max() > 1.0
    res = iddp.solve(ocp, xs, us, {**FEASIBLE, "dynamics_row_scaling": "jacobian"})
    c = np.array([np.asarray(ocp.stage_constraint(res.xs[t], res.us[t], res.xs[t + 1], ocp.stage_params[t])).ravel()
                  for t in range(ocp.N)])
    assert res.trace[-1]["primal_residual"] >= np.abs(c[:, :nd]).max() * (1 - 1e-12)


def test_unknown_row_scaling_is_refused_naming_the_key():
    with pytest.raises(ValueError, match="solver.dynamics_row_scaling"):
        iddp.IDDPOptions(dynamics_row_scaling="diag").validate()
