"""Zero-copy evaluation of CasADi functions on NumPy arrays: the one evaluator every batched call
of the suite goes through (OCP stage functions, fused evaluators, rollouts, manifold operations)."""
from __future__ import annotations

import casadi as ca
import numpy as np


class BufferedFunction:
    """Zero-copy evaluation of a CasADi function on NumPy arrays (`Function.buffer`).

    Converting a CasADi DM result to NumPy costs ~100 ns per entry, several times
    the evaluation itself for the derivative blobs; binding NumPy memory avoids it.
    Inputs may be given stage-major (``(N, n)`` C-order), which is the column-major
    layout of CasADi's ``(n, N)`` mapped inputs. Output ``i`` comes back as an
    ``(n_cols, nnz/n_cols)`` array, or, with ``n_cols=None``, as the transpose of
    its CasADi shape (``(cols, rows)``: stage-major for mapped outputs).

    By default each call returns fresh arrays (results outlive the next call).
    ``persistent=True`` binds the outputs once and `run` returns the same arrays
    every time, overwritten by the next call: no per-call binding, for inner loops.
    """

    def __init__(self, fn: ca.Function, n_cols: int | None = 1, persistent: bool = False):
        self.fn = fn
        self.buf, self.trigger = fn.buffer()
        self.ins = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        for i, a in enumerate(self.ins):
            if a.size:  # an empty input (no parameters) has nothing to bind
                self.buf.set_arg(i, memoryview(a))
        if n_cols is None:
            self.out_shapes = [(fn.size2_out(i), fn.size1_out(i)) for i in range(fn.n_out())]
        else:
            self.out_shapes = [(n_cols, fn.nnz_out(i) // n_cols) for i in range(fn.n_out())]
        self.outs = self._bind_outputs() if persistent else None

    def _bind_outputs(self) -> list[np.ndarray]:
        outs = []
        for i, shape in enumerate(self.out_shapes):
            out = np.empty(shape)
            if out.size:
                self.buf.set_res(i, memoryview(out.reshape(-1)))
            outs.append(out)
        return outs

    def set_input(self, i: int, value) -> None:
        """Copy ``value`` into input ``i`` (kept until overwritten)."""
        self.ins[i][:] = np.ravel(value)

    def run(self) -> list[np.ndarray]:
        """Evaluate on the current inputs; the persistent outputs (overwritten by the next call)."""
        self.trigger()
        return self.outs

    def call_all(self, *args) -> list[np.ndarray]:
        for dst, src in zip(self.ins, args):
            dst[:] = np.ravel(src)
        outs = self.outs if self.outs is not None else self._bind_outputs()
        self.trigger()
        return outs

    def __call__(self, *args) -> np.ndarray:
        return self.call_all(*args)[0]
