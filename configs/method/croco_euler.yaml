# @package _global_
# Crocoddyl (FDDP, waypoints as w_g penalties) + semi-implicit Euler: Table I-III row 3.
# A method is a (solver, integrator) pair; `method=croco_euler` is the same run as
# `solver=crocoddyl_fddp integrator=euler` (same record key: the method name is not part of it).
defaults:
  - override /solver: crocoddyl_fddp
  - override /integrator: euler
