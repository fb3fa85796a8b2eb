# @package _global_
# Limits (issue "plans a real UR5 could execute"): protocol=limited (the paper's effort-only task over 1.5 s
# with the UR5's torque, joint-speed and joint-position limits as hard boxes, configs/protocol/limited.yaml)
# for IDDP (the paper's method and the feasible variant), IPOPT (native bounds), Crocoddyl (SolverBoxFDDP on
# the torque box, the other limits as penalties) and CSQP (inequality constraints):
# 7 methods x 4 dt x 10 seeds = 280 runs, each replayed in MuJoCo with the torque limits as the motors'
# ctrlrange. Table: paper/tables/limits.md (runners/tables.py), in the report.
#   python -m runners.solve -m +experiment=limits
#   python -m runners.solve -m +experiment=limits seed='range(100,110)'    # other seeds
defaults:
  - override /problem: ur5_waypoints
  - override /protocol: limited
  - override /hydra/launcher: local

verbose: false
replay: mujoco

hydra:
  sweeper:
    params:
      method: iddp_paper_euler,iddp_paper_variational,iddp_feasible_euler,iddp_feasible_variational,ipopt_euler,croco_euler,csqp_euler
      dt: 0.01,0.02,0.05,0.1
      seed: range(10)
