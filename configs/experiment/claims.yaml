# @package _global_
# The runs behind the claims of §IV (runners/reporting/claims.py) over a larger seed set than the paper's 10:
# the Table I grid (the paper's IDDP rows and Crocoddyl) under every named protocol of the UR5 task.
# 3 protocols x 4 methods x 4 dt x 100 seeds = 4800 runs (the claims on other tasks, C5 and C6, read the
# figure1/figure2 runs). `make claims` runs it and judges the claims on the same seeds:
#   make claims                                  # seeds 0-99 (CLAIMS_SEEDS=0:100)
#   make claims CLAIMS_SEEDS=100:200             # a held-out set
#   make claims ARGS='hydra/launcher=slurm'      # on a cluster
defaults:
  - override /problem: ur5_waypoints
  - override /hydra/launcher: local

verbose: false
replay: none   # the claims read no replay metric

hydra:
  sweeper:
    params:
      protocol: regularized,paper,workspace
      method: ${methods:paper}   # every configs/method/*.yaml with table_row.group: paper (runners/methods.py)
      dt: 0.01,0.02,0.05,0.1
      seed: range(0,100)   # make claims sets it from CLAIMS_SEEDS
