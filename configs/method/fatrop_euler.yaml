# @package _global_
# CasADi FATROP on the implicit transcription + semi-implicit Euler: peer, not in the paper.
# A method is a (solver, integrator) pair; `method=fatrop_euler` is the same run as
# `solver=fatrop integrator=euler` (same record key: the method name is not part of it).
defaults:
  - override /solver: fatrop
  - override /integrator: euler
# how the tables show this method (runners/reporting/tables.py reads it; not part of any record): the row label, the
# integrator column, the group (paper: the paper's rows of Tables I-III | peer: the report's extra rows), the order
table_row: {label: "FATROP", integrator_label: Euler, group: peer, order: 6}
