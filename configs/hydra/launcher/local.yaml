# Local parallel sweeps: Hydra's joblib launcher (one process per concurrent run).
#   python -m runners.solve -m +experiment=table1 hydra.launcher.n_jobs=2
defaults:
  - joblib
n_jobs: -1              # concurrent runs; -1 = one per CPU core
prefer: processes       # loky worker processes (the solvers hold the GIL)
