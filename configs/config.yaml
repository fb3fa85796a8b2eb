# Default configuration of `python -m runners.solve` (and `make run`).
# Every key is documented in README.md ("Configuration keys").
defaults:
  - problem: ur5_waypoints
  - integrator: euler
  - solver: iddp
  - method: null    # optional: a (solver, integrator) pair from configs/method/ (sets both), e.g. method=croco_rk4
  - limits: null    # optional: limits=urdf adds the UR5's torque / speed / position limits as hard boxes (configs/limits/)
  - protocol: null  # optional: a named reading of the UR5 task (configs/protocol/: paper, regularized, workspace, limited)
  - _self_

dt: 0.05          # integration time step [s]; the problem's horizon T must be a multiple of it
seed: 0           # instance seed (waypoints of ur5_waypoints); an integer
verbose: true     # one progress line every `print_every` iterations
print_every: 10
max_stages: 5000   # ceiling on N = problem.T/dt (the paper's grids and make bench use N <= 1000)
force: false      # recompute even when results/records/<key>.json holds a (non-error) record
records_dir: ${hydra:runtime.cwd}/results/records   # the records cache, one <key>.json (+ .npz) per run
replay: none      # physical check: none | mujoco (replay the solution in MuJoCo at 1 ms, with the solver's
                  # feedback gains and feedforward-only; adds `replay` metrics to the record, runners/physics/replay.py)
viz: none         # none | rerun (write trajectory.rrd next to the record; open: python -m runners.physics.view <run dir>)

# Sweeps (-m) print one progress line per finished run: done/total, failures, ETA (runners/progress.py).
hydra:
  callbacks:
    progress:
      _target_: runners.progress.SweepProgress
