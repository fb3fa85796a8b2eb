# Implicit DDP (paper §II). Defaults documented in solvers/iddp.py:IDDPOptions.
_target_: solvers.iddp.IDDP
compile: false        # compile the stage derivative functions to C (cached on disk)
max_iter: 500
tol_primal: 1.0e-8    # eta*: ||c||_inf, dynamics included
tol_dual: 1.0e-6      # eps*: ||grad L||_inf
mu_init: 10.0         # AL penalty weight mu_0 (paper convention: L + mu/2 ||c||^2)
mu_factor: 10.0
mu_max: 1.0e+8
rho_init: 1.0e-8      # primal proximal weight (eq. 22)
exact_hessian: true   # lambda . F'' terms (eq. 9); false = Gauss-Newton
merit: al             # al (eq. 23) | pdal (primal-dual AL)
hessian_multipliers: current   # current (eq. 9) | estimate (lambda^k + mu c)
