# @package _global_
# Peer solvers (not in the paper) on the Table I grid: mim-solvers CSQP (hard constraints, explicit
# dynamics), CasADi IPOPT and FATROP on the implicit transcription, our DDP, and IDDP with a feasible rollout
# (the suite's variant, solver=iddp_feasible). 10 methods x 4 dt x 10 seeds = 400 runs.
defaults:
  - table1

hydra:
  sweeper:
    params:
      method: ${methods:peer}   # every configs/method/*.yaml with table_row.group: peer (runners/methods.py)
