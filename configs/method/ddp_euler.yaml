# @package _global_
# Our penalty-based FDDP (solvers/ddp.py, Crocoddyl's algorithm on the shared OCP) + the euler integrator.
# A method is a (solver, integrator) pair; `method=ddp_euler` is the same run as
# `solver=ddp integrator=euler` (same record key: the method name is not part of it).
defaults:
  - override /solver: ddp
  - override /integrator: euler
