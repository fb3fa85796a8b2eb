# Semi-implicit (symplectic) Euler, written implicitly as F = phi(x,u) (-) y
_target_: integrators.euler.SemiImplicitEuler
