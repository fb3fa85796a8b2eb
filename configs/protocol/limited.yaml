# @package _global_
# protocol=limited — protocol=paper (effort-only running cost) on a robot that can execute the plan: the
# UR5's torque, joint-speed and joint-position limits from its URDF as hard boxes at every running stage
# (configs/limits/urdf.yaml). The paper leaves inequalities to future work; this protocol is the suite's.
# Horizon 1.5 s (waypoints at 0.5 s and 1.0 s, on every grid of the Table-I sweep): with T = 1 s the
# joint-speed limits make some instances infeasible (IPOPT: Infeasible_Problem_Detected on seeds 0 and 2
# at dt = 50 ms; at T = 1.5 s it solves seeds 0-9). `protocol=paper limits=urdf` keeps T = 1 s.
# paper/PROTOCOL.md, "Protocols" and "Limits".
defaults:
  - override /problem: ur5_waypoints
  - override /limits: urdf
protocol_name: limited
problem:
  velocity_weight: 0.0
  T: 1.5
  waypoint_times: [0.5, 1.0]
