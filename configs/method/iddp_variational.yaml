# @package _global_
# IDDP (ours) + variational integrator (eq. 29): Table I-III row 2.
# A method is a (solver, integrator) pair; `method=iddp_variational` is the same run as
# `solver=iddp integrator=variational` (same record key: the method name is not part of it).
defaults:
  - override /solver: iddp
  - override /integrator: variational
