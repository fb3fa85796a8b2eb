# @package _global_
# Figure 2 (paper §IV): IDDP + constrained variational integrator (eq. 31, contact forces in the state) on the
# Solo-8 "bowing" task: the paper's §II method (the figure's run) and the default solver=iddp (claim C6 judges both).
# The paper gives no time step: dt = 0.02 s, the one
# paper/PROTOCOL.md recommends (N = 50; "converged in 27 iterations", the paper says "about 30").
defaults:
  - override /problem: solo8_bowing
  - override /hydra/launcher: local

verbose: false
replay: mujoco   # the Solo replay in MuJoCo (feet on the ground: foot slip) for the report
solver:
  compile: false  # the CasADi VM: compiled (Solo-8's derivatives are built at -O0 in 30-50 s) measured 0.8-2.3x
                  # the VM's speed on this VM, with the machine's load (paper/PROTOCOL.md, Code generation)

hydra:
  sweeper:
    params:
      method: iddp_paper_variational_constrained,iddp_variational_constrained   # the figure: the first (§II); claim C6: both
      dt: 0.02
      seed: 0
