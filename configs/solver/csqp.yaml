# mim-solvers CSQP: hard task terms as equality constraints, explicit Euler. See solvers/csqp.py.
_target_: solvers.csqp.CSQP
max_iter: 500                 # SQP iteration cap
termination_tolerance: 1.0e-6 # stop when mim-solvers' KKT residual (grad, gaps, constraint l1) <= this (its default)
eps_abs: 1.0e-6               # ADMM QP absolute tolerance (mim default 1e-4; tighter for accurate steps)
eps_rel: 0.0                  # ADMM QP relative tolerance (0 = absolute only)
max_qp_iters: 1000            # ADMM iterations per QP (mim default)
use_filter_line_search: false # false = l1 merit line search; the filter diverges on UR5 from the shared guess
mu_dynamic: -1.0              # merit weight on gaps; < 0 = from the multipliers' infinity norm
mu_constraint: -1.0           # merit weight on constraint violation; < 0 = from the multipliers
nthreads: 1                   # Crocoddyl OpenMP threads over nodes
verbose: false                # mim-solvers' CallbackVerbose
