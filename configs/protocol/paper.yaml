# @package _global_
# protocol=paper — the UR5 task as §IV states it: "We impose a terminal position and null velocity of the
# end-effector of the UR5, as well as the end-effector passing through given waypoints p0, p1 [...] This is
# formulated as a hard constraint", with a running cost on the control effort only (no joint-velocity term).
# Everything else as the task's YAML (q0, waypoint sampling, horizon). paper/PROTOCOL.md, "Protocols".
defaults:
  - override /problem: ur5_waypoints
protocol_name: paper
problem:
  velocity_weight: 0.0
