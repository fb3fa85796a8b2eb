# Convergence regression subset (`make regress`, run by `make test`): every axis once, fast.
# Read by runners/regress.py, which runs each sweep below as one Hydra multirun of
# runners.solve (always recomputed, into a temporary records dir) and compares the records
# with results/baseline/regress.json. Not meant for `+experiment=regress` on runners.solve.
regress:
  # IDDP runs uncompiled here: the check is about iterates, not speed, and CI starts with no
  # code-generation cache (Solo-8's derivatives take ~2 min to compile, its solve ~6 s in the VM)
  sweeps:
    # the default solver=iddp (filter SQP) and the paper's §II method (solver=iddp_paper) side by side
    - [problem=acrobot, "method=iddp_variational,iddp_paper_variational", dt=0.1, solver.compile=false]
    # (the acrobot with Euler's forward-dynamics rows and the default is tests/solvers/test_iddp_default_acrobot.py:
    # which swing-up it ends in depends on the BLAS kernels' round-off, so its cost cannot be a baseline)
    - [problem=ur5_waypoints, "method=iddp_euler,iddp_variational,iddp_paper_euler,iddp_paper_variational", "seed=0,1,2", "dt=0.05,0.1", solver.compile=false]
    - [problem=ur5_waypoints, method=croco_euler, "seed=0,1,2", "dt=0.05,0.1"]
    # the paper's task and the whole workspace (configs/protocol/) with the default; the feasible variant
    # (solver=iddp_feasible, its defaults of the sixth round, paper/PROTOCOL.md) on the paper's task
    - [problem=ur5_waypoints, "protocol=paper", "method=iddp_euler,iddp_variational,iddp_feasible_euler,iddp_feasible_variational", "seed=0,1", dt=0.1, solver.compile=false]
    - [problem=ur5_waypoints, "protocol=workspace", "method=iddp_euler,iddp_variational", "seed=0,1", dt=0.1, solver.compile=false]
    # hard boxes (protocol=limited: the UR5's limits, box_model=predicted): both Armijo IDDP presets, Euler, 100 ms
    - [problem=ur5_waypoints, protocol=limited, "method=iddp_paper_euler,iddp_feasible_euler", "seed=0,1", dt=0.1, solver.compile=false]
    - [problem=solo8_bowing, "method=iddp_variational_constrained,iddp_paper_variational_constrained", dt=0.02, solver.compile=false]
  tolerances:
    iterations_abs: 2        # iterations may grow by max(iterations_abs, ceil(iterations_rel * baseline))
    iterations_rel: 0.10
    cost_rel: 1.0e-6         # task cost may grow by at most this relative amount (successful runs)
    constraint_default: 1.0e-6   # used when a record carries no problem.tolerance
