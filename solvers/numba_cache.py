"""Where numba keeps the solvers' compiled loops: a directory keyed on the content of every solver source.

numba (0.68) keys a cached function on its own file's content and bytecode only, not on the jitted functions it
calls from other files: `iddp_filter_loop.solve_loop` compiled against one `iddp_kernels.merit_slope_kernel` kept
running that kernel from the cache after the kernel was edited (measured 2026-12-22, a cache hit after the edit).
A checkout updated by `git pull` would run stale kernels the same way. So the cache directory carries a hash of
all `solvers/*.py`: any change of a solver source starts a fresh cache (one compilation, about a minute for the
IDDP loops), and an unchanged checkout keeps loading its cache.

The base directory is ``$NUMBA_CACHE_DIR`` when set (numba's own variable), else ``solvers/__pycache__``; the hash
directory under it is ``iddp-<hash>``, exported as ``NUMBA_CACHE_DIR`` so that sweep workers load the same cache.
Older ``iddp-*`` directories under the default base beyond the `KEEP` most recent are removed."""
from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

SOURCES = Path(__file__).resolve().parent
#: hash directories kept under the default base (the current one and the most recent others)
KEEP = 3
_PREFIX = "iddp-"


def source_hash() -> str:
    """SHA-256 (16 hex digits) of the names and contents of every ``solvers/*.py``."""
    h = hashlib.sha256()
    for path in sorted(SOURCES.glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir(environ=os.environ) -> Path:
    """The numba cache directory of this checkout's sources: ``<base>/iddp-<hash>``."""
    given = environ.get("NUMBA_CACHE_DIR")
    if given:
        base = Path(given)
        if base.name.startswith(_PREFIX):  # set by this module (here or in a parent process): its base
            base = base.parent
    else:
        base = SOURCES / "__pycache__"
    return base / f"{_PREFIX}{source_hash()}"


def _prune(base: Path, current: Path) -> None:
    others = sorted((p for p in base.glob(f"{_PREFIX}*") if p.is_dir() and p != current),
                    key=lambda p: p.stat().st_mtime, reverse=True)
    for old in others[KEEP - 1:]:
        shutil.rmtree(old, ignore_errors=True)


def configure() -> Path:
    """Point numba (imported or not yet) at `cache_dir` and export it; returns it."""
    where = cache_dir()
    os.environ["NUMBA_CACHE_DIR"] = str(where)
    if "numba" in sys.modules:  # numba read its configuration at import: make it read the variable again
        from numba.core import config

        config.reload_config()
    if where.parent == SOURCES / "__pycache__" and where.parent.is_dir():
        try:
            _prune(where.parent, where)
        except OSError:  # another process pruning at the same time
            pass
    return where
