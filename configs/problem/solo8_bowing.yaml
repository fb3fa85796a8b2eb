# Solo-8 "bowing" (paper §IV, Figs. 2 and 4). Feet held at their standing positions (z = 0) by the
# constrained variational integrator: run with integrator=variational_constrained. Choices in
# paper/PROTOCOL.md ("Variational integrators and Solo tasks").
_target_: problems.solo8_bowing.build
T: 1.0                  # horizon [s]; with dt = 0.02 (recommended): N = 50 and IDDP converges in 27 iterations
bow_time: 0.5           # time of the bow target [s] (T/2; on the grid of dt = 0.01, 0.02, 0.05, 0.1)
bow_depth: 0.05         # base lowered by this much at bow_time [m] (hard, free-flyer tangent row z)
bow_pitch: 0.2          # base pitched nose-down by this much at bow_time [rad] (hard, tangent row pitch)
control_weight: 1.0     # running effort cost 1/2 w |u|^2 dt on the 8 joint torques
velocity_weight: 0.01   # running regularization 1/2 w |v|^2 dt on all 14 velocity coordinates
tolerance: 1.0e-6       # a hard constraint is met when |r|_inf <= tolerance (defines `success`)
