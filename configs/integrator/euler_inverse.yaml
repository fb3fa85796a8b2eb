# Semi-implicit Euler (the same scheme as euler), its velocity rows in inverse-dynamics form:
# F = [(q (+) dt v+) (-) q+;  dt (B u - RNEA(q, v, (v+ - v)/dt))]  (integrators/euler.py; implicit: no shooting solver)
_target_: integrators.euler.SemiImplicitEulerInverseDynamics
