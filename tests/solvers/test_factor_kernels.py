"""The backward pass's dense factorization kernels (`iddp_kernels.cholesky_inplace`, `cho_solve_rows`) against
plain one-entry-at-a-time references written here in Python floats (IEEE doubles, no fused multiply-add).

The kernels compute four rows (Cholesky) or four source rows (the triangular solves) per pass for speed, but every
entry still receives the same operations in the same order as the one-at-a-time loops, so the two must agree bit
for bit, signs of zeros included; the solve must also meet the backward-stability bound of a Cholesky solve."""
import numpy as np
import pytest

from solvers import iddp_kernels as kernels


def _reference_cholesky(A: np.ndarray) -> np.ndarray | None:
    """Left-looking Cholesky, entry by entry: L[i, j] = (A[i, j] − Σ_{p<j} L[i, p] L[j, p]) / L[j, j], p ascending."""
    n = A.shape[0]
    L = [[0.0] * n for _ in range(n)]
    for j in range(n):
        s = float(A[j, j])
        for p in range(j):
            s -= L[j][p] * L[j][p]
        if not s > 0.0:
            return None
        d = float(np.sqrt(s))
        L[j][j] = d
        for i in range(j + 1, n):
            s = float(A[i, j])
            for p in range(j):
                s -= L[i][p] * L[j][p]
            L[i][j] = s / d
    return np.array(L)


def _reference_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(L Lᵀ) X = B by row operations, one source row at a time in ascending (forward) or descending (back) order,
    zero entries of L skipped, the division as a product with 1 / L[i, i]."""
    n, m = B.shape
    X = [[float(v) for v in row] for row in B]

    def step(i, ps, coef):
        for p in ps:
            f = float(coef(p))
            if f != 0.0:
                for c in range(m):
                    X[i][c] -= f * X[p][c]
        d = 1.0 / float(L[i, i])
        X[i] = [v * d for v in X[i]]

    for i in range(n):
        step(i, range(i), lambda p: L[i, p])
    for i in range(n - 1, -1, -1):
        step(i, range(i + 1, n), lambda p: L[p, i])
    return np.array(X)


def _spd(rng, n: int) -> np.ndarray:
    """A positive definite matrix with structural zeros (a block of zero couplings), as the condensed stage
    matrices have, and one zero right-hand-side-like column pattern."""
    G = rng.normal(size=(n, n)) * (rng.random((n, n)) < 0.5)
    A = G @ G.T / n + np.eye(n)
    k = n // 3
    A[2 * k:, :k] = A[:k, 2 * k:] = 0.0
    return A + n * 1e-3 * np.eye(n)


def _same(a, b):
    return np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("n", [3, 18, 31, 32, 48, 61])
def test_cholesky_is_the_entrywise_factor_bit_for_bit(n):
    rng = np.random.default_rng(n)
    A = _spd(rng, n)
    M = A.copy()
    assert kernels.cholesky_inplace(M, n)
    assert _same(np.tril(M), _reference_cholesky(A))


def test_cholesky_reports_an_indefinite_matrix():
    A = _spd(np.random.default_rng(0), 40)
    A[37, 37] = -1.0
    assert _reference_cholesky(A) is None
    assert not kernels.cholesky_inplace(A.copy(), 40)


@pytest.mark.parametrize("n, m", [(18, 13), (31, 1), (32, 1), (48, 41), (61, 49)])
def test_cholesky_solve_is_the_rowwise_solve_bit_for_bit(n, m):
    rng = np.random.default_rng(100 + n)
    A = _spd(rng, n)
    L = A.copy()
    assert kernels.cholesky_inplace(L, n)
    L = np.tril(L)
    B = rng.normal(size=(n, m))
    B[n // 2] = 0.0  # a zero row: the signs of the zeros it produces must match too
    X = B.copy()
    kernels.cho_solve_rows(L, X, n, m, np.empty(n, np.int64), np.empty(n))
    assert _same(X, _reference_solve(L, B))
    Y = B.copy()
    kernels.cho_solve_inplace(L, Y, n, m)
    assert _same(Y, X)
    # backward stability of a Cholesky solve: |A X − B| ≤ c n ε |A| |X| (c = 8 is generous for these sizes)
    eps = np.finfo(float).eps
    assert np.abs(A @ X - B).max() <= 8 * n * eps * np.abs(A).sum(1).max() * np.abs(X).max()
