# UR5 waypoints (paper §IV). Choices the paper leaves open are explained in paper/PROTOCOL.md.
_target_: problems.ur5_waypoints.build
T: 1.0                          # horizon [s]
waypoint_times: [0.3, 0.7]      # t0, t1 [s]: on the grid of every dt in the Table-I sweep
q0: [0.0, -1.2, 1.5, -1.9, -1.57, 0.0]   # initial configuration (non-singular wrist), at rest
ee_frame: tool0
waypoint_spread: 0.8            # waypoints = FK(q0 + U(-spread, spread)) [rad]
min_height: 0.05                # reject waypoints below this height [m]
effort: gravity_compensated     # running cost on u - g(q) (gravity_compensated) or on u (torque)
control_weight: 0.01            # weight of the effort cost (x dt)
velocity_weight: 0.1            # weight of the running joint-velocity cost (x dt)
terminal_rest: joint_velocity   # "at rest at T": joint_velocity (v_N = 0) or ee_velocity (6D twist = 0)
tolerance: 1.0e-6               # a hard constraint is met when |r|_inf <= tolerance (defines `success`)
initial_guess: rest             # shared first guess of every solver: rest (q0 held, gravity compensation) or
                                # waypoint_ik (cubic spline through an IK configuration of each waypoint)
