# @package _global_
# Our penalty-based FDDP (solvers/ddp.py, Crocoddyl's algorithm on the shared OCP) + the rk4 integrator.
# A method is a (solver, integrator) pair; `method=ddp_rk4` is the same run as
# `solver=ddp integrator=rk4` (same record key: the method name is not part of it).
defaults:
  - override /solver: ddp
  - override /integrator: rk4
# how the tables show this method (runners/reporting/tables.py reads it; not part of any record): the row label, the
# integrator column, the group (paper: the paper's rows of Tables I-III | peer: the report's extra rows), the order
table_row: {label: "DDP (ours)", integrator_label: RK4, group: peer, order: 9}
