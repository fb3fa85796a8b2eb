"""`problems.fixed_order`: correctly rounded dot products, LAPACK's minimum-norm least-squares minimiser (to the
bound of the analysis), and problem data and metrics independent of the BLAS kernels."""
import json
import os
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from problems import fixed_order
from problems.fixed_order import min_norm_lstsq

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


def test_dot_products_are_the_rounded_exact_sum_of_the_rounded_products():
    """`dot`, `matvec`, `matmul`, `norm`: one rounding of the exact sum of the (IEEE-rounded) products, checked in
    rational arithmetic on vectors whose entries span 30 orders of magnitude (cancellation included)."""
    rng = np.random.default_rng(7)
    for n in (1, 3, 6, 12, 41):
        a, b = rng.standard_normal(n) * 10.0 ** rng.integers(-15, 15, n), rng.standard_normal(n)
        exact = sum(Fraction(float(x * y)) for x, y in zip(a, b))
        assert fixed_order.dot(a, b) == float(exact)
        A, B = rng.standard_normal((4, n)), rng.standard_normal((n, 3))
        mv, mm = fixed_order.matvec(A, b), fixed_order.matmul(A, B)
        for i in range(4):
            assert mv[i] == float(sum(Fraction(float(x * y)) for x, y in zip(A[i], b)))
            for j in range(3):
                assert mm[i, j] == float(sum(Fraction(float(x * y)) for x, y in zip(A[i], B[:, j])))
        assert fixed_order.norm(b) == np.sqrt(float(sum(Fraction(float(x * x)) for x in b)))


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
from runners.metrics import work_energy_defects
rng = np.random.default_rng(0)
ur5 = Robot("ur5")
xs, us = rng.standard_normal((201, 12)), rng.standard_normal((200, 6))  # 200 stages: some dot rounds otherwise
out["ur5 work-energy defects"] = work_energy_defects(ur5, xs, us).tobytes().hex()
print(json.dumps(out))
"""


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    return set(next((line.split(":", 1)[1].split() for line in text.splitlines() if line.startswith("flags")), []))


def test_problem_data_and_metrics_do_not_depend_on_the_blas_kernels():
    """The Solo static contact forces (x̄₀, the multiplier guess), the guess torques, the double pendulum's
    inertias (SX constants) and the work–energy defects of a UR5 trajectory (the energy and power residuals),
    under OpenBLAS's Prescott kernels and under every other kernel family this CPU runs: equal bit for bit
    (before: LAPACK's lstsq and NumPy's dot rounded by kernel)."""
    flags = _cpu_flags()
    kernels = ["Prescott"] + [k for k, need in (("Haswell", {"avx2", "fma"}), ("Zen", {"avx2", "fma"}), ("SkylakeX", {"avx512f", "avx512dq"}))
                              if need <= flags]
    if len(kernels) < 2:
        pytest.skip("this CPU runs only OpenBLAS's Prescott kernels")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    data = {k: json.loads(subprocess.run([sys.executable, "-c", _PROBLEM_DATA], env={**env, "OPENBLAS_CORETYPE": k},
                                         capture_output=True, text=True, check=True, cwd=ROOT).stdout) for k in kernels}
    for k in kernels[1:]:
        assert data[k] == data["Prescott"], k
