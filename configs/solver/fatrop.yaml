# FATROP (CasADi nlpsol, structure_detection=auto) on the implicit transcription. See solvers/nlp.py.
_target_: solvers.nlp.Fatrop
max_iter: 500   # FATROP max_iter
tol: 1.0e-8     # FATROP tol
graph: mx       # mx = one call per stage (fast setup) | sx = inlined scalar graph
options: {}     # extra FATROP options (passed under nlpsol's "fatrop" dict)
