# @package _global_
# CasADi IPOPT on the implicit transcription + variational integrator: peer, not in the paper.
# A method is a (solver, integrator) pair; `method=ipopt_variational` is the same run as
# `solver=ipopt integrator=variational` (same record key: the method name is not part of it).
defaults:
  - override /solver: ipopt
  - override /integrator: variational
