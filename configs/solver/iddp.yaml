# IDDP, the suite's default (paper/PROTOCOL.md, "The default: a twelfth round"): the paper's method
# (configs/solver/iddp_paper.yaml, which documents every option) made a filter SQP. The backward pass is the
# paper's eq. (17), the rollout the paper's linear one (eq. 13, multiple shooting); what changes is how a step
# is accepted (rounds eight to eleven of PROTOCOL.md, where this was `solver=iddp_filter`):
#   proximal_center: every_step   lambda^k <- lambda at every iteration, mu fixed: no BCL inner problem; the step is
#                                 the Newton (SQP) step of the KKT system with the dual regularization 1/mu
#   mu_init: 1.0e+8               so 1/mu = 1e-8, close to an exact constraint linearization (with restoration:
#                                 workspace held-out 743/800 against 717/800 at 1e6; paper 799/800 against 796/800)
#   line_search: filter           IPOPT's filter on (theta, phi = f), its constants and switching rule
#                                 (solvers/filter_line_search.py)
#   filter_theta_norm: l2         theta = ||c||_2, the norm whose square restoration minimizes, in place of IPOPT's
#                                 ||c||_1 (PROTOCOL.md, "An eleventh round")
#   filter_theta_max_factor: 100  theta_max = 100 max(1, theta_0) in place of IPOPT's 1e4 for ||c||_1: with ||c||_2 and the
#                                 residual spread over the 18N + 9 rows, IPOPT's l1 bound reads ~2e2-2e3 theta_0 here;
#                                 runs under 1e4 ran off to ||c|| ~ 1e3 (PROTOCOL.md, "An eleventh round")
#   filter_max_resets: 5          IPOPT's filter reset heuristic (max_filter_resets 5, filter_reset_trigger 5): after 5
#                                 successive iterations whose last rejected trial only the filter rejected, the filter
#                                 is emptied, at most 5 times (PROTOCOL.md, "An eleventh round")
#   soc_max: 4 (iddp_paper's)     IPOPT's second-order corrections of a rejected full step
#   filter_fallback: true (iddp_paper's)   when the filter accepts no step length the AL merit's Armijo test decides
#   filter_restoration: true      IPOPT's restoration phase when no step can be computed (no rho <= rho_max
#                                 passes the inertia test) or accepted: Levenberg-Marquardt steps on ||c||^2
#                                 (filter_restoration_hessian: exact, Newton's model of it, with sum_i c_i c_i'')
#                                 until the filter accepts the point, then fresh multipliers and rho = rho_init
#                                 (solvers/feasibility_restoration.py; PROTOCOL.md, "A ninth round")
#   filter_restoration_multiplier_max: 1.0e+6   restoration also when |lambda|_inf exceeds this at an infeasible
#                                 iterate (a degenerate linearization near a kinematic singularity; PROTOCOL.md,
#                                 "A tenth round"; |lambda|_inf <= 522 at 60 solved UR5 runs, median 24)
#   rho_increase: 8, rho_decrease: 0.333   IPOPT's inertia-correction factors (kappa_w^+ = 8, kappa_w^- = 1/3) in
#                                 place of x10 / x0.1: rho stays within 8x of the smallest value that passes the
#                                 inertia test, so steps stay nearer Newton steps (PROTOCOL.md, "A tenth round")
#   rho_update: step_length       Crocoddyl's regularization rule in place of the paper's (rho x rho_decrease after
#                                 every accepted step): rho x 8 after a step accepted at alpha <= 0.01, x 1/3 at
#                                 alpha >= 0.5, kept in between (rho_alpha_low, rho_alpha_high: Crocoddyl's
#                                 th_stepInc, th_stepDec). A step cut to 2^-8 means the model of eq. (17) is far off
#                                 at the full step; the proximal term (eq. 22) then shortens the next one instead of
#                                 the line search (acrobot, euler, T = 1 s, 50 ms: 133 -> 69 iterations; UR5 workspace
#                                 seed 5, 100 ms: solved in 93; PROTOCOL.md, "A thirteenth round")
# The paper's method as §II states it stays `solver=iddp_paper` and has its own rows in every table.
# Tasks with limits (box rows) need the Armijo line search: solver=iddp_paper or solver=iddp_feasible.
# On the UR5 tasks euler_inverse (Euler's rows in inverse-dynamics form, the same trajectories as euler) needs
# fewer iterations than euler's forward-dynamics rows; `method=iddp_euler` uses it (PROTOCOL.md).
defaults:
  - iddp_paper
  - _self_
proximal_center: every_step
mu_init: 1.0e+8
line_search: filter
filter_theta_norm: l2
filter_theta_max_factor: 100.0
filter_max_resets: 5
filter_restoration: true
filter_restoration_hessian: exact
filter_restoration_multiplier_max: 1.0e+6
rho_increase: 8.0
rho_decrease: 0.3333333333333333
rho_update: step_length
