"""The code-generation cache loads only libraries it can verify; anything else is rebuilt, never loaded.

A tiny CasADi function keeps every build well under a second. Builds are counted by wrapping
the compile step and loads by wrapping `codegen._load` (which still loads): the wrapper
records the sha256 of the file at the moment it is handed to ``casadi.external``.
"""
import hashlib
import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from problems import codegen

X = np.array([1.0, 2.0])


def tiny(scale: float) -> ca.Function:
    """``f(x) = scale·x + 1``: exact in binary floating point at X, so equality is the right check."""
    x = ca.SX.sym("x", 2)
    return ca.Function("f", [x], [scale * x + 1])


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def spy(monkeypatch):
    """Counts builds; lists the sha256 of every library handed to casadi.external."""
    log = {"builds": 0, "loaded": []}
    compile_, load = codegen._compile, codegen._load

    def counting_compile(*args, **kwargs):
        log["builds"] += 1
        return compile_(*args, **kwargs)

    def recording_load(name, lib):
        log["loaded"].append(sha(Path(lib)))
        return load(name, lib)

    monkeypatch.setattr(codegen, "_compile", counting_compile)
    monkeypatch.setattr(codegen, "_load", recording_load)
    return log


def library(cache: Path, fn: ca.Function) -> Path:
    return cache / f"{fn.name()}_{codegen.cache_key(fn)}.so"


def test_valid_cache_is_loaded_without_rebuild(tmp_path, spy):
    fn = tiny(2.0)
    assert np.array_equal(np.asarray(codegen.compiled(fn, tmp_path)(X)).ravel(), [3.0, 5.0])
    lib = library(tmp_path, fn)
    side = json.loads(codegen.sidecar_path(lib).read_text())
    assert side["inputs"] == codegen.key_inputs(fn) and side["sha256"] == sha(lib)
    left = [p for p in tmp_path.iterdir() if p.suffix not in (".so", ".json") and p.name != ".locks"]
    assert not left, "no temporary left behind"
    assert np.array_equal(np.asarray(codegen.compiled(fn, tmp_path)(X)).ravel(), [3.0, 5.0])
    assert spy["builds"] == 1 and spy["loaded"] == [side["sha256"]] * 2


@pytest.mark.parametrize("damage", ["flip", "truncate"])
def test_corrupted_library_is_rebuilt_not_loaded(tmp_path, spy, damage):
    fn = tiny(2.0)
    codegen.compiled(fn, tmp_path)
    lib = library(tmp_path, fn)
    good = sha(lib)
    data = bytearray(lib.read_bytes())
    if damage == "flip":
        mid = len(data) // 2
        data[mid:mid + 64] = bytes(b ^ 0xFF for b in data[mid:mid + 64])
    else:
        data = data[: len(data) // 2]
    lib.write_bytes(bytes(data))
    bad = sha(lib)
    codegen.compiled(fn, tmp_path)
    assert spy["builds"] == 2, "the damaged library was rebuilt"
    assert bad not in spy["loaded"] and spy["loaded"] == [good, good], "only verified bytes were loaded"
    assert sha(lib) == good  # builds are reproducible: the rebuild restores the very same bytes


def _forged_sidecar(kind: str, planted: Path, inputs: dict) -> dict | None:
    if kind == "no sidecar":
        return None
    if kind == "wrong sha256":  # names the right inputs, but not the planted file's hash
        return {"inputs": inputs, "sha256": "0" * 64}
    other = dict(inputs, **({"compiler_version": "clang version 17.0.6"} if kind == "other compiler"
                            else {"machine": "aarch64", "system": "Darwin"}))
    return {"inputs": other, "sha256": sha(planted)}  # a genuine sidecar of a library built elsewhere


@pytest.mark.parametrize("kind", ["no sidecar", "wrong sha256", "other compiler", "other platform"])
def test_foreign_library_under_the_key_is_rebuilt_not_loaded(tmp_path, spy, kind):
    """A valid library of *another* function (3x+1) planted under f's key: loading it would give 3x+1."""
    fn, impostor = tiny(2.0), tiny(3.0)
    codegen.compiled(impostor, tmp_path / "elsewhere")
    lib = library(tmp_path / "cache", fn)
    lib.parent.mkdir()
    lib.write_bytes(library(tmp_path / "elsewhere", impostor).read_bytes())
    planted = sha(lib)
    side = _forged_sidecar(kind, lib, codegen.key_inputs(fn))
    if side is not None:
        codegen.sidecar_path(lib).write_text(json.dumps(side))
    out = codegen.compiled(fn, tmp_path / "cache")
    assert np.array_equal(np.asarray(out(X)).ravel(), [3.0, 5.0]), "the planted 3x+1 was executed"
    assert spy["builds"] == 2 and planted not in spy["loaded"][1:]
    assert codegen.verify(lib, codegen.key_inputs(fn)) is None


def test_key_names_compiler_platform_and_flags(monkeypatch):
    fn = tiny(2.0)
    base = codegen.toolchain()
    assert set(base) == {"compiler", "compiler_version", "machine", "system", "python_abi", "casadi"}
    assert Path(base["compiler"]).is_absolute() and base["compiler_version"] != "unknown"
    key = codegen.cache_key(fn)
    assert codegen.cache_key(tiny(2.0)) == key  # the same graph, rebuilt: the same key
    assert codegen.cache_key(tiny(3.0)) != key
    assert codegen.cache_key(fn, flags="-O3") != key
    for field, value in [("compiler", "/usr/bin/clang"), ("compiler_version", "gcc 13.1.0"), ("machine", "aarch64"),
                         ("system", "Darwin"), ("python_abi", "cpython-312-x86_64-linux-gnu"), ("casadi", "3.6.0")]:
        monkeypatch.setattr(codegen, "toolchain", lambda v=value, f=field: {**base, f: v})
        assert codegen.cache_key(fn) != key, field


def test_a_second_process_waits_for_the_build_in_progress_and_loads_it(tmp_path):
    """While a library's lock is held (here by the test, building it), another process that needs the library
    waits instead of compiling it again, and then loads the build it waited for."""
    import subprocess
    import sys
    import time

    fn = tiny(4.0)
    lib = library(tmp_path, fn)
    child = ("import numpy as np; from problems import codegen; from tests.problems.test_codegen_cache import tiny, X; "
             f"print(np.asarray(codegen.compiled(tiny(4.0), {str(tmp_path)!r})(X)).ravel().tolist())")
    root = Path(__file__).resolve().parents[2]
    with codegen.exclusive(codegen.lock_path(tmp_path, lib.stem)):
        proc = subprocess.Popen([sys.executable, "-c", child], cwd=root, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        time.sleep(3.0)  # the child has imported CasADi and reached the lock by now
        assert proc.poll() is None, "the other process did not wait for the lock"
        assert not lib.exists()
        codegen._build([fn], lib, codegen.key_inputs(fn))
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert out.strip() == "[5.0, 9.0]"
    assert "[codegen] built" not in err, "the waiting process compiled the library again"


def nonlinear() -> ca.Function:
    """Trigonometric, exponential and rational terms with many shared subexpressions: enough for the optimizer
    to reorder, combine and keep values in registers, if it were allowed to change the arithmetic."""
    x = ca.SX.sym("x", 6)
    y = x
    for k in range(12):
        y = ca.tanh(ca.sin(y * (1.0 + 0.1 * k)) + ca.exp(-y * y) / (1.0 + ca.cos(ca.sum1(y)) ** 2)
                    + 0.3 * ca.vertcat(y[1:], y[0]) * y)  # bounded: every output stays finite
    return ca.Function("g", [x], [y, ca.hessian(ca.sumsqr(y), x)[0]])


def test_a_large_function_is_built_at_large_flags_then_its_fast_library_in_the_background(tmp_path, monkeypatch):
    """Above LARGE_FUNCTION: the first call builds the LARGE_FLAGS library and starts the BACKGROUND_FLAGS build in a
    detached process; once it has published, the next call returns that library. Both compute bit-equal outputs
    (the same IEEE operations in the same order; no -ffast-math), so switching changes no iterate."""
    fn = nonlinear()
    monkeypatch.setattr(codegen, "LARGE_FUNCTION", fn.n_instructions() - 1)
    monkeypatch.setenv(codegen.BACKGROUND_ENV, "1")
    first = codegen.compiled_path(fn, tmp_path)
    assert json.loads(codegen.sidecar_path(first).read_text())["inputs"]["flags"] == codegen.LARGE_FLAGS
    assert len(codegen.BACKGROUND_BUILDS) == 1
    codegen.wait_background_builds()
    second = codegen.compiled_path(fn, tmp_path)
    assert second != first and not codegen.BACKGROUND_BUILDS  # loaded, nothing more to build
    assert json.loads(codegen.sidecar_path(second).read_text())["inputs"]["flags"] == codegen.BACKGROUND_FLAGS
    assert not list(tmp_path.glob(".*.job*"))  # the background process removed its job files
    rng = np.random.default_rng(3)
    slow, fast = codegen._load("g", first), codegen._load("g", second)
    for _ in range(20):
        x = rng.uniform(-2.0, 2.0, 6)
        for a, b in zip(slow(x), fast(x)):
            assert np.isfinite(np.asarray(a)).all() and np.array_equal(np.asarray(a), np.asarray(b))
    assert np.array_equal(np.asarray(fast(x)[0]), np.asarray(fn(x)[0]))  # and the virtual machine's


def test_background_builds_can_be_turned_off_and_the_switch_is_checked(tmp_path, monkeypatch):
    fn = tiny(3.0)
    monkeypatch.setattr(codegen, "LARGE_FUNCTION", 0)
    monkeypatch.setenv(codegen.BACKGROUND_ENV, "0")
    lib = codegen.compiled_path(fn, tmp_path)
    assert json.loads(codegen.sidecar_path(lib).read_text())["inputs"]["flags"] == codegen.LARGE_FLAGS
    assert not codegen.BACKGROUND_BUILDS and not list(tmp_path.glob(".*.job*"))
    monkeypatch.setenv(codegen.BACKGROUND_ENV, "yes")
    with pytest.raises(ValueError, match="IDDP_BENCH_BACKGROUND_BUILDS must be 0 or 1, got 'yes'"):
        codegen.compiled_path(fn, tmp_path)
