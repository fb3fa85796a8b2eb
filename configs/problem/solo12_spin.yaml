# Solo-12 "spin" (paper §IV, Fig. 5). Feet held at their standing positions (z = 0) by the
# constrained variational integrator: run with integrator=variational_constrained. Choices in
# paper/PROTOCOL.md ("Variational integrators and Solo tasks").
_target_: problems.solo12_spin.build
T: 1.5                  # horizon [s]; with dt = 0.02 (recommended): N = 75 and IDDP converges in 24 iterations
yaw_times: [0.5, 1.0]   # times of the +yaw and -yaw targets [s] (T/3, 2T/3; on the grid of dt = 0.01, 0.02, 0.05, 0.1)
yaw: 0.3                # amplitude of the base yaw targets [rad] (hard, free-flyer tangent row yaw)
control_weight: 1.0     # running effort cost 1/2 w |u|^2 dt on the 12 joint torques
velocity_weight: 0.01   # running regularization 1/2 w |v|^2 dt on all 18 velocity coordinates
base_weight: 100.0      # running cost 1/2 w |(q (-) q0)[0:5]|^2 dt keeping base position, roll, pitch (0 = off)
tolerance: 1.0e-6       # a hard constraint is met when |r|_inf <= tolerance (defines `success`)
