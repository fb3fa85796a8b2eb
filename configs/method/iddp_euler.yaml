# @package _global_
# IDDP (ours) + semi-implicit Euler: Table I-III row 1.
# A method is a (solver, integrator) pair; `method=iddp_euler` is the same run as
# `solver=iddp integrator=euler` (same record key: the method name is not part of it).
defaults:
  - override /solver: iddp
  - override /integrator: euler
