# @package _global_
# A ~2-minute subset of table1 for `make tables QUICK=1` (the pipeline end to end, smaller numbers):
# the paper's four rows x dt in {50, 100} ms x seeds 0-1 = 16 runs (+ figure1, which make runs too).
# Its records are table1 records (same keys): a later full `make tables` reuses them.
defaults:
  - table1

hydra:
  sweeper:
    params:
      dt: 0.05,0.1
      seed: range(2)
