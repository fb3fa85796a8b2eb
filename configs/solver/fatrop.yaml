# FATROP (CasADi nlpsol, structure_detection=auto) on the implicit transcription. See solvers/nlp.py.
_target_: solvers.nlp.Fatrop
max_iter: 500          # FATROP max_iter
tol: 1.0e-8            # FATROP tol
graph: mx              # mx = one call per stage (fast setup) | sx = inlined scalar graph
derivatives: library   # library = every NLP function from the OCP's stage functions, compiled into one cached
                       #   library nlpsol loads (solvers/nlp_derivatives.py; needs compile: true)
                       #   | casadi = nlpsol differentiates the graph (CasADi's VM)
compile: true          # C code generation of the OCP's stage functions (cached on disk, shared with IDDP's)
cache_dir: null        # where compiled functions are cached (null: IDDP_BENCH_CACHE or ~/.cache/iddp-bench/casadi)
options: {}            # extra FATROP options (passed under nlpsol's "fatrop" dict)
