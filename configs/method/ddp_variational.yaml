# @package _global_
# Our penalty-based FDDP (solvers/ddp.py, Crocoddyl's algorithm on the shared OCP) + the variational integrator
# (implicit: the rollout solves F(x, u, y) = 0 for y by Newton-Raphson at every stage).
# A method is a (solver, integrator) pair; `method=ddp_variational` is the same run as
# `solver=ddp integrator=variational` (same record key: the method name is not part of it).
defaults:
  - override /solver: ddp
  - override /integrator: variational
# how the tables show this method (runners/reporting/tables.py reads it; not part of any record): the row label, the
# integrator column, the group (paper: the paper's rows of Tables I-III | peer: the report's extra rows), the order
table_row: {label: "DDP (ours)", integrator_label: Variational, group: peer, order: 10}
