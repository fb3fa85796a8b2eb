# @package _global_
# Robustness of IDDP on the UR5 task (issue: "IDDP solves the paper's UR5 task as the paper states it"):
# protocols x time steps x {the default IDDP, the paper's §II IDDP, IDDP with a feasible rollout} x {Euler, variational} x seeds.
#   python -m runners.solve -m +experiment=robustness                      # seeds 0-9: 2 x 6 x 4 x 10 = 480 runs
#   python -m runners.solve -m +experiment=robustness seed='range(100,200)'  # the held-out seed set
#   python -m runners.solve -m +experiment=robustness hydra/launcher=slurm   # on a cluster
#   python -m runners.solve -m +experiment=robustness method=iddp_feasible_euler protocol=paper   # one row
# References on the same protocols: python -m runners.solve -m +experiment=peers protocol=paper,workspace
defaults:
  - override /problem: ur5_waypoints
  - override /hydra/launcher: local

verbose: false

hydra:
  sweeper:
    params:
      protocol: paper,workspace
      method: iddp_euler,iddp_variational,iddp_paper_euler,iddp_paper_variational,iddp_feasible_euler,iddp_feasible_variational
      dt: 0.01,0.02,0.05,0.1
      seed: range(10)
