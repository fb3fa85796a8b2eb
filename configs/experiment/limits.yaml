# @package _global_
# Limits (issue "plans a real UR5 could execute"): protocol=limited (the paper's effort-only task over 1.5 s
# with the UR5's torque, joint-speed and joint-position limits as hard boxes, configs/protocol/limited.yaml)
# for IDDP (the paper's method and the feasible variant), IPOPT (native bounds) and Crocoddyl (SolverBoxFDDP
# on the torque box, the other limits as penalties): 6 methods x 4 dt x 10 seeds = 240 runs, each replayed
# in MuJoCo with the torque limits as the motors' ctrlrange. Table: paper/tables/limits.md
# (runners/reporting/limits_report.py), in the report. CSQP takes the limits as inequality constraints too, but is
# left out of this sweep: it runs to max_iter at ~245 s a run at dt = 10 ms (the whole sweep would take an
# hour more); add it with method=...,csqp_euler.
#   python -m runners.solve -m +experiment=limits
#   python -m runners.solve -m +experiment=limits seed='range(100,110)'    # other seeds
defaults:
  - override /problem: ur5_waypoints
  - override /hydra/launcher: local

verbose: false
replay: mujoco

hydra:
  sweeper:
    params:
      protocol: limited   # a sweep parameter, so that run names carry [protocol=limited]
      method: iddp_paper_euler,iddp_paper_variational,iddp_feasible_euler,iddp_feasible_variational,ipopt_euler,croco_euler
      dt: 0.01,0.02,0.05,0.1
      seed: range(10)
