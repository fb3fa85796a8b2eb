# @package _global_
# Crocoddyl (FDDP, waypoints as w_g penalties) + semi-implicit Euler: Table I-III row 3.
# A method is a (solver, integrator) pair; `method=croco_euler` is the same run as
# `solver=crocoddyl_fddp integrator=euler` (same record key: the method name is not part of it).
defaults:
  - override /solver: crocoddyl_fddp
  - override /integrator: euler
# how the tables show this method (runners/reporting/tables.py reads it; not part of any record): the row label, the
# integrator column, the group (paper: the paper's rows of Tables I-III | peer: the report's extra rows), the order
table_row: {label: "Croco", integrator_label: Euler, group: paper, order: 5}
