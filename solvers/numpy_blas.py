"""NumPy's own BLAS and LAPACK, called from numba by address.

A compiled loop that replaces NumPy code has to round as that code does, or it is a different solver.
``A @ x``, ``x @ x`` and ``np.linalg.lstsq`` go to the OpenBLAS that NumPy's wheel ships
(``numpy.libs/libscipy_openblas64_*.so``, 64-bit integers). Its kernels are chosen by the CPU, so a loop
in plain numba code would round differently from the NumPy code on some machine. The functions here call
that same library, with the arguments NumPy passes:
* ``A @ x`` (C-contiguous ``A``, m × n) is ``cblas_dgemv(ColMajor, Trans, n, m, 1, A, n, x, 1, 0, y, 1)``;
* ``x @ y`` is ``cblas_ddot``;
* ``lstsq(J, b, rcond=None)`` is LAPACK ``dgelsd`` with ``rcond = ε·max(m, n)`` on column-major copies.

`tests/solvers/test_numpy_blas.py` checks each against NumPy, bit for bit, on random data.
`available` is None when the library and its symbols are there; otherwise it says why not, and callers fall
back to the NumPy code.
"""
from __future__ import annotations

import ctypes
from functools import lru_cache
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

SYMBOLS = {"dgemv": "scipy_cblas_dgemv64_", "ddot": "scipy_cblas_ddot64_", "dgelsd": "scipy_dgelsd_64_"}
COL_MAJOR, TRANS = 102, 112  # CBLAS enums


@lru_cache(maxsize=None)
def _library() -> tuple[ctypes.CDLL | None, str | None]:
    libs = sorted((Path(np.__file__).resolve().parent.parent / "numpy.libs").glob("libscipy_openblas64_*.so"))
    if not libs:
        return None, "NumPy's wheel has no numpy.libs/libscipy_openblas64_*.so (a NumPy built against another BLAS)"
    lib = ctypes.CDLL(str(libs[0]))
    missing = [s for s in SYMBOLS.values() if not hasattr(lib, s)]
    if missing:
        return None, f"{libs[0].name} lacks {', '.join(missing)}"
    return lib, None


def available() -> str | None:
    """None when NumPy's BLAS and LAPACK can be called from compiled code; otherwise why not."""
    return _library()[1]


def addresses() -> tuple[int, int, int]:
    """``(dgemv, ddot, dgelsd)``: the functions' addresses, for `gemv`, `dot` and `lstsq`."""
    lib, why = _library()
    if lib is None:
        raise RuntimeError(why)
    return tuple(ctypes.cast(getattr(lib, SYMBOLS[k]), ctypes.c_void_p).value for k in ("dgemv", "ddot", "dgelsd"))


def gelsd_workspace(m: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """dgelsd's optimal real and integer work arrays for an m × n system with one right-hand side (its
    workspace query, as NumPy's lstsq makes it)."""
    lib, why = _library()
    if lib is None:
        raise RuntimeError(why)
    ints = np.array([m, n, 1, max(m, 1), max(m, n, 1), 0, -1, 0], np.int64)
    a, b, s = np.zeros(max(m * n, 1)), np.zeros(max(m, n, 1)), np.zeros(max(min(m, n), 1))
    rcond, work, iwork = np.array([-1.0]), np.zeros(1), np.zeros(1, np.int64)
    p = lambda arr, i=0: ctypes.c_void_p(arr.ctypes.data + 8 * i)  # noqa: E731
    getattr(lib, SYMBOLS["dgelsd"])(p(ints, 0), p(ints, 1), p(ints, 2), p(a), p(ints, 3), p(b), p(ints, 4), p(s),
                                    p(rcond), p(ints, 5), p(work), p(ints, 6), p(iwork), p(ints, 7))
    if ints[7] != 0:
        raise RuntimeError(f"dgelsd's workspace query failed (info = {ints[7]})")
    return np.zeros(max(1, int(work[0]))), np.zeros(max(1, int(iwork[0])), np.int64)


# -- the calls (numba) ---------------------------------------------------------------------------------------
def _ptrs(builder, values):
    return [builder.inttoptr(v, ir.IntType(8).as_pointer()) for v in values]


@intrinsic
def _dgemv(typingctx, address, m, n, a, x, y):
    """``y ← A x`` for a C-contiguous m × n ``A``: NumPy's call (column-major, transposed n × m)."""
    if not all(isinstance(t, types.Integer) for t in (address, m, n, a, x, y)):
        return None

    def codegen(context, builder, signature, args):
        i32, i64, f64 = ir.IntType(32), ir.IntType(64), ir.DoubleType()
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i32, i32, i64, i64, f64, i8p, i64, i8p, i64, f64, i8p, i64])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        rows, cols = (builder.sext(v, i64) if v.type.width < 64 else v for v in args[1:3])
        pa, px, py = _ptrs(builder, args[3:])
        one, zero, inc = ir.Constant(f64, 1.0), ir.Constant(f64, 0.0), ir.Constant(i64, 1)
        builder.call(fn, [ir.Constant(i32, COL_MAJOR), ir.Constant(i32, TRANS), cols, rows, one, pa, cols, px, inc,
                          zero, py, inc])
        return context.get_dummy_value()

    return types.void(address, m, n, a, x, y), codegen


@intrinsic
def _ddot(typingctx, address, n, x, y):
    """``x · y`` (cblas_ddot, unit strides)."""
    if not all(isinstance(t, types.Integer) for t in (address, n, x, y)):
        return None

    def codegen(context, builder, signature, args):
        i64, f64, i8p = ir.IntType(64), ir.DoubleType(), ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(f64, [i64, i8p, i64, i8p, i64])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        count = builder.sext(args[1], i64) if args[1].type.width < 64 else args[1]
        px, py = _ptrs(builder, args[2:])
        inc = ir.Constant(i64, 1)
        return builder.call(fn, [count, px, inc, py, inc])

    return types.float64(address, n, x, y), codegen


@intrinsic
def _dgelsd(typingctx, address, ints, a, b, s, rcond, work, iwork):
    """LAPACK ``dgelsd(m, n, nrhs, a, lda, b, ldb, s, rcond, rank, work, lwork, iwork, info)``; ``ints`` points to
    the eight integers ``[m, n, nrhs, lda, ldb, rank, lwork, info]``."""
    if not all(isinstance(t, types.Integer) for t in (address, ints, a, b, s, rcond, work, iwork)):
        return None

    def codegen(context, builder, signature, args):
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p] * 14)
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        base = args[1]
        ip = [builder.inttoptr(builder.add(base, ir.Constant(base.type, 8 * k)), i8p) for k in range(8)]
        pa, pb, ps, pr, pw, piw = _ptrs(builder, args[2:])
        builder.call(fn, [ip[0], ip[1], ip[2], pa, ip[3], pb, ip[4], ps, pr, ip[5], pw, ip[6], piw, ip[7]])
        return context.get_dummy_value()

    return types.void(address, ints, a, b, s, rcond, work, iwork), codegen


@njit(cache=True)
def gemv(address, A, x, y):
    """``y[:] = A @ x`` as NumPy computes it (``A`` C-contiguous m × n, ``x``, ``y`` contiguous)."""
    _dgemv(address, A.shape[0], A.shape[1], A.ctypes.data, x.ctypes.data, y.ctypes.data)


@njit(cache=True)
def dot(address, x, y):
    """``x @ y`` as NumPy computes it (contiguous vectors)."""
    return _ddot(address, x.shape[0], x.ctypes.data, y.ctypes.data)


@njit(cache=True)
def lstsq(address, Jcol, m, n, b, out, a, bb, s, work, iwork, ints, rcond) -> int:
    """``out[:n] = np.linalg.lstsq(J, b, rcond=None)[0]`` for the m × n ``J`` whose column-major entries are
    ``Jcol`` (CasADi's dense output layout), one right-hand side ``b``; ``a``, ``bb``, ``s``, ``work``, ``iwork``,
    ``ints`` (8), ``rcond`` (1) are scratch (`gelsd_workspace`). Returns dgelsd's ``info`` (0: solved)."""
    for k in range(m * n):
        a[k] = Jcol[k]
    for i in range(m):
        bb[i] = b[i]
    for i in range(m, bb.shape[0]):
        bb[i] = 0.0
    ints[0], ints[1], ints[2], ints[3] = m, n, 1, max(m, 1)
    ints[4], ints[5], ints[6], ints[7] = max(m, n, 1), 0, work.shape[0], 0
    rcond[0] = np.finfo(np.float64).eps * max(m, n)
    _dgelsd(address, ints.ctypes.data, a.ctypes.data, bb.ctypes.data, s.ctypes.data, rcond.ctypes.data,
            work.ctypes.data, iwork.ctypes.data)
    for j in range(n):
        out[j] = bb[j]
    return ints[7]
