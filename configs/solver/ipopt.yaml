# IPOPT (CasADi nlpsol) on the implicit transcription with hard constraints. See solvers/nlp.py.
_target_: solvers.nlp.Ipopt
max_iter: 500        # IPOPT max_iter
tol: 1.0e-8          # IPOPT tol (its default; scaled NLP error)
graph: mx            # mx = one call per stage (fast setup) | sx = inlined scalar graph (slow setup, faster iterations)
derivatives: stage   # stage = gradient, Jacobian, Hessian of the Lagrangian from the OCP's stage functions
                     #   (solvers/nlp_derivatives.py) | library = the same compiled into one library nlpsol loads
                     #   | casadi = nlpsol differentiates the graph (CasADi's VM)
compile: true        # C code generation of the OCP's stage functions (cached on disk, shared with IDDP's)
cache_dir: null      # where compiled functions are cached (null: IDDP_BENCH_CACHE or ~/.cache/iddp-bench/casadi)
options: {}          # extra IPOPT options, e.g. {linear_solver: mumps, print_level: 5}
