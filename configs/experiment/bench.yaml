# `make bench` (runners/bench.py): per-iteration and time-to-solution of every solver on the
# same instances, measured in one process, interleaved, after a warm-up. Not a Hydra multirun:
# read by runners/bench.py (`python -m runners.bench [--quick]`).
bench:
  problem: ur5_waypoints
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  dts: [0.01, 0.02, 0.05, 0.1]
  repeats: 3                # timed repetitions per (instance, solver); the median is reported
  reference: croco_euler    # ratios are against this entry, measured in the same run
  methods: [paper, peer]    # the entries: every configs/method/*.yaml of these table_row groups (runners/methods.py);
                            # `entries: {label: {solver, integrator, options}}` instead lists them by hand
  options: {}               # per-method solver overrides, e.g. {ddp_euler: {compile: true}}
  slow_entries: [ipopt_euler, ipopt_variational, fatrop_euler, fatrop_variational]   # one repetition and seeds 0-4 only
  scaling:                  # time per iteration vs N on UR5 seed 0 with the task's T (dt = T / N)
    entries: [iddp_euler, iddp_paper_euler, iddp_variational, croco_euler]   # the default IDDP and the paper's §II one
    N: [10, 20, 50, 100, 200, 500, 1000]
  solo:                     # IDDP on the Solo tasks (no peer supports the contact transcription); threads: the
                            # compiled path's solver.threads counts (1 is the default), repeats: timed runs (median)
    - {problem: solo8_bowing, integrator: variational_constrained, dt: 0.02, threads: [1, 2], repeats: 5}
    - {problem: solo12_spin, integrator: variational_constrained, dt: 0.02, threads: [1, 2], repeats: 5}
  quick:                    # `--quick`: a first look in about a minute
    seeds: [0, 1]
    dts: [0.01, 0.1]
    repeats: 2
    scaling_N: [10, 100, 300, 1000]
