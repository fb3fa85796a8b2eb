import os as _os

# The solvers do many tiny dense operations per stage: a multithreaded BLAS only adds
# contention there (measured: 10x slower backward pass with the default thread pool).
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# numba's disk cache keyed on every solver source (numba does not notice an edited kernel in another file)
from solvers import numba_cache as _numba_cache  # noqa: E402

_numba_cache.configure()
