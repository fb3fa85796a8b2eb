"""Compile CasADi functions to C once and cache the shared objects on disk.

The cache key is a hash of the function's serialization, so it changes whenever
the robot, the integrator, the terms or the CasADi version change, and never
otherwise. Parallel sweep workers may race to build the same library: each
builds in a private temporary directory and publishes with an atomic rename.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca

DEFAULT_CACHE = Path(os.environ.get("IDDP_BENCH_CACHE", Path.home() / ".cache" / "iddp-bench" / "casadi"))
#: seconds spent compiling in this process, by function name (reported by bench and the notes)
COMPILE_LOG: dict[str, float] = {}


DEFAULT_FLAGS = "-O1"


def cache_key(fn: ca.Function, flags: str = DEFAULT_FLAGS) -> str:
    """Stable identifier of a CasADi function's computation graph (and of non-default compiler flags)."""
    h = hashlib.sha256(fn.serialize().encode())
    h.update(ca.__version__.encode())
    if flags != DEFAULT_FLAGS:  # the default is left out so existing caches stay valid
        h.update(flags.encode())
    return h.hexdigest()[:24]


def compiled(fn: ca.Function, cache_dir: str | Path | None = None, flags: str = DEFAULT_FLAGS) -> ca.Function:
    """Return ``fn`` as an external compiled function, building it if it is not cached."""
    cache = Path(cache_dir) if cache_dir else DEFAULT_CACHE
    cache.mkdir(parents=True, exist_ok=True)
    key = cache_key(fn, flags)
    lib = cache / f"{fn.name()}_{key}.so"
    if not lib.exists():
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory(dir=cache) as tmp:
            src = f"{fn.name()}_{key}.c"
            gen = ca.CodeGenerator(src, {"with_header": False})
            gen.add(fn)
            gen.generate(tmp + os.sep)
            out = Path(tmp) / lib.name
            cmd = ["gcc", "-shared", "-fPIC", flags, "-o", str(out), str(Path(tmp) / src), "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise RuntimeError(f"compiling {fn.name()} failed: {proc.stderr[-2000:]}")
            shutil.move(str(out), str(lib))  # atomic within one filesystem
        COMPILE_LOG[fn.name()] = COMPILE_LOG.get(fn.name(), 0.0) + time.perf_counter() - t0
    return ca.external(fn.name(), str(lib))
