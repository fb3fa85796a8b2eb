# @package _global_
# Crocoddyl (FDDP, waypoints as w_g penalties) + RK4: Table I-III row 4.
# A method is a (solver, integrator) pair; `method=croco_rk4` is the same run as
# `solver=crocoddyl_fddp integrator=rk4` (same record key: the method name is not part of it).
defaults:
  - override /solver: crocoddyl_fddp
  - override /integrator: rk4
# how the tables show this method (runners/reporting/tables.py reads it; not part of any record): the row label, the
# integrator column, the group (paper: the paper's rows of Tables I-III | peer: the report's extra rows), the order
table_row: {label: "Croco", integrator_label: RK4, group: paper, order: 6}
