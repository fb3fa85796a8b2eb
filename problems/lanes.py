"""One compiled call evaluating a one-stage CasADi function on many stages at once, `LANES` stages per pass.

CasADi's generated C evaluates one stage per call, one scalar operation at a time. The stages of a horizon
run the same operations on different numbers, so here every scalar of the function's SX algorithm becomes a
vector of `LANES` doubles (GCC's vector extensions), one lane per stage: ``a * b`` multiplies four stages'
values in one instruction. Each lane computes exactly the IEEE operations of the scalar code in the same
order — additions, products, quotients, square roots are correctly rounded in vector registers as in scalar
ones; the transcendental functions (sin, cos, atan2, …) are called lane by lane from the C library, as the
scalar code and CasADi's virtual machine call them; ``-ffp-contract=off`` forbids fused multiply-adds — so the
outputs equal the scalar library's (and the virtual machine's) bit for bit (`tests/problems/test_lanes.py`).

The C function has CasADi's signature, its last argument the number of stages::

    int <name>(const double** arg, double** res, casadi_int* iw, double* w, int n)

and evaluates stages ``0 … n−1``, stage ``s`` reading argument ``i`` at ``arg[i] + s·nnz_in(i)`` and writing
result ``j`` at ``res[j] + s·nnz_out(j)`` (the per-stage rows of C-ordered arrays), with ``w`` a work array
of `work_size` doubles. A last group with fewer than `LANES` stages repeats the last stage in the spare lanes
and drops their results. An output that is the constant +0.0 (a structural zero of a densified matrix: 82 % of
Solo-8's stage derivative outputs, 9 493 of 11 531) is not stored: the caller's output arrays hold +0.0 there
(`constant_zeros` lists them), the value the function would store; the stores skipped make Solo-8's stage
derivatives 13 % faster (1.14 -> 0.98 ms for 50 stages).

gcc's register allocation grows faster than the function, so the algorithm is cut into functions of `CHUNK`
operations (values crossing a cut go through the work array) spread over `FILES` sources compiled side by
side: Solo-8's exact stage derivatives (234 744 operations) build in about 33 s on 2 cores at `OPT_FLAGS` and run
about 6x faster per stage than the scalar ``-O2`` library (about 20 against 120 µs, AVX2).
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from problems import codegen

#: stages per pass (one 256-bit vector of doubles)
LANES = 4
#: operations per generated C function (gcc's register allocation is superlinear in a function's size)
CHUNK = 3000
#: C sources compiled side by side (the machine's 2 cores)
FILES = 2
#: the optimization level. Measured 2026-12-22, background builds on the 2 cores: Solo-8 -O1 26 s, -O2 46 s;
#: Solo-12 -O1 38 s, -O2 59 s. -O2's derivatives are 10-16 % faster (Solo-8 1.25-1.35 -> 1.12-1.13 ms, Solo-12 2.72-2.75
#: -> 2.42-2.44 ms for all stages) and its iterations 5-8 %; those builds run once per machine, off the first run's
#: path. A small function's is on it: the UR5's exact stage derivatives build in 6.5 s at -O2 (2-5 s at -O1)
OPT_FLAGS = "-O2"
#: version of the generated code (part of the cache key: a change rebuilds every lanes library)
GENERATOR = 2

_OPS = {getattr(ca, k): k[3:] for k in dir(ca) if k.startswith("OP_")}
_BINARY = {"ADD": "+", "SUB": "-", "MUL": "*", "DIV": "/"}
_UNARY_CALL = {"SIN": "sin", "COS": "cos", "TAN": "tan", "SQRT": "sqrt", "EXP": "exp", "LOG": "log", "FABS": "fabs",
               "TANH": "tanh", "ASIN": "asin", "ACOS": "acos", "ATAN": "atan", "FLOOR": "floor", "CEIL": "ceil",
               "SINH": "sinh", "COSH": "cosh"}
_BINARY_CALL = {"ATAN2": "atan2", "POW": "pow", "FMIN": "fmin", "FMAX": "fmax"}
_COMPARE = {"LT": "<", "LE": "<=", "EQ": "==", "NE": "!="}
#: the SX operations the generator writes, each checked against the virtual machine (`tests/problems/test_lanes.py`);
#: anything else: no lanes library (`unsupported_operation`)
SUPPORTED = frozenset({"INPUT", "OUTPUT", "CONST", "NEG", "TWICE", "SQ", "INV", "IF_ELSE_ZERO", "NOT",
                       "AND", "OR", *_BINARY, *_UNARY_CALL, *_BINARY_CALL, *_COMPARE})


def unsupported_operation(fn: ca.Function) -> str | None:
    """The first SX operation of ``fn`` the generator does not write, or why ``fn`` has no lanes form; None
    when it has one (an SX function with dense inputs and outputs and only `SUPPORTED` operations)."""
    if not fn.is_a("SXFunction"):
        return f"{fn.name()} is not an SX function"
    for i in range(fn.n_in()):
        if not fn.sparsity_in(i).is_dense():
            return f"input {i} of {fn.name()} is sparse"
    for i in range(fn.n_out()):
        if not fn.sparsity_out(i).is_dense():
            return f"output {i} of {fn.name()} is sparse"
    for k in range(fn.n_instructions()):
        op = _OPS.get(fn.instruction_id(k), str(fn.instruction_id(k)))
        if op not in SUPPORTED:
            return f"operation {op}"
    return None


def work_size(fn: ca.Function) -> int:
    """Doubles of work array the lanes function of ``fn`` needs: a vector per work slot, a scratch row for the
    dropped lanes' results and room to align the vectors."""
    return LANES * fn.sz_w() + max([fn.nnz_out(i) for i in range(fn.n_out())] + [1]) + LANES


def _constant(v: float) -> str:
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    return repr(float(v))


def _header() -> str:
    lines = ["#include <math.h>",
             f"typedef double vd __attribute__((vector_size({8 * LANES})));",
             f"typedef long long vl __attribute__((vector_size({8 * LANES})));",
             f"#define NL {LANES}"]
    for f in sorted(set(_UNARY_CALL.values())):
        lines.append(f"static inline vd v_{f}(vd x) {{ vd r; for (int l = 0; l < NL; ++l) r[l] = {f}(x[l]); return r; }}")
    for f in sorted(set(_BINARY_CALL.values())):
        lines.append(f"static inline vd v_{f}(vd x, vd y) {{ vd r; for (int l = 0; l < NL; ++l) r[l] = {f}(x[l], y[l]); "
                     f"return r; }}")
    return "\n".join(lines) + "\n"


def _expression(op: str, v, const: float) -> str:
    """The C expression of one operation on vectors ``v(0)``, ``v(1)``, as CasADi evaluates it per scalar
    (a comparison is 1.0 or 0.0, ``if_else_zero(c, x)`` is x where c ≠ 0 and +0.0 elsewhere)."""
    if op in _BINARY:
        return f"{v(0)} {_BINARY[op]} {v(1)}"
    if op in _UNARY_CALL:
        return f"v_{_UNARY_CALL[op]}({v(0)})"
    if op in _BINARY_CALL:
        return f"v_{_BINARY_CALL[op]}({v(0)}, {v(1)})"
    if op in _COMPARE:
        return f"(vd)((vl)({v(0)} {_COMPARE[op]} {v(1)}) & (vl)ONE)"
    return {
        "CONST": lambda: "(vd){" + ", ".join([_constant(const)] * LANES) + "}",
        "NEG": lambda: f"-{v(0)}",
        "TWICE": lambda: f"2. * {v(0)}",
        "SQ": lambda: f"{v(0)} * {v(0)}",
        "INV": lambda: f"1. / {v(0)}",
        "IF_ELSE_ZERO": lambda: f"(vd)((vl)({v(0)} != 0.0) & (vl){v(1)})",
        "NOT": lambda: f"(vd)((vl)({v(0)} == 0.0) & (vl)ONE)",
        "AND": lambda: f"(vd)((vl)({v(0)} != 0.0) & (vl)({v(1)} != 0.0) & (vl)ONE)",
        "OR": lambda: f"(vd)(((vl)({v(0)} != 0.0) | (vl)({v(1)} != 0.0)) & (vl)ONE)",
    }[op]()


def _is_positive_zero(fn: ca.Function, algorithm: list, k: int) -> bool:
    """Whether operation k of ``fn``'s algorithm is the constant +0.0."""
    if algorithm[k][0] != "CONST":
        return False
    v = fn.instruction_constant(k)
    return v == 0.0 and math.copysign(1.0, v) > 0.0


def constant_zeros(fn: ca.Function) -> list[np.ndarray]:
    """Per output of ``fn``, which of its nonzeros are the constant +0.0: the entries its lanes function does not
    store (the caller's output arrays must hold +0.0 there)."""
    masks = [np.zeros(fn.nnz_out(j), bool) for j in range(fn.n_out())]
    algorithm = [(_OPS[fn.instruction_id(k)], fn.instruction_input(k), fn.instruction_output(k))
                 for k in range(fn.n_instructions())]
    current = {}
    for k, (op, i, o) in enumerate(algorithm):
        if op == "OUTPUT":
            masks[o[0]][o[1]] = _is_positive_zero(fn, algorithm, current[i[0]])
        else:
            current[o[0]] = k
    return masks


def sources(fn: ca.Function, name: str) -> list[str]:
    """C sources of the lanes function ``name`` of ``fn``: the entry point first, then the chunks' files."""
    why = unsupported_operation(fn)
    if why is not None:
        raise ValueError(f"no lanes form for {fn.name()}: {why}")
    n = fn.n_instructions()
    algorithm = [(_OPS[fn.instruction_id(k)], fn.instruction_input(k), fn.instruction_output(k)) for k in range(n)]
    # each operation's operands as the operation that defined them; a value used in a later chunk than its own
    # is also stored in the work array, at its CasADi work slot (a slot is reused only once its value is dead)
    current, operands, crossing = {}, [], set()
    for k, (op, i, o) in enumerate(algorithm):
        defs = [] if op in ("INPUT", "CONST") else [current[s] for s in i]
        crossing.update(d for d in defs if d // CHUNK != k // CHUNK)
        operands.append(defs)
        if op != "OUTPUT":
            current[o[0]] = k
    header = _header()
    n_chunks = (n + CHUNK - 1) // CHUNK
    chunks = []
    for c in range(n_chunks):
        body = [f"void {name}_c{c}(vd* restrict W, const double* const* a, double* const* r) {{",
                "  const vd ONE = {" + ", ".join(["1.0"] * LANES) + "};", "  (void)ONE;"]
        for k in range(c * CHUNK, min(n, (c + 1) * CHUNK)):
            op, i, o = algorithm[k]

            def v(j, k=k):
                d = operands[k][j]
                return f"t{d}" if d // CHUNK == c else f"W[{algorithm[d][2][0]}]"

            if op == "OUTPUT":
                if _is_positive_zero(fn, algorithm, operands[k][0]):
                    continue  # the caller's array holds +0.0 there
                body.append("  " + " ".join(f"r[{o[0] * LANES + l}][{o[1]}] = {v(0)}[{l}];" for l in range(LANES)))
                continue
            if op == "INPUT":
                expr = "(vd){" + ", ".join(f"a[{i[0] * LANES + l}][{i[1]}]" for l in range(LANES)) + "}"
            else:
                expr = _expression(op, v, fn.instruction_constant(k) if op == "CONST" else 0.0)
            body.append(f"  vd t{k} = {expr};")
            if k in crossing:
                body.append(f"  W[{o[0]}] = t{k};")
        body.append("}")
        chunks.append("\n".join(body) + "\n")
    nin, nout = fn.n_in(), fn.n_out()
    nnz_in = ", ".join(str(fn.nnz_in(i)) for i in range(nin))
    nnz_out = ", ".join(str(fn.nnz_out(i)) for i in range(nout))
    entry = [header, *(f"void {name}_c{c}(vd* restrict W, const double* const* a, double* const* r);"
                       for c in range(n_chunks)),
             f"int {name}(const double** arg, double** res, long long* iw, double* w, int n) {{",
             "  (void)iw;",
             f"  vd* W = (vd*)(((unsigned long)w + {8 * LANES - 1}) & ~{8 * LANES - 1}ul);",
             f"  double* scratch = (double*)(W + {fn.sz_w()});",
             f"  const long nnz_in[{nin}] = {{{nnz_in}}};",
             f"  const long nnz_out[{nout}] = {{{nnz_out}}};",
             f"  const double* a[{nin * LANES}];",
             f"  double* r[{nout * LANES}];",
             "  for (int s0 = 0; s0 < n; s0 += NL) {",
             "    for (int l = 0; l < NL; ++l) {",
             "      int s = s0 + l < n ? s0 + l : n - 1;",
             f"      for (int i = 0; i < {nin}; ++i) a[i * NL + l] = arg[i] + s * nnz_in[i];",
             f"      for (int i = 0; i < {nout}; ++i) r[i * NL + l] = (s0 + l < n && res[i]) ? res[i] + s * nnz_out[i] "
             f": scratch;",
             "    }",
             *(f"    {name}_c{c}(W, a, r);" for c in range(n_chunks)),
             "  }",
             "  return 0;",
             "}"]
    per_file = max(1, -(-n_chunks // FILES))
    return ["\n".join(entry) + "\n"] + [header + "".join(chunks[j:j + per_file]) for j in range(0, n_chunks, per_file)]


@lru_cache(maxsize=None)
def flags() -> str:
    """`OPT_FLAGS`, ``-ffp-contract=off`` and ``-mavx2`` where this CPU has AVX2 (the same values either way: AVX2
    only widens the vector instructions; it brings no fused multiply-add, and contraction is off)."""
    try:
        cpu = Path("/proc/cpuinfo").read_text()
    except OSError:
        cpu = ""
    avx2 = any(line.startswith("flags") and " avx2" in line for line in cpu.splitlines())
    return f"{OPT_FLAGS} -ffp-contract=off" + (" -mavx2" if avx2 else "")


def key_inputs(fn: ca.Function) -> dict:
    """The cache key's inputs of ``fn``'s lanes library (its scalar key's, with the generator's parameters)."""
    inputs = codegen.key_inputs(fn, flags())
    return {**inputs, "name": f"{fn.name()}_lanes", "lanes": LANES, "chunk": CHUNK, "generator": GENERATOR}


def symbol(fn: ca.Function) -> str:
    """The C name of ``fn``'s lanes function."""
    return f"{fn.name()}_lanes"


def build(fn: ca.Function, lib: Path, inputs: dict) -> None:
    """Generate, compile (the sources side by side) and link ``fn``'s lanes library at ``lib``."""
    compiler = codegen.toolchain()["compiler"]
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        files = []
        for j, text in enumerate(sources(fn, symbol(fn))):
            files.append(f"part{j}.c")
            Path(tmp, files[-1]).write_text(text)
        procs = [subprocess.Popen([compiler, "-c", "-fPIC", *inputs["flags"].split(), "-Wno-psabi", "-o",
                                   f[:-2] + ".o", f], cwd=tmp, stderr=subprocess.PIPE, text=True) for f in files]
        errors = [p.communicate()[1] for p in procs]
        if any(p.returncode for p in procs):
            raise RuntimeError(f"compiling the lanes library of {fn.name()} failed: "
                               + "".join(errors)[-2000:])
        link = subprocess.run([compiler, "-shared", "-o", lib.name, *(f[:-2] + ".o" for f in files), "-lm"],
                              cwd=tmp, capture_output=True, text=True)
        if link.returncode != 0:
            raise RuntimeError(f"linking the lanes library of {fn.name()} failed: {link.stderr[-2000:]}")
        os.replace(Path(tmp) / lib.name, lib)


def _cached_path(inputs: dict, cache_dir: str | Path | None) -> Path:
    """Where the cache keeps the lanes library of these key inputs."""
    return codegen._library(codegen._cache(cache_dir), inputs)


def built_library(fn: ca.Function, cache_dir: str | Path | None = None, inputs: dict | None = None) -> Path:
    """``fn``'s verified lanes library, built now (whatever its size) unless cached; ``inputs``: its `key_inputs`,
    when the caller has them."""
    why = unsupported_operation(fn)
    if why is not None:
        raise ValueError(f"no lanes form for {fn.name()}: {why}")
    inputs = key_inputs(fn) if inputs is None else inputs
    lib = _cached_path(inputs, cache_dir)
    return codegen.built_with(lambda: build(fn, lib, inputs), lib, inputs)


#: environment switch of the lanes libraries ("1": the compiled loop evaluates the stage derivatives with them, "0": not)
LANES_ENV = "IDDP_BENCH_LANES"


def enabled() -> bool:
    """Whether compiled loops use lanes libraries (`LANES_ENV`, default on)."""
    value = os.environ.get(LANES_ENV, "1")
    if value not in ("0", "1"):
        raise ValueError(f"the environment variable {LANES_ENV} must be 0 or 1, got {value!r}")
    return value == "1"


def stage_library(fn: ca.Function, cache_dir: str | Path | None = None) -> tuple[Path | None, dict | None]:
    """``(library, key inputs)`` of ``fn``'s lanes form for a compiled loop: the cached library; else, for a
    function up to `problems.codegen.LARGE_FUNCTION` operations, one built now; for a larger one, None while a
    background build (started here, `problems.codegen.start_background_build`) makes it, later runs loading it
    (`published`). ``(None, None)`` when lanes are off (`enabled`) or ``fn`` has no lanes form."""
    if not enabled():
        return None, None
    inputs = key_inputs(fn)
    lib = published(inputs, cache_dir)
    if lib is not None:
        return lib, inputs
    why = unsupported_operation(fn)
    if why is not None:
        print(f"[lanes] {fn.name()}: no lanes form ({why}); its stages are evaluated one by one", file=sys.stderr)
        return None, None
    if fn.n_instructions() > codegen.LARGE_FUNCTION:
        if codegen.background_builds():
            codegen.start_background_build(fn, _cached_path(inputs, cache_dir), inputs, module="problems.lanes")
        return None, inputs
    return built_library(fn, cache_dir, inputs), inputs


def published(inputs: dict, cache_dir: str | Path | None = None) -> Path | None:
    """The verified lanes library of these key inputs once a (background) build has published it, else None."""
    lib = _cached_path(inputs, cache_dir)
    return lib if codegen.verify(lib, inputs) is None else None


if __name__ == "__main__":  # a background build (`problems.codegen.start_background_build`)
    sys.exit(codegen.run_background_job(sys.argv[1], build))
