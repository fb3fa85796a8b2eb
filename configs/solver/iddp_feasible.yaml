# IDDP with a feasible rollout (solvers/iddp.py: NonlinearRollout). The backward pass is the paper's
# eq. (17); what changes is the step:
#   rollout: nonlinear        trial points follow the feedback policy through F(x, u, y) = 0 (Newton per
#                             stage), so every iterate is dynamically feasible; Armijo on the AL merit
#                             along that path, with the path's own slope
#   multiplier_update: primal path/terminal multipliers = lambda^k + mu c at the new point; the costates
#                             keep their Newton step
#   mu_dynamics_factor: 1e4   the dynamics rows are penalised 1e4 x harder in eq. (17), so the step's
#                             linearised dynamics match the rollout's
#   dynamics_row_scaling: jacobian   each dynamics row scaled to the largest row's |dF/dy| at the first
#                             iterate: the variational integrator's momentum rows and kinematic rows are
#                             1.7-430x apart at 10 ms (Euler: all 1, no change). paper/PROTOCOL.md, fifth round
#   rho_update: unit_ratio    the proximal weight rho from the full step's actual/predicted merit decrease
#                             (trust-region rule) instead of x0.1 after every accepted step: the crawls at
#                             variational/100 ms were full steps raising the merit 10^3x. paper/PROTOCOL.md, sixth round
# Needs F(x, u, .) = 0 to be solvable for the next state: not Solo-8 (over-determined contact rows).
defaults:
  - iddp_paper
  - _self_
rollout: nonlinear
multiplier_update: primal
mu_dynamics_factor: 1.0e+4
dynamics_row_scaling: jacobian
rho_update: unit_ratio
