# IDDP exactly as the paper's §II states it: linear rollout (eq. 13), Armijo on the primal augmented
# Lagrangian (eq. 23), one penalty mu for every row with mu_0 = 10, BCL outer loop, multipliers moved by
# the Newton step (lambda + alpha dlambda). These are also solvers/iddp.py:IDDPOptions' defaults, and this
# file documents every option of IDDP: the suite's default `solver=iddp` (configs/solver/iddp.yaml) and the
# presets iddp_feasible build on it. The tables keep a row of this method beside the default's.
# The paper has no inequality constraints: on a task with limits the box treatment (box_model) is the
# suite's (paper/PROTOCOL.md, "Limits").
_target_: solvers.iddp.IDDP
compile: true         # generate C for the stage functions, cached in ~/.cache/iddp-bench (IDDP_BENCH_CACHE); gcc -O1, or -O0
                      # above 200 000 instructions (problems/codegen.py). First use per robot+integrator+task costs 5-15 s
                      # (UR5), 30-50 s (Solo, -O0; then 0.8-2.3x the speed of false, CasADi's virtual machine, which the
                      # Solo experiments use); each build is printed as [codegen]
max_iter: 500
tol_primal: 1.0e-8    # eta*: ||c||_inf, dynamics included
tol_dual: 1.0e-6      # eps*: ||grad L||_inf
mu_init: 10.0         # AL penalty weight mu_0 (paper convention: L + mu/2 ||c||^2)
mu_factor: 10.0
mu_max: 1.0e+8
rho_init: 1.0e-8      # primal proximal weight (eq. 22)
rho_increase: 10.0    # factor on rho when a stage KKT matrix has the wrong inertia (or, without restoration, the line search fails)
rho_decrease: 0.1     # factor on rho after an accepted step (rho_update: always); solver=iddp: IPOPT's 8 and 1/3
rho_update: always    # after an accepted step: always (rho x 0.1, the paper's) | unit_ratio (x 0.1 after a full step;
                      # after a shortened one, a trust-region test of the full step: r = actual / predicted merit
                      # decrease at alpha = 1; rho x 10 if r < rho_ratio_low, x 0.1 if r > rho_ratio_high, else kept;
                      # on problems with inequality rows (limits) the paper's rule: the box kinks set r, not rho)
                      # | step_length (Crocoddyl's rule: rho x rho_increase after a step accepted at alpha <=
                      # rho_alpha_low, x rho_decrease at alpha >= rho_alpha_high, else kept; solver=iddp's)
rho_ratio_low: 0.1
rho_ratio_high: 0.5
rho_alpha_low: 0.01   # rho_update=step_length: Crocoddyl's th_stepInc
rho_alpha_high: 0.5   # rho_update=step_length: Crocoddyl's th_stepDec
box_model: predicted  # problems with limits: the box rows' piece in eq. (17): predicted (re-chosen at the step's predicted
                      # point, backward pass again until the pieces repeat) | current (the semismooth linearization at the iterate)
box_model_passes: 5   # box_model=predicted: at most this many extra backward passes per step
exact_hessian: true   # lambda . F'' terms (eq. 9); false = Gauss-Newton
merit: al             # al (eq. 23) | pdal (primal-dual AL)
line_search: armijo   # armijo (backtracking on the merit, eq. 23) | filter (IPOPT's filter on theta = ||c|| and f, linear
                      # rollout only; solvers/filter_line_search.py; the default solver=iddp)
filter_theta_norm: l1 # line_search=filter: the norm of theta, l1 (IPOPT's) | l2 (the norm whose square restoration minimizes)
filter_theta_max_factor: 1.0e+4  # line_search=filter: theta_max = factor * max(1, theta at the first iterate) (IPOPT: 1e4)
filter_max_resets: 0  # line_search=filter: IPOPT's filter reset heuristic, at most this many resets per solve (IPOPT: 5; 0 = off)
filter_reset_trigger: 5  # line_search=filter: reset after this many successive iterations whose last rejected trial was
                      # rejected by the filter alone (it decreased theta or f enough against the iterate) (IPOPT: 5)
soc_max: 4            # line_search=filter: second-order corrections of a rejected full step (IPOPT's default)
filter_fallback: true # line_search=filter: when the filter accepts no step, the merit's Armijo test decides
filter_restoration: false  # line_search=filter: when no rho <= rho_max passes the inertia test or no step is accepted,
                      # IPOPT's feasibility restoration phase (solvers/feasibility_restoration.py), then fresh multipliers
filter_restoration_hessian: gauss_newton  # filter_restoration: the model of 1/2 ||c||^2 in a restoration step, gauss_newton
                      # (C^T C) | exact (C^T C + sum_i c_i c_i'': two more derivative evaluations per restoration step)
filter_restoration_multiplier_max: 0.0  # filter_restoration: also restore (at theta > theta_min) when |lambda|_inf exceeds this
                      # at the iterate (a degenerate linearization, e.g. near a kinematic singularity); 0 = off
proximal_center: bcl  # bcl (lambda^k, mu by the BCL rule, paper II-C) | every_step (lambda^k <- lambda each iteration,
                      # mu = mu_init throughout: SQP with the dual regularization 1/mu)
hessian_multipliers: current   # current (eq. 9) | estimate (lambda^k + mu c)
backend: numba        # numba (compiled kernels + fused CasADi calls) | numpy (the straightforward reference; same iterates)
threads: 1            # threads of the compiled loop's stage derivatives (eq. 9; contiguous blocks of stages, the same
                      # outputs bit for bit on any count): 2 on a 2-core machine halves their time in a single solve;
                      # keep 1 in sweeps (their jobs already share the cores). The Python loop uses one thread
loop: compiled        # compiled: the whole solve in one numba call that calls the compiled stage functions (solvers/iddp_loop.py,
                      # and solvers/iddp_filter_loop.py for line_search filter;
                      # the Python loop's iterates bit for bit), used when compile, backend numba, the linear rollout and no
                      # limits, row scalings, estimated multipliers or verbose printing; otherwise, and with python, the Python loop
rollout: linear       # linear (eq. 13, the paper's) | nonlinear (feasible: F = 0 solved along the policy; solver=iddp_feasible)
multiplier_update: newton   # newton (lambda + alpha dlambda, eq. 13) | primal (path rows: lambda^k + mu c)
mu_dynamics_factor: 1.0     # the dynamics rows' penalty is mu_dynamics_factor x mu (1: one mu for all rows, the paper)
dynamics_row_scaling: none  # none | jacobian (each dynamics row scaled to the largest row's |dF/dy| at the first iterate)
