# @package _global_
# Fig. 5 (paper §IV): Solo-12 "spin", IDDP + constrained variational integrator, Δt = 20 ms: the
# motion behind paper/figures/figure5_solo12_spin.png (runners/physics/motion_figures.py --paper), replayed in MuJoCo.

defaults:
  - override /problem: solo12_spin
  - override /hydra/launcher: local

verbose: false
replay: mujoco   # the Solo replay in MuJoCo (feet on the ground: foot slip) for the report
solver:
  compile: false  # the CasADi VM: compiled (Solo-12's derivatives are built at -O0 in 30-50 s) measured 0.8-2.3x
                  # the VM's speed on this VM, with the machine's load (paper/PROTOCOL.md, Code generation)

hydra:
  sweeper:
    params:
      method: iddp_variational_constrained
      dt: 0.02
      seed: 0
