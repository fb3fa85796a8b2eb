# @package _global_
# protocol=regularized — the suite's earlier default reading of the UR5 task: the paper's constraints, plus
# a small running joint-velocity cost (0.1 x dt x 1/2 |v|^2) that the paper does not state. Equal to the
# task's YAML defaults; named so that tables can say which reading they show. paper/PROTOCOL.md, "Protocols".
defaults:
  - override /problem: ur5_waypoints
protocol_name: regularized
problem:
  velocity_weight: 0.1
