"""The physics check: the MuJoCo twin of a robot, the replay of plans in it, motion figures and the Rerun
log (`python -m runners.physics.<module>`)."""
