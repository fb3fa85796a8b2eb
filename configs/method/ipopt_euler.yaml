# @package _global_
# CasADi IPOPT on the implicit transcription + semi-implicit Euler: peer, not in the paper.
# A method is a (solver, integrator) pair; `method=ipopt_euler` is the same run as
# `solver=ipopt integrator=euler` (same record key: the method name is not part of it).
defaults:
  - override /solver: ipopt
  - override /integrator: euler
