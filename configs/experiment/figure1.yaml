# @package _global_
# Figure 1 (paper §IV): IDDP + variational integrator on the acrobot swing-up, dt = 0.1 s (one run).
# runners/reporting/figures.py plots its primal and dual residual per iteration.
defaults:
  - override /problem: acrobot
  - override /hydra/launcher: local

verbose: false

hydra:
  sweeper:
    params:
      method: iddp_variational
      dt: 0.1
      seed: 0
