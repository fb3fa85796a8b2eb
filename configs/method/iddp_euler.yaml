# @package _global_
# IDDP (ours) + semi-implicit Euler: Table I-III row 1.
# A method is a (solver, integrator) pair; `method=iddp_euler` is the same run as
# `solver=iddp integrator=euler` (same record key: the method name is not part of it).
defaults:
  - override /solver: iddp
  - override /integrator: euler
# how the tables show this method (runners/reporting/tables.py reads it; not part of any record): the row label, the
# integrator column, the group (paper: the paper's rows of Tables I-III | peer: the report's extra rows), the order
table_row: {label: "IDDP", integrator_label: Euler, group: paper, order: 1}
