# IPOPT (CasADi nlpsol) on the implicit transcription with hard constraints. See solvers/nlp.py.
_target_: solvers.nlp.Ipopt
max_iter: 500   # IPOPT max_iter
tol: 1.0e-8     # IPOPT tol (its default; scaled NLP error)
graph: mx       # mx = one call per stage (fast setup) | sx = inlined scalar graph (slow setup, faster iterations)
options: {}     # extra IPOPT options, e.g. {linear_solver: mumps, print_level: 5}
