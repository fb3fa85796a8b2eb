# Our own penalty-based DDP / FDDP (the paper's baseline re-implemented on the shared OCP:
# transcribe(hard_as_penalty=True), the same derivative code as IDDP). See solvers/ddp.py;
# defaults are Crocoddyl 3's, so `solver=ddp` and `solver=crocoddyl_fddp` run the same algorithm.
_target_: solvers.ddp.DDP
penalty_weight: 600.0    # w_g: hard terms cost w_g ||r||^2 (eq. 32, no 1/2), as crocoddyl_fddp
variant: fddp            # fddp (feasibility-driven: gaps kept open by 1-alpha) | ddp (classic: rollout closes the gaps)
hessian: residual        # cost Hessian: residual (Gauss-Newton 2 J_r^T J_r of the cost residuals, Crocoddyl's) | cost (the OCP's exact l'')
max_iter: 500            # iteration cap (paper: 500)
th_stop: 1.0e-9          # stop when |d1 + d2/2| (expected decrease of a full step) < th_stop after a step from a feasible iterate
reg_init: null           # initial regularization rho on Q_uu (and V_xx); null = reg_min (Crocoddyl)
reg_min: 1.0e-9          # rho never drops below this
reg_max: 1.0e+9          # rho reaching this ends the solve: status diverged
reg_increase: 10.0       # rho *= this after a failed Cholesky of Q_uu or a step alpha <= th_stepinc
reg_decrease: 10.0       # rho /= this after a step alpha > th_stepdec
reg_vxx: true            # also add rho*I to V_xx (Crocoddyl); false = Q_uu only
th_stepdec: 0.5          # step length above which rho decreases
th_stepinc: 0.01         # step length at or below which rho increases (also when no step is accepted)
th_acceptstep: 0.1       # accept a step when dV > th_acceptstep * dV_expected (descent prediction)
th_acceptnegstep: 2.0    # fddp: accept a step predicted as an ascent when dV > th_acceptnegstep * dV_expected
th_grad: 1.0e-12         # |d1| below this accepts any descent step (flat model)
n_alphas: 10             # line search alpha in {1, 1/2, ..., 2^(1-n_alphas)}
newton_tol: 1.0e-10      # implicit integrators (variational): |F|_inf tolerance of the per-stage Newton rollout
newton_max_iter: 50      # implicit integrators: Newton iterations per stage (a failure rejects the trial step)
backend: numba           # numba: compiled backward pass and (implicit schemes) Newton rollout, same iterates | numpy: reference code
compile: true            # compile the OCP's stage functions to C (cached on disk), as iddp's `compile`; a
                         # UR5 solve 2.7x (Euler), 10x (RK4), 2.6x (variational) faster than the CasADi VM, after
                         # a one-time build of 20-40 s per integrator
