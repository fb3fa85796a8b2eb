"""`problems.least_squares.min_norm_lstsq` and the problem data it and the other fixed-order computations feed:
the same minimiser as LAPACK (to the bound of the analysis), and problem data independent of the BLAS kernels."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from problems.least_squares import min_norm_lstsq

EPS = np.finfo(float).eps
ROOT = Path(__file__).resolve().parents[2]


def _matrix(rng, m, n, r, scale):
    """A random m x n matrix of rank r, singular values spread over two decades."""
    U, _ = np.linalg.qr(rng.standard_normal((m, r)))
    V, _ = np.linalg.qr(rng.standard_normal((n, r)))
    return scale * (U * np.logspace(0, -2, r)) @ V.T


@pytest.mark.parametrize("m,n,r", [(14, 12, 12), (18, 12, 12), (14, 12, 9), (6, 10, 4), (5, 5, 5), (30, 8, 3)])
def test_min_norm_lstsq_is_lapacks_minimiser(m, n, r):
    """Full rank, rank-deficient, wide: the minimum-norm least-squares solution (normal equations met, x in the
    row space) and NumPy's, within the perturbation bound cond²·ε (a nonzero residual) times a small factor."""
    rng = np.random.default_rng(m * 100 + n * 10 + r)
    for scale in (1e-3, 1.0, 1e3):
        A = _matrix(rng, m, n, r, scale)
        b = rng.standard_normal(m)
        x = min_norm_lstsq(A, b)
        ref = np.linalg.lstsq(A, b, rcond=None)[0]
        cond = 1e2  # σ₁/σ_r of `_matrix`
        assert np.linalg.norm(x - ref) <= 10 * max(m, n) * cond ** 2 * EPS * np.linalg.norm(ref)
        # first-order conditions Aᵀ(Ax − b) = 0, and no component in A's null space (the minimum norm)
        assert np.linalg.norm(A.T @ (A @ x - b)) <= 10 * max(m, n) * cond * EPS * np.linalg.norm(A) ** 2 * (
            np.linalg.norm(x) + np.linalg.norm(b) / np.linalg.norm(A))
        null = np.linalg.svd(A)[2][r:]
        assert np.linalg.norm(null @ x) <= 10 * max(m, n) * cond * EPS * np.linalg.norm(x)


def test_min_norm_lstsq_of_zero_is_zero():
    assert np.array_equal(min_norm_lstsq(np.zeros((4, 3)), np.ones(4)), np.zeros(3))


_PROBLEM_DATA = r"""
import hashlib, json, sys
import numpy as np
from integrators.variational import ConstrainedVariationalIntegrator
from problems import solo8_bowing
from problems.robot import Robot
from problems.symbolic_dynamics import _RigidInertia
out = {}
spec = solo8_bowing.build()
out["solo8 x0 (static contact forces)"] = ConstrainedVariationalIntegrator().initial_state(spec.robot, spec).tobytes().hex()
out["solo8 gravity compensation"] = spec.robot.gravity_compensation(np.asarray(spec.q0, float)).tobytes().hex()
pendulum = Robot("double_pendulum")
out["double pendulum inertias"] = [str(_RigidInertia.from_pinocchio(I).Io) for I in pendulum.model.inertias]
print(json.dumps(out))
"""


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    return set(next((line.split(":", 1)[1].split() for line in text.splitlines() if line.startswith("flags")), []))


def test_problem_data_do_not_depend_on_the_blas_kernels():
    """The Solo static contact forces (x̄₀, the multiplier guess), the guess torques and the double pendulum's
    inertias (SX constants) computed under OpenBLAS's Prescott kernels and under every other kernel family this
    CPU runs: equal bit for bit (before: LAPACK's lstsq and NumPy's dot rounded by kernel)."""
    flags = _cpu_flags()
    kernels = ["Prescott"] + [k for k, need in (("Haswell", {"avx2", "fma"}), ("SkylakeX", {"avx512f", "avx512dq"}))
                              if need <= flags]
    if len(kernels) < 2:
        pytest.skip("this CPU runs only OpenBLAS's Prescott kernels")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    data = {k: json.loads(subprocess.run([sys.executable, "-c", _PROBLEM_DATA], env={**env, "OPENBLAS_CORETYPE": k},
                                         capture_output=True, text=True, check=True, cwd=ROOT).stdout) for k in kernels}
    for k in kernels[1:]:
        assert data[k] == data["Prescott"], k
