"""Compile CasADi functions to C once and cache the verified shared objects on disk.

The cache key hashes everything the machine code depends on: the function's serialized
graph, the CasADi version, the compiler (resolved path and ``--version`` line), the
platform (machine, OS, Python ABI) and the compiler flags. Each library
``<name>_<key>.so`` has a sidecar ``<name>_<key>.json`` holding the key's inputs and the
library's sha256; a library is loaded only if its sidecar exists, names exactly the
current inputs and matches the file's hash. Anything else (a corrupted or truncated
file, a library built elsewhere on a shared home directory, a file planted without a
matching sidecar) is rebuilt, never loaded.

The sidecar protects integrity, not authenticity: whoever can write the cache directory
can also write a consistent sidecar, so keep the cache (``IDDP_BENCH_CACHE``, default
``~/.cache/iddp-bench/casadi``) private.

Parallel sweep workers may want the same library at once. The first takes the library's lock
(`exclusive`, an advisory ``flock`` next to it) and builds; the others wait for it and load its
build, so a sweep's workers do not all compile the same code. Without working locks (a file system
that refuses ``flock``) each builds: it does so in a private temporary directory and publishes the
``.so`` and then the sidecar, each with an atomic ``os.replace``. Builds are reproducible (the
compiler runs in the temporary directory on relative paths, so no temporary path is embedded), hence
a racing publisher replaces a library by identical bytes.

A function too large for gcc's ``-O1`` in bounded time (`LARGE_FUNCTION`, Solo's exact stage
derivatives) is built at `LARGE_FLAGS` first, so a first run waits for that build only; a detached
background process then builds its `BACKGROUND_FLAGS` library (`start_background_build`), which later
runs load instead. Both compile the same C without ``-ffast-math``, so they compute the same IEEE
operations in the same order: the outputs, hence the iterates, are bit-equal (`tests/problems/
test_codegen_cache.py`); only the speed differs. ``IDDP_BENCH_BACKGROUND_BUILDS=0`` turns the background
build off (the tests do, `tests/conftest.py`, so that no compiler competes with them for the cores).
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import casadi as ca

DEFAULT_CACHE = Path(os.environ.get("IDDP_BENCH_CACHE", Path.home() / ".cache" / "iddp-bench" / "casadi"))
#: seconds spent compiling in this process, by function name (reported by bench and the notes)
COMPILE_LOG: dict[str, float] = {}

DEFAULT_FLAGS = "-O1"
#: functions with more SX instructions than this are compiled at ``LARGE_FLAGS``: gcc's time at -O1 grows
#: faster than the function (Solo-8's exact stage derivatives, 234 744 instructions: 77 s at -O1, 18 s at
#: -O0, and -O0 evaluates them faster than CasADi's virtual machine); the UR5's stay at -O1, its largest in use
#: too (RK4's Gauss-Newton derivatives for DDP, 113 435 instructions), which runs faster there
LARGE_FUNCTION = 200_000
LARGE_FLAGS = "-O0"
#: the flags of a `LARGE_FUNCTION`'s background build: off the first run's path, so the faster of -O1 and -O2.
#: Solo-8's exact stage derivatives (measured 2026-12-22, gcc 12.2): 63 s to build at -O1, 85 s at -O2 (two builds
#: side by side); the -O0, -O1 and -O2 libraries (Solo-12's -O0 and -O2) bit-equal at 100 random points; one call
#: 137-143 µs at -O1, 116-125 µs at -O2, and IDDP
#: on solo8_bowing 9.2-9.6 against 10.1-11.3 ms per iteration (medians of 7 solves, 3 interleaved process pairs).
#: -O3 builds as long and runs no faster than -O2. Neither option lets gcc reassociate or contract (no
#: -ffast-math, no FMA in the x86-64 baseline), so the operations and their order are those of -O0 and -O1.
BACKGROUND_FLAGS = "-O2"
#: environment switch of the background `BACKGROUND_FLAGS` build of a `LARGE_FUNCTION` ("1" on, "0" off)
BACKGROUND_ENV = "IDDP_BENCH_BACKGROUND_BUILDS"
#: the background builds this process started (`wait_background_builds` joins them)
BACKGROUND_BUILDS: list[subprocess.Popen] = []
COMPILER = "gcc"
#: version of the sidecar layout (a change rebuilds every library)
SIDECAR_FORMAT = 1


@lru_cache(maxsize=None)
def toolchain(compiler: str = COMPILER) -> dict[str, str]:
    """What, besides the graph and the flags, determines the compiled code (queried once per process)."""
    path = shutil.which(compiler)
    if path is None:
        raise RuntimeError(f"compiling CasADi functions (solver option compile=true) needs the C compiler "
                           f"{compiler!r} on PATH; install it or set compile=false")
    proc = subprocess.run([path, "--version"], capture_output=True, text=True)
    lines = proc.stdout.strip().splitlines()
    return {
        "compiler": os.path.realpath(path),
        "compiler_version": lines[0].strip() if proc.returncode == 0 and lines else "unknown",
        "machine": platform.machine(),
        "system": platform.system(),
        "python_abi": sysconfig.get_config_var("SOABI") or sys.implementation.cache_tag,
        "casadi": ca.__version__,
    }


def key_inputs(fn: ca.Function, flags: str = DEFAULT_FLAGS) -> dict[str, str | int]:
    """Everything the cache key hashes; the sidecar stores exactly this."""
    return {"format": SIDECAR_FORMAT, "name": fn.name(),
            "graph_sha256": hashlib.sha256(fn.serialize().encode()).hexdigest(),
            **toolchain(), "flags": flags}


def _key_of(inputs: dict) -> str:
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:24]


def _library(cache: Path, inputs: dict) -> Path:
    """The cache's path of the library built from ``inputs``: ``<name>_<key>.so``."""
    return cache / f"{inputs['name']}_{_key_of(inputs)}.so"


def cache_key(fn: ca.Function, flags: str = DEFAULT_FLAGS) -> str:
    """Stable identifier of a compiled library: graph, CasADi, compiler, platform and flags."""
    return _key_of(key_inputs(fn, flags))


def sidecar_path(lib: Path) -> Path:
    return lib.with_suffix(".json")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def build_seconds(lib: Path) -> float | None:
    """How long the build of ``lib`` took, from its sidecar (None for a sidecar without it)."""
    try:
        value = json.loads(sidecar_path(lib).read_text()).get("build_s")
    except (OSError, ValueError, AttributeError):
        return None
    return float(value) if isinstance(value, (int, float)) else None


def verify(lib: Path, inputs: dict) -> str | None:
    """``None`` if ``lib`` may be loaded, else why not (no sidecar, other inputs, hash mismatch)."""
    side = sidecar_path(lib)
    if not lib.is_file():
        return "no library"
    try:
        meta = json.loads(side.read_text())
    except FileNotFoundError:
        return "no sidecar"
    except (OSError, ValueError) as e:
        return f"unreadable sidecar ({e})"
    if not isinstance(meta, dict) or meta.get("inputs") != inputs:
        theirs = meta.get("inputs") if isinstance(meta, dict) and isinstance(meta.get("inputs"), dict) else {}
        diff = [k for k in sorted(set(inputs) | set(theirs)) if theirs.get(k) != inputs.get(k)]
        return "sidecar names other inputs: " + ", ".join(f"{k}={theirs.get(k)!r} (here {inputs.get(k)!r})" for k in diff)
    if meta.get("sha256") != _sha256(lib):
        return "sha256 of the library differs from its sidecar"
    return None


def _compile(c_file: str, out: str, flags: str, cwd: str, links: tuple[str, ...] = ()) -> None:
    """Run the compiler in ``cwd`` on relative paths (no temporary directory ends up in the binary);
    ``links``: absolute paths of shared libraries the code calls into (recorded as their DT_NEEDED)."""
    cmd = [toolchain()["compiler"], "-shared", "-fPIC", flags, "-o", out, c_file, *links, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {c_file} failed: {proc.stderr[-2000:]}")


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _build(fns: list[ca.Function], lib: Path, inputs: dict, links: tuple[str, ...] = ()) -> None:
    """Generate C for ``fns`` (one library), compile, publish the ``.so`` and then its sidecar (each atomically)."""
    t0 = time.perf_counter()
    _make(fns, lib, inputs, links)
    _publish(lib, inputs, t0)


def _make(fns: list[ca.Function], lib: Path, inputs: dict, links: tuple[str, ...] = ()) -> None:
    """Generate C for ``fns`` (one library), compile and publish the ``.so`` (atomically), without its sidecar."""
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        src = lib.with_suffix(".c").name
        gen = ca.CodeGenerator(src, {"with_header": False})
        for fn in fns:
            gen.add(fn)
        gen.generate(tmp + os.sep)
        _compile(src, lib.name, str(inputs["flags"]), cwd=tmp, links=links)
        os.replace(Path(tmp) / lib.name, lib)  # the temporary directory is in the cache directory: same file system


def _publish(lib: Path, inputs: dict, t0: float) -> None:
    """Write the sidecar of the library just built at ``lib`` (atomically) and log its build time."""
    digest = _sha256(lib)
    elapsed = time.perf_counter() - t0
    sidecar = {"inputs": inputs, "sha256": digest, "built": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "build_s": round(elapsed, 2)}
    _write_atomic(sidecar_path(lib), (json.dumps(sidecar, indent=1, sort_keys=True) + "\n").encode())
    name = lib.name.rsplit("_", 1)[0]
    COMPILE_LOG[name] = COMPILE_LOG.get(name, 0.0) + elapsed
    # a first build is what makes a first run slow: say so (later runs load the cached library)
    print(f"[codegen] built {name} ({inputs['flags']}) in {elapsed:.1f} s -> {lib.parent}", file=sys.stderr, flush=True)


def lock_path(cache: Path, name: str) -> Path:
    """The lock file of ``name`` in the cache directory ``cache`` (in its ``.locks`` subdirectory)."""
    return Path(cache) / ".locks" / f"{name}.lock"


@contextmanager
def exclusive(lock: Path):
    """Hold an advisory lock on the file ``lock`` (created if need be) for the ``with`` block: other processes
    taking the same lock wait. Where the lock cannot be made (a read-only directory, a file system that
    refuses ``flock``), the block runs unlocked."""
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        f = open(lock, "a")
    except OSError:
        yield
        return
    with f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX)
        except OSError:
            pass
        yield  # closing the file releases the lock


def _built(fns: list[ca.Function], lib: Path, inputs: dict, links: tuple[str, ...] = ()) -> Path:
    """``lib``, verified against ``inputs``, built first unless a verified copy is cached."""
    return built_with(lambda: _make(fns, lib, inputs, links), lib, inputs)


def built_with(make, lib: Path, inputs: dict) -> Path:
    """``lib``, verified against ``inputs``, built first by ``make()`` (which writes the ``.so`` at ``lib``
    atomically; the sidecar is written here) unless a verified copy is cached; under the library's lock."""
    why = verify(lib, inputs)
    if why is None:
        return lib
    with exclusive(lock_path(lib.parent, lib.stem)):  # a worker already building it: wait, then load its build
        why = verify(lib, inputs)
        if why is not None and why != "no library":
            print(f"[codegen] not loading {lib} ({why}): rebuilding it", file=sys.stderr)
        # a second attempt covers a concurrent unlocked publisher caught between its .so and its sidecar
        for _ in range(2):
            if why is None:
                return lib
            t0 = time.perf_counter()
            make()
            _publish(lib, inputs, t0)
            why = verify(lib, inputs)
    raise RuntimeError(f"the library {lib} just built does not verify ({why})")


def _load(name: str, lib: Path) -> ca.Function:
    return ca.external(name, str(lib))


def _cache(cache_dir: str | Path | None) -> Path:
    cache = Path(cache_dir) if cache_dir else DEFAULT_CACHE
    cache.mkdir(parents=True, exist_ok=True)
    return cache


def flags_for(fn: ca.Function) -> str:
    """The compiler flags of ``fn``: `DEFAULT_FLAGS`, or `LARGE_FLAGS` above `LARGE_FUNCTION` instructions."""
    try:
        n = fn.n_instructions()
    except RuntimeError:  # not an SX or MX function (an external one): nothing to size
        return DEFAULT_FLAGS
    return LARGE_FLAGS if n > LARGE_FUNCTION else DEFAULT_FLAGS


def compiled_path(fn: ca.Function, cache_dir: str | Path | None = None, flags: str | None = None) -> Path:
    """The verified shared library of ``fn`` (built unless cached); its symbol is ``fn.name()``.
    ``flags``: the compiler flags, by default `flags_for` ``fn``; for a function above `LARGE_FUNCTION`
    that is its `BACKGROUND_FLAGS` library when a background build made it, else its `LARGE_FLAGS` one
    (built now if need be), and a background build of the former is started (module docstring)."""
    cache = _cache(cache_dir)
    if flags is None and flags_for(fn) == LARGE_FLAGS:
        fast = key_inputs(fn, BACKGROUND_FLAGS)
        if verify(_library(cache, fast), fast) is None:
            return _library(cache, fast)
        inputs = {**fast, "flags": LARGE_FLAGS}
        lib = _built([fn], _library(cache, inputs), inputs)
        _AWAITED[lib] = (_library(cache, fast), fast)
        if background_builds():
            start_background_build(fn, _library(cache, fast), fast)
        return lib
    inputs = key_inputs(fn, flags_for(fn) if flags is None else flags)
    return _built([fn], _library(cache, inputs), inputs)


#: the `LARGE_FLAGS` libraries `compiled_path` returned in this process, with where their `BACKGROUND_FLAGS` library
#: is (or will be, once a background build publishes it) and what it is built from
_AWAITED: dict[Path, tuple[Path, dict]] = {}


def faster_library(lib: Path) -> Path | None:
    """The verified `BACKGROUND_FLAGS` library of a function whose `LARGE_FLAGS` library ``lib`` `compiled_path`
    returned, once it is there; None for any other library, or while its build is not published."""
    target = _AWAITED.get(Path(lib))
    if target is None or verify(*target) is not None:
        return None
    return target[0]


def awaits_faster(lib: Path) -> bool:
    """Whether ``lib`` is a `LARGE_FLAGS` library `compiled_path` returned (a faster one may be published)."""
    return Path(lib) in _AWAITED


def background_builds() -> bool:
    """Whether a `LARGE_FUNCTION`'s `BACKGROUND_FLAGS` library is built in the background (`BACKGROUND_ENV`)."""
    value = os.environ.get(BACKGROUND_ENV, "1")
    if value not in ("0", "1"):
        raise ValueError(f"the environment variable {BACKGROUND_ENV} must be 0 or 1, got {value!r}")
    return value == "1"


def _lock_is_held(lock: Path) -> bool:
    """Whether another process holds ``lock`` now (a build of that library is under way)."""
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        with open(lock, "a") as f:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    return False


def start_background_build(fn: ca.Function, lib: Path, inputs: dict,
                           module: str = "problems.codegen") -> subprocess.Popen | None:
    """Build ``lib`` (``fn`` with ``inputs``, verified and published as `_built` does) in a detached process
    at low priority, unless a build of it is under way; None when none was started. The process outlives
    this one: a sweep worker that exits does not cancel it, and the next run to load ``fn`` finds the
    library or, while the build still runs, uses the other one. ``module``: the module whose ``__main__``
    builds it (`run_background_job` with its builder): this one (CasADi's C at ``inputs["flags"]``) or
    `problems.lanes`."""
    BACKGROUND_BUILDS[:] = [p for p in BACKGROUND_BUILDS if p.poll() is None or p.returncode != 0]  # reap the done
    if _lock_is_held(lock_path(lib.parent, lib.stem)):
        return None
    fd, job = tempfile.mkstemp(dir=lib.parent, prefix=f".{lib.stem}.", suffix=".job")
    os.close(fd)
    fn.save(job)
    Path(job + ".json").write_text(json.dumps({"lib": str(lib), "inputs": inputs}))
    log = lock_path(lib.parent, lib.stem).with_suffix(".log")
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", module, job], stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True,
                                cwd=str(Path(__file__).resolve().parent.parent), preexec_fn=lambda: os.nice(10))
    BACKGROUND_BUILDS.append(proc)
    print(f"[codegen] building {inputs['name']} ({inputs['flags']}) in the background (pid {proc.pid}, log {log}); "
          f"later runs load it: same outputs, faster", file=sys.stderr, flush=True)
    return proc


def wait_background_builds() -> None:
    """Wait for the background builds this process started; raise if one failed."""
    while BACKGROUND_BUILDS:
        proc = BACKGROUND_BUILDS.pop(0)
        if proc.wait() != 0:
            raise RuntimeError(f"the background build (pid {proc.pid}, {' '.join(map(str, proc.args))}) failed "
                               f"with exit code {proc.returncode}")


def run_background_job(job: str, make) -> int:
    """The background process (`start_background_build`): load the saved function, build its library with
    ``make(fn, lib, inputs)`` (which writes the ``.so``), publish it as `built_with` does, clean up."""
    try:
        spec = json.loads(Path(job + ".json").read_text())
        fn = ca.Function.load(job)
        lib = Path(spec["lib"])
        built_with(lambda: make(fn, lib, spec["inputs"]), lib, spec["inputs"])
    finally:
        for f in (job, job + ".json"):
            if os.path.exists(f):
                os.unlink(f)
    return 0


def compiled(fn: ca.Function, cache_dir: str | Path | None = None, flags: str | None = None) -> ca.Function:
    """Return ``fn`` as an external compiled function, building it unless a verified library is cached."""
    return _load(fn.name(), compiled_path(fn, cache_dir, flags))


def compiled_library(name: str, make, identity: str, links: dict[str, Path] | None = None,
                     cache_dir: str | Path | None = None, flags: str = DEFAULT_FLAGS) -> Path:
    """One verified shared library holding every function ``make()`` returns, each under its own name
    (what ``casadi.nlpsol(name, plugin, library)`` loads), built unless cached.

    ``identity``: an exact identity of those functions supplied by the caller (a hash of what they are
    built from), in place of their serialized graphs, which cost more to build and serialize than the
    library saves; ``make`` is called only to build. ``links``: the compiled libraries (`compiled_path`)
    the functions call, by function name; their paths and sha256 are part of the key, so a rebuilt
    dependency rebuilds this library too."""
    links = {k: Path(v).resolve() for k, v in sorted((links or {}).items())}
    inputs = {"format": SIDECAR_FORMAT, "name": name, **toolchain(), "flags": flags, "graph_sha256": identity,
              "links": {k: [str(v), _sha256(v)] for k, v in links.items()}}
    lib = _library(_cache(cache_dir), inputs)
    if verify(lib, inputs) is None:
        return lib
    return _built(make(), lib, inputs, tuple(str(v) for v in links.values()))


if __name__ == "__main__":  # the background build (`start_background_build`)
    sys.exit(run_background_job(sys.argv[1], lambda fn, lib, inputs: _make([fn], lib, inputs)))
