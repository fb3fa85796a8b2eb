# @package _global_
# Table I (paper §IV): UR5 waypoints as §IV states it (protocol=paper: effort-only cost, configs/protocol/),
# proportion of solved instances over 10 seeds, for the paper's rows (method = solver x integrator: IDDP, the
# suite's default; IDDP exactly as §II states it; Croco) and four time steps: 6 x 4 x 10 = 240 runs.
# The same runs feed Table II (seed 0) and Table III (energy residual).
#   python -m runners.solve -m +experiment=table1                        # all cores (joblib)
#   python -m runners.solve -m +experiment=table1 hydra/launcher=slurm   # a SLURM cluster
#   python -m runners.solve -m +experiment=table1 seed='range(20)' dt=0.01,0.025   # your own grid
# Finished runs are cached in records_dir: an interrupted sweep re-run computes only what is missing.
defaults:
  - override /problem: ur5_waypoints
  - override /hydra/launcher: local   # joblib, n_jobs=-1 (all cores); configs/hydra/launcher/

verbose: false   # no per-iteration lines in a sweep: one summary line per run + the progress line
replay: mujoco   # replay every plan in MuJoCo (Table 4); not part of the record key

hydra:
  sweeper:
    params:
      protocol: paper            # the reading of the task the tables show (runners/reporting/tables.py:PROTOCOL)
      method: ${methods:paper}   # every configs/method/*.yaml with table_row.group: paper (runners/methods.py)
      dt: 0.01,0.02,0.05,0.1
      seed: range(10)
