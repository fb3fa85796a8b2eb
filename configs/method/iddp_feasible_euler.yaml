# @package _global_
# iddp_feasible (configs/solver/iddp_feasible.yaml) + euler: rows of the robustness experiment (paper/PROTOCOL.md).
defaults:
  - override /solver: iddp_feasible
  - override /integrator: euler
# how the tables show this method (runners/reporting/tables.py reads it; not part of any record): the row label, the
# integrator column, the group (paper: the paper's rows of Tables I-III | peer: the report's extra rows), the order
table_row: {label: "IDDP, feasible rollout", integrator_label: Euler, group: peer, order: 1}
