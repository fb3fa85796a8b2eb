# Variational integrator (paper eq. 29): discrete Euler-Lagrange with the trapezoidal
# discrete Lagrangian, controls as virtual work dt*B*u; state (q, v), v = backward discrete velocity
_target_: integrators.variational.VariationalIntegrator
