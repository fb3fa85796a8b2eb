"""`solvers/numba_cache.py`: numba's cache directory follows the content of every solver source, so an edited
kernel is never loaded with a loop compiled against its old version."""
import os
import time

import numba

from solvers import numba_cache


def _sources(tmp_path, monkeypatch):
    src = tmp_path / "solvers"
    src.mkdir()
    for name in ("iddp_kernels.py", "iddp_loop.py"):
        (src / name).write_text(f"# {name}\n")
    monkeypatch.setattr(numba_cache, "SOURCES", src)
    return src


def test_the_directory_changes_with_any_solver_source(tmp_path, monkeypatch):
    src = _sources(tmp_path, monkeypatch)
    first = numba_cache.cache_dir({})
    assert first.parent == src / "__pycache__" and first.name.startswith("iddp-")
    assert numba_cache.cache_dir({}) == first  # unchanged sources: the same cache
    (src / "iddp_kernels.py").write_text("# iddp_kernels.py, edited\n")  # a kernel, not the loop's own file
    assert numba_cache.cache_dir({}) != first
    (src / "iddp_kernels.py").write_text("# iddp_kernels.py\n")
    assert numba_cache.cache_dir({}) == first


def test_a_given_base_is_kept_and_an_inherited_directory_is_not_nested(tmp_path, monkeypatch):
    _sources(tmp_path, monkeypatch)
    mine = numba_cache.cache_dir({"NUMBA_CACHE_DIR": str(tmp_path / "mine")})
    assert mine.parent == tmp_path / "mine"
    assert numba_cache.cache_dir({"NUMBA_CACHE_DIR": str(mine)}) == mine  # a sweep worker's inherited variable


def test_the_running_numba_reads_the_directory():
    assert numba.config.CACHE_DIR == os.environ["NUMBA_CACHE_DIR"] == str(numba_cache.cache_dir())


def test_old_directories_beyond_keep_are_pruned(tmp_path, monkeypatch):
    src = _sources(tmp_path, monkeypatch)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(numba.core.config, "reload_config", lambda: None)  # leave this process's numba alone
    base = src / "__pycache__"
    old = []
    for i in range(5):
        d = base / f"iddp-{i:016x}"
        d.mkdir(parents=True)
        t = time.time() - 100 + i
        os.utime(d, (t, t))
        old.append(d)
    current = numba_cache.configure()
    kept = sorted(p.name for p in base.glob("iddp-*"))
    assert kept == sorted(p.name for p in old[-(numba_cache.KEEP - 1):])  # the current one is created by numba
    assert current.parent == base
