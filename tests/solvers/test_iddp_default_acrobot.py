"""The default IDDP (`configs/solver/iddp.yaml`) on the acrobot with Euler's forward-dynamics rows (#14: at most
100 iterations at T = 1 s, converged at T = 2 s).

These runs are not in the regression baseline: from the hanging start the first steps are cut to α ≈ 2⁻⁸, and
which swing-up the solve ends in depends on the BLAS kernels' round-off (OpenBLAS SkylakeX 69, 57, 69, 72
iterations; Prescott, Haswell and Zen 67, 61, 48, 72, with other local minima at two of the four). What does not
depend on it is what is asserted: the KKT residuals at the returned point meet the tolerances, within the bound."""
from __future__ import annotations

import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from problems import acrobot
from runners.bench import plugin


@pytest.mark.parametrize("T, dt, bound", [(1.0, 0.05, 100), (1.0, 0.1, 100), (2.0, 0.05, 500), (2.0, 0.1, 500)])
def test_the_default_swings_the_acrobot_up_with_euler(T, dt, bound):
    solver = plugin("solver", "iddp", {"compile": False})  # configs/solver/iddp.yaml on top of iddp_paper.yaml
    assert solver.opt.rho_update == "step_length"  # the default's rule (PROTOCOL.md, "A thirteenth round")
    spec = acrobot.build(T=T)
    res = solver.solve_problem(spec, SemiImplicitEuler(), dt)
    assert res.status == "converged" and res.iterations <= bound, (res.status, res.iterations)
    final = res.trace[-1]
    assert final["primal_residual"] <= solver.opt.tol_primal and final["dual_residual"] <= solver.opt.tol_dual
    np.testing.assert_allclose(res.xs[-1], np.zeros(4), atol=1e-7)  # upright (q = 0) and at rest: the hard terminal rows
