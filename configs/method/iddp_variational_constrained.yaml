# @package _global_
# IDDP (ours) + constrained variational integrator (eq. 31): Solo tasks, Fig. 2.
# A method is a (solver, integrator) pair; `method=iddp_variational_constrained` is the same run as
# `solver=iddp integrator=variational_constrained` (same record key: the method name is not part of it).
defaults:
  - override /solver: iddp
  - override /integrator: variational_constrained
