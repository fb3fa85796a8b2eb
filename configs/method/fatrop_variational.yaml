# @package _global_
# CasADi FATROP on the implicit transcription + variational integrator: peer, not in the paper.
# A method is a (solver, integrator) pair; `method=fatrop_variational` is the same run as
# `solver=fatrop integrator=variational` (same record key: the method name is not part of it).
defaults:
  - override /solver: fatrop
  - override /integrator: variational
