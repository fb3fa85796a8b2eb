# @package _global_
# Figure 1 (paper §IV): IDDP + variational integrator on the acrobot swing-up, dt = 0.1 s: the paper's §II method
# (the figure's run) and the suite's default solver=iddp (claim C5 judges both).
# runners/reporting/figures.py plots its primal and dual residual per iteration.
defaults:
  - override /problem: acrobot
  - override /hydra/launcher: local

verbose: false

hydra:
  sweeper:
    params:
      method: iddp_paper_variational,iddp_variational   # the figure: the first (the paper's §II method); claim C5: both
      dt: 0.1
      seed: 0
