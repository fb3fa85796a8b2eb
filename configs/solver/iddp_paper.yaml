# IDDP exactly as the paper's §II states it: linear rollout (eq. 13), Armijo on the primal augmented
# Lagrangian (eq. 23), one penalty mu for every row with mu_0 = 10, BCL outer loop, multipliers moved by
# the Newton step (lambda + alpha dlambda). Today these are also `solver=iddp`'s defaults; this preset
# pins them so that tables keep a row of the paper's method whatever the default becomes.
# The paper has no inequality constraints: on a task with limits the box treatment (box_model) is the
# suite's and is inherited from iddp.yaml (paper/PROTOCOL.md, "Limits").
defaults:
  - iddp
  - _self_
rollout: linear
multiplier_update: newton
mu_dynamics_factor: 1.0
merit: al
mu_init: 10.0
line_search: armijo
proximal_center: bcl
