# @package _global_
# iddp_feasible (configs/solver/iddp_feasible.yaml) + euler: rows of the robustness experiment (paper/PROTOCOL.md).
defaults:
  - override /solver: iddp_feasible
  - override /integrator: euler
