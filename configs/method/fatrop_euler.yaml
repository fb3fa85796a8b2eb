# @package _global_
# CasADi FATROP on the implicit transcription + semi-implicit Euler: peer, not in the paper.
# A method is a (solver, integrator) pair; `method=fatrop_euler` is the same run as
# `solver=fatrop integrator=euler` (same record key: the method name is not part of it).
defaults:
  - override /solver: fatrop
  - override /integrator: euler
