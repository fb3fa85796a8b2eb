# The claims of the paper's §IV checked by runners/reporting/claims.py: the runs each claim reads and the thresholds of
# its verdict rule. The rules themselves are written in paper/PROTOCOL.md ("Claims and verdict rules");
# change a number here and the verdicts follow, change a rule there and in runners/reporting/claims.py together.

problem: ur5_waypoints             # the task of C1-C4
dts: [0.01, 0.02, 0.05, 0.1]       # time steps of C1-C4 [s]: the paper's grid (a claim "at every dt" needs all)
seeds: {start: 0, stop: 10}        # instances of C1-C4: start <= seed < stop (0-9: the paper's "10 fixed seeds")
# named protocols (configs/protocol/), one verdict per claim each. A run belongs to protocol P when its name
# carries exactly the override `[protocol=P]`; a run without any override is `regularized` (the task's defaults)
protocols: [regularized, paper, workspace]
level: 0.95                        # confidence level of every interval (Wilson and bootstrap)
bootstrap:
  n_resamples: 2000                # resamples of the percentile bootstrap (medians of paired differences)
  seed: 0                          # numpy default_rng seed: the same runs always give the same interval
min_pairs: 3                       # a paired comparison with fewer shared instances is "inconclusive"

# rows of the claims: a run is one of these when its solver is in `solvers` and its integrator matches.
# Which solver "IDDP" is: every claim on IDDP (C1, C3-C6) is judged once per reading; a method below whose
# solvers are [IDDP] takes the reading's solver, and its integrator through the reading's `integrators` map.
readings:
  default: {solver: iddp, integrators: {euler: euler_inverse}}   # the suite's default (Table I rows 1-2; its Euler
                                                                 # row is Euler's scheme in inverse-dynamics rows)
  paper_II: {solver: iddp_paper, integrators: {}}                # IDDP exactly as §II states it (Table I rows 3-4)

methods:
  iddp_euler: {solvers: [IDDP], integrator: euler}
  iddp_variational: {solvers: [IDDP], integrator: variational}
  croco_euler: {solvers: [crocoddyl_fddp], integrator: euler}
  croco_rk4: {solvers: [crocoddyl_fddp], integrator: rk4}

C1:                                # "IDDP solves every instance at every dt" (Table I)
  methods: [iddp_euler, iddp_variational]
  scoring: solver_converged        # run column that says "solved": solver_converged (the paper's) or success
  partly_min_rate: 0.9             # below every instance but at least this proportion: "partly"

C2:                                # "Croco-RK4 fails more as dt grows; Croco-Euler fails some at 100 ms" (Table I)
  rk4: croco_rk4
  euler: croco_euler
  euler_dt: 0.1                    # [s] the time step at which Croco-Euler must fail some instance
  scoring: solver_converged        # a failure is a run whose `scoring` column is false
  monotone_slack: 0.0              # a drop of the failure rate between consecutive dt up to this still counts
                                   # as "non-decreasing" (0: none allowed)

C3:                                # "IDDP reaches a lower cost than Croco" (Table II)
  pairs: [[iddp_euler, croco_euler], [iddp_variational, croco_euler]]   # [IDDP row, Croco row]
  metric: cost                     # the task cost without penalty terms, as Table II
  require_converged: true          # only instances on which both solvers converged (a failed run has no optimum)

C4:                                # "IDDP's power residual is below Croco's, lowest with variational at large dt"
  metric: power_residual           # runners/metrics.py; records made before it existed are "not computed"
  pairs: [[iddp_euler, croco_euler], [iddp_variational, croco_euler]]   # [IDDP row, Croco row], every dt
  lowest: iddp_variational
  others: [iddp_euler, croco_euler]  # rows it must be below; Croco-RK4 is N/A in the paper's Table III
  large_dts: [0.1]                 # [s] the "large dt" of the claim
  require_converged: false         # Table III includes failed runs (the paper's 4.0e42)

C5:                                # "acrobot, variational, dt = 0.1 converges" (Fig. 1)
  problem: acrobot
  method: {solvers: [IDDP], integrator: variational}
  dt: 0.1

C6:                                # "Solo-8 bowing converges in about 30 iterations, primal flat until the end" (Fig. 2)
  problem: solo8_bowing
  method: {solvers: [IDDP], integrator: variational_constrained}
  dt: 0.02                         # [s] the figure's run (configs/experiment/figure2.yaml)
  iterations: [20, 40]             # "about 30 iterations": inclusive range
  last_iterates: 2                 # "does not improve until the last two iterates"
  flat_ratio: 0.1                  # flat: before the last iterates, ||c||inf never falls below this x its first value
