# @package _global_
# protocol=workspace — "we pick waypoints randomly from the workspace" (§IV) read literally: waypoints are
# end-effector positions of configurations drawn from U(-pi, pi)^6 around q = 0, the arm starts at q = 0
# at rest, and "null velocity of the end-effector" is the 6-D end-effector twist at T. Effort-only cost as
# in protocol=paper. paper/PROTOCOL.md, "Protocols".
defaults:
  - override /problem: ur5_waypoints
protocol_name: workspace
problem:
  velocity_weight: 0.0
  q0: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  waypoint_spread: 3.14159
  terminal_rest: ee_velocity
