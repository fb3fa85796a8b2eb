# Classic RK4 on the state manifold, written implicitly as F = phi(x,u) (-) y
_target_: integrators.rk4.RK4
