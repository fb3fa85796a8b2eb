# @package _global_
# IDDP exactly as the paper's §II states it (configs/solver/iddp_paper.yaml) + euler: Table I-III row 3, the
# paper's method measured as it is, beside the suite's default (rows 1-2); also rows of the robustness experiment.
defaults:
  - override /solver: iddp_paper
  - override /integrator: euler
table_row: {label: "IDDP (paper §II)", integrator_label: Euler, group: paper, order: 3}
