# @package _global_
# IDDP exactly as the paper's §II states it (configs/solver/iddp_paper.yaml) + constrained variational integrator
# (eq. 31): the Solo tasks as the paper ran them, Fig. 2's run (configs/experiment/figure2.yaml).
defaults:
  - override /solver: iddp_paper
  - override /integrator: variational_constrained
