# Crocoddyl FDDP with soft penalties (paper §IV baseline, eq. 32). See solvers/crocoddyl_fddp.py.
_target_: solvers.crocoddyl_fddp.CrocoddylFDDP
penalty_weight: 600.0  # w_g: hard terms cost w_g ||r||^2 (eq. 32, no 1/2), as transcribe(hard_as_penalty=True)
variant: fddp          # fddp (SolverFDDP) | ddp (SolverDDP)
max_iter: 500          # iteration cap (paper: 500)
th_stop: 1.0e-9        # Crocoddyl's stopping threshold on its expected-improvement criterion (its default)
reg_init: null         # initial regularization; null = Crocoddyl's default
rk4_cost: node         # rk4 only: node = running cost at (x_t, u_t) like the transcription | quadrature = Crocoddyl's RK cost
nthreads: 1            # Crocoddyl OpenMP threads over nodes (1: barriers dominate small problems on shared cores)
verbose: false         # Crocoddyl's CallbackVerbose
