# @package _global_
# mim-solvers CSQP (hard constraints, explicit dynamics) + semi-implicit Euler: peer, not in the paper.
# A method is a (solver, integrator) pair; `method=csqp_euler` is the same run as
# `solver=csqp integrator=euler` (same record key: the method name is not part of it).
defaults:
  - override /solver: csqp
  - override /integrator: euler
