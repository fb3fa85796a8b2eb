import os as _os

# The solvers do many tiny dense operations per stage: a multithreaded BLAS only adds
# contention there (measured: 10x slower backward pass with the default thread pool).
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from runners.methods import register_resolver as _register_resolver

_register_resolver()  # ${methods:<group>} in any configuration composed by a runner or a test
