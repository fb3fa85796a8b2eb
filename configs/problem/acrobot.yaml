# Acrobot swing-up (paper §IV, Fig. 1): only the elbow is actuated.
_target_: problems.acrobot.build
T: 1.0                # horizon [s]
control_weight: 1.0   # weight of the running effort cost 1/2 w |u|^2 dt
tolerance: 1.0e-6
