# @package _global_
# Table II (paper §IV): optimal cost of one UR5 pick-and-place instance (seed 0), the paper's four
# rows x four time steps = 16 runs. They are a subset of table1: run after it, every one is cached.
defaults:
  - table1

hydra:
  sweeper:
    params:
      seed: 0
