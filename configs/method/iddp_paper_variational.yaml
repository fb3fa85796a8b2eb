# @package _global_
# IDDP exactly as the paper's §II states it (configs/solver/iddp_paper.yaml) + variational: Table I-III row 4, the
# paper's method measured as it is, beside the suite's default (rows 1-2); also rows of the robustness experiment.
defaults:
  - override /solver: iddp_paper
  - override /integrator: variational
table_row: {label: "IDDP (paper §II)", integrator_label: Variational, group: paper, order: 4}
