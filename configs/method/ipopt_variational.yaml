# @package _global_
# CasADi IPOPT on the implicit transcription + variational integrator: peer, not in the paper.
# A method is a (solver, integrator) pair; `method=ipopt_variational` is the same run as
# `solver=ipopt integrator=variational` (same record key: the method name is not part of it).
defaults:
  - override /solver: ipopt
  - override /integrator: variational
# how the tables show this method (runners/reporting/tables.py reads it; not part of any record): the row label, the
# integrator column, the group (paper: the paper's rows of Tables I-III | peer: the report's extra rows), the order
table_row: {label: "IPOPT", integrator_label: Variational, group: peer, order: 5}
