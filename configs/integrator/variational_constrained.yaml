# Constrained variational integrator (paper eq. 31): DEL + dt*Dphi(q_k)^T lambda_{k+1}, phi(q_{k+1}) = 0
# for the problem's contact_frames (feet held at their positions in q0); state z = (q, v, lambda),
# lambda = contact forces [N] (world frame, 3 per foot). Needs a problem with contact_frames.
_target_: integrators.variational.ConstrainedVariationalIntegrator
