# @package _global_
# iddp_paper (configs/solver/iddp_paper.yaml) + euler: rows of the robustness experiment (paper/PROTOCOL.md).
defaults:
  - override /solver: iddp_paper
  - override /integrator: euler
