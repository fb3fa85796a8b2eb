# @package _global_
# IDDP (ours, the suite's default solver=iddp) + variational integrator (eq. 29): Table I-III row 2.
# A method is a (solver, integrator) pair; `method=iddp_variational` is the same run as
# `solver=iddp integrator=variational` (same record key: the method name is not part of it).
defaults:
  - override /solver: iddp
  - override /integrator: variational
# how the tables show this method (runners/reporting/tables.py reads it; not part of any record): the row label, the
# integrator column, the group (paper: the paper's rows of Tables I-III | peer: the report's extra rows), the order
table_row: {label: "IDDP", integrator_label: Variational, group: paper, order: 2}
