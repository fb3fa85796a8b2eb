"""Dot products and least squares in a fixed order of floating-point operations.

NumPy's ``lstsq``, ``@`` and ``dot`` call OpenBLAS/LAPACK, whose kernels (chosen at run time for the CPU, or by
``OPENBLAS_CORETYPE``) sum in different orders: the same problem data then differ in their last bits from one
CPU to another, and so do a solve's iterates (measured: Solo's static contact forces under the Prescott and
Haswell kernels). Problem data that feed a transcription or an initial guess, and the harness's metrics, are
computed here instead: sums correctly rounded (`math.fsum`) or in the code's order, products elementwise (IEEE,
the same on every CPU).
"""
from __future__ import annotations

import math

import numpy as np

_EPS = float(np.finfo(float).eps)


def dot(a: np.ndarray, b: np.ndarray) -> float:
    """``⟨a, b⟩``: the correctly rounded sum of the rounded products (NumPy's ``a @ b`` is BLAS's ``ddot``)."""
    return math.fsum(np.multiply(np.asarray(a, float).ravel(), np.asarray(b, float).ravel()))


def matvec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A x`` by rows of `dot` (NumPy's ``A @ x`` is BLAS's ``dgemv``)."""
    return np.array([math.fsum(row) for row in np.multiply(np.asarray(A, float), np.asarray(x, float))])


def matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A B`` by entries of `dot` (NumPy's ``A @ B`` is BLAS's ``dgemm``); for small matrices."""
    A, B = np.asarray(A, float), np.asarray(B, float)
    return np.array([[math.fsum(A[i] * B[:, j]) for j in range(B.shape[1])] for i in range(A.shape[0])])


def norm(x: np.ndarray) -> float:
    """``‖x‖₂`` as ``√⟨x, x⟩`` (NumPy's ``norm`` of a vector is ``√(x @ x)``, BLAS's ``ddot``)."""
    return math.sqrt(dot(x, x))


def _householder(M: list[list[float]], k: int, rows: int) -> tuple[list[float], float]:
    """The reflector ``(v, vᵀv)`` mapping ``M[k:rows][k]`` onto ``−sign(M[k][k])·‖·‖ e_k`` (no cancellation
    in ``v_k``); ``v`` is indexed like the rows, zero above ``k``."""
    length = math.sqrt(sum(M[i][k] * M[i][k] for i in range(k, rows)))
    alpha = -math.copysign(length, M[k][k])
    v = [0.0] * k + [M[k][k] - alpha] + [M[i][k] for i in range(k + 1, rows)]
    return v, sum(v[i] * v[i] for i in range(k, rows))


def _apply(v: list[float], vv: float, k: int, rows: int, M: list[list[float]], cols: range) -> None:
    """``M ← (I − 2vvᵀ/vᵀv) M`` on the given columns."""
    for j in cols:
        s = 2.0 * sum(v[i] * M[i][j] for i in range(k, rows)) / vv
        for i in range(k, rows):
            M[i][j] -= s * v[i]


def min_norm_lstsq(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The minimum-norm minimizer of ``‖A x − b‖₂`` (what ``np.linalg.lstsq`` returns), in a fixed order.

    Householder QR with column pivoting, ``A P = Q [R₁₁ R₁₂; 0 0]``, stops at the numerical rank ``r``: the
    first step whose remaining columns all have a norm ≤ ``max(m, n)·ε·‖A‖_col`` (``‖A‖_col`` the largest
    column norm; LAPACK's ``gelsd`` with NumPy's default ``rcond`` drops singular values ≤ ``max(m, n)·ε·σ₁``).
    For ``r < n`` the trapezoid ``T = [R₁₁ R₁₂]`` is reduced by a second QR, ``Tᵀ = H [U; 0]`` (a complete
    orthogonal decomposition), and ``x = P H [U⁻ᵀ c; 0]`` with ``c`` the first ``r`` entries of ``Qᵀ b``.
    Backward stable; error of order cond·ε·‖x‖ on the rank-``r`` part. Python floats, O(m n²): for the small
    matrices of problem data (a contact Jacobian), not for a solver's inner loop.
    """
    A = np.asarray(A, float)
    m, n = A.shape
    y = [float(v) for v in np.asarray(b, float).reshape(-1)]
    if len(y) != m:
        raise ValueError(f"min_norm_lstsq: A is {m}x{n} but b has {len(y)} entries")
    R = [[float(v) for v in row] for row in A]
    perm = list(range(n))

    def col_norm(j: int, k: int) -> float:
        return math.sqrt(sum(R[i][j] * R[i][j] for i in range(k, m)))

    tol = max(m, n) * _EPS * max((col_norm(j, 0) for j in range(n)), default=0.0)
    r = 0
    for k in range(min(m, n)):
        norms = [col_norm(j, k) for j in range(k, n)]  # recomputed, not downdated: no drift, same order
        p = k + norms.index(max(norms))
        if not norms[p - k] > tol:
            break
        for row in R:
            row[k], row[p] = row[p], row[k]
        perm[k], perm[p] = perm[p], perm[k]
        v, vv = _householder(R, k, m)
        _apply(v, vv, k, m, R, range(k, n))
        s = 2.0 * sum(v[i] * y[i] for i in range(k, m)) / vv
        for i in range(k, m):
            y[i] -= s * v[i]
        r += 1
    z = [0.0] * n
    if r == n:  # full column rank: back substitution on R₁₁
        for k in range(n - 1, -1, -1):
            z[k] = (y[k] - sum(R[k][j] * z[j] for j in range(k + 1, n))) / R[k][k]
    else:  # Tᵀ = H [U; 0]; T z = c with min ‖z‖: w = [U⁻ᵀ c; 0], z = H w
        S = [[R[i][j] for i in range(r)] for j in range(n)]  # Tᵀ, n x r
        reflectors = []
        for k in range(r):
            v, vv = _householder(S, k, n)
            _apply(v, vv, k, n, S, range(k, r))
            reflectors.append((v, vv, k))
        w = [0.0] * n
        for k in range(r):  # Uᵀ w = c, Uᵀ lower triangular
            w[k] = (y[k] - sum(S[j][k] * w[j] for j in range(k))) / S[k][k]
        for v, vv, k in reversed(reflectors):  # z = H₁ H₂ ⋯ H_r w
            s = 2.0 * sum(v[i] * w[i] for i in range(k, n)) / vv
            for i in range(k, n):
                w[i] -= s * v[i]
        z = w
    x = np.empty(n)
    for j in range(n):
        x[perm[j]] = z[j]
    return x
