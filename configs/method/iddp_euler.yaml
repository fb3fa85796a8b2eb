# @package _global_
# IDDP (ours, the suite's default solver=iddp) + semi-implicit Euler: Table I-III row 1.
# Euler's scheme with its velocity rows in inverse-dynamics form (integrator=euler_inverse): the same discrete
# trajectories and OCP solutions as integrator=euler, which the shooting solvers (Crocoddyl, our DDP) integrate,
# with rows linear in u and v+ and free of M(q)^-1 as the variational integrator's are (paper/PROTOCOL.md,
# "Integrators" and "The default: a twelfth round"). `method=iddp_euler` is the same run as
# `solver=iddp integrator=euler_inverse` (same record key: the method name is not part of it).
defaults:
  - override /solver: iddp
  - override /integrator: euler_inverse
# how the tables show this method (runners/reporting/tables.py reads it; not part of any record): the row label, the
# integrator column, the group (paper: the paper's rows of Tables I-III | peer: the report's extra rows), the order
table_row: {label: "IDDP", integrator_label: Euler, group: paper, order: 1}
