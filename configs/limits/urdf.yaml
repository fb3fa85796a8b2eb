# @package _global_
# limits=urdf — the UR5's joint limits as hard inequality constraints at every running stage, with any
# protocol (e.g. `protocol=workspace limits=urdf`; protocol=limited is `paper` with these):
#   effort    |u_i| <= effort_limit_i       (URDF effortLimit: 150 150 150 28 28 28 N m)
#   velocity  |v_i| <= velocity_limit_i     (URDF velocityLimit: 3.15 3.15 3.15 3.2 3.2 3.2 rad/s)
#   position  position_lower <= q <= position_upper (URDF: +-2 pi, elbow +-pi)
# A value left null is the URDF's (Pinocchio's model); override one with e.g. problem.velocity_limit=[2,2,2,2,2,2].
# problems/ur5_waypoints.py:build; paper/PROTOCOL.md, "Limits".
problem:
  limits: [effort, velocity, position]
  effort_limit: null     # [N m], 6 entries > 0
  velocity_limit: null   # [rad/s], 6 entries > 0
  position_lower: null   # [rad], 6 entries
  position_upper: null   # [rad], 6 entries
