# @package _global_
# iddp_filter (configs/solver/iddp_filter.yaml) + variational: rows of the robustness experiment (paper/PROTOCOL.md).
defaults:
  - override /solver: iddp_filter
  - override /integrator: variational
