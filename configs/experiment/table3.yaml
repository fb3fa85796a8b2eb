# @package _global_
# Table III (paper §IV): mean (std) of the energy residual |dE_m - W| over the 10 UR5 instances.
# Exactly the runs of table1 (cached once table1 ran); only the table differs (runners/reporting/tables.py).
defaults:
  - table1
