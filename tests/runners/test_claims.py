"""runners.reporting.claims: each verdict flips exactly where its rule (paper/PROTOCOL.md) says, on synthetic run tables."""
import math

import numpy as np
import pandas as pd
import pytest
from omegaconf import OmegaConf

from runners import records

from runners.reporting import claims, collect
from runners.reporting.claims import DOES_NOT_HOLD, HOLDS, NOT_RUN, PARTLY

METHOD = {"iddp_euler": ("iddp", "euler_inverse"), "iddp_variational": ("iddp", "variational"),
          "croco_euler": ("crocoddyl_fddp", "euler"), "croco_rk4": ("crocoddyl_fddp", "rk4"),
          "acrobot": ("iddp", "variational"), "solo": ("iddp", "variational_constrained")}
DTS = (0.01, 0.02, 0.05, 0.1)
SEEDS = range(10)


def run(method, dt, seed, *, protocol=None, converged=True, cost=1.0, power=5.0, iterations=20,
        problem="ur5_waypoints", extra=None, date="2026-01-01T00:00:00+00:00", solver=None,
        integrator=None) -> dict:
    """One row as `runners.reporting.collect.load_records` gives it (the columns the claims read); ``method``
    as the default reading sees it (`configs/claims.yaml`), ``solver`` / ``integrator`` replace its pair."""
    s, integ = METHOD[method]
    s, integ = solver or s, integrator or integ
    over = {**({"protocol": protocol} if protocol else {}), **(extra or {})}
    name = records.run_name(problem, integ, s, dt, seed, over or None)
    return {"key": f"{name}@{date}", "run_name": name, "problem": problem, "solver": s, "integrator": integ,
            "dt": dt, "seed": seed, "status": "converged" if converged else "max_iter", "success": converged,
            "solver_converged": converged, "iterations": iterations, "cost": cost, "power_residual": power,
            "energy_residual": power * dt, "date": date}


def frame(rows) -> pd.DataFrame:
    return pd.DataFrame(rows)


def cfg(**over):
    c = claims.load_config()
    for k, v in over.items():
        OmegaConf.update(c, k, v)
    return c


def result(df, claim, protocol="regularized", config=None, traces=None, reading="default"):
    out = [r for r in claims.evaluate(df, config or cfg(), traces) if r.claim == claim
           and (r.protocol == protocol or r.protocol == claims.TASK_DEFAULT)
           and r.reading in (reading, claims.NO_READING)]
    assert len(out) == 1
    return out[0]


def iddp_grid(fail=0, protocol=None, skip=()):
    """Both IDDP rows on 4 Δt × 10 seeds (80 runs); the first ``fail`` of them do not converge."""
    rows = [run(m, dt, s, protocol=protocol) for m in ("iddp_euler", "iddp_variational") for dt in DTS
            for s in SEEDS if (m, dt) not in skip]
    for r in rows[:fail]:
        r.update(solver_converged=False, success=False, status="max_iter")
    return frame(rows)


# -- C1 ----------------------------------------------------------------------------------------------

def test_c1_every_instance_80_of_80_holds_79_partly_71_does_not():
    r = result(iddp_grid(0), "C1")
    assert (r.verdict, r.n, r.measurement) == (HOLDS, 80, "solver_converged 80/80")
    assert r.interval == "[0.95, 1.00]"  # Wilson: 80/80 -> [0.954, 1]
    assert result(iddp_grid(1), "C1").verdict == PARTLY  # 79/80 = 0.9875 >= 0.9
    assert result(iddp_grid(8), "C1").verdict == PARTLY  # 72/80 = 0.9
    assert result(iddp_grid(9), "C1").verdict == DOES_NOT_HOLD  # 71/80 < 0.9
    assert result(iddp_grid(1), "C1", config=cfg(**{"C1.partly_min_rate": 0.99})).verdict == DOES_NOT_HOLD


def test_c1_needs_every_dt_and_counts_only_its_protocol():
    incomplete = iddp_grid(0, skip={("iddp_variational", 0.1)})
    r = result(incomplete, "C1")
    assert r.verdict == PARTLY and "grid incomplete" in r.measurement
    paper = iddp_grid(0, protocol="paper")
    assert result(paper, "C1", "paper").verdict == HOLDS
    assert result(paper, "C1", "regularized").verdict == NOT_RUN
    assert result(paper, "C1", "workspace").verdict == NOT_RUN
    # runs with another override next to the protocol, other seeds, other problems are not the claim's
    noise = [run("iddp_euler", 0.1, 0, protocol="paper", converged=False, extra={"solver.max_iter": 3}),
             run("iddp_euler", 0.1, 100, protocol="paper", converged=False),
             run("iddp_euler", 0.1, 1, protocol="paper", converged=False, problem="acrobot")]
    assert result(pd.concat([paper, frame(noise)]), "C1", "paper").verdict == HOLDS
    # the newest record of an instance is the one that counts
    newer = run("iddp_euler", 0.1, 3, protocol="paper", converged=False, date="2026-02-01T00:00:00+00:00")
    assert result(pd.concat([paper, frame([newer])]), "C1", "paper").measurement == "solver_converged 79/80"
    # the paper's §II method (solver=iddp_paper; its Euler row integrates euler's rows) is the other reading:
    # its runs count there and not for the default, and the default's Euler row is euler_inverse
    sec2 = frame([run(m, dt, s, protocol="paper", solver="iddp_paper", integrator="euler" if m == "iddp_euler" else None)
                  for m in ("iddp_euler", "iddp_variational") for dt in DTS for s in SEEDS])
    assert result(sec2, "C1", "paper", reading="paper_II").verdict == HOLDS
    assert result(sec2, "C1", "paper").verdict == NOT_RUN
    assert result(paper, "C1", "paper", reading="paper_II").verdict == NOT_RUN
    euler_rows = paper.assign(integrator=paper["integrator"].replace("euler_inverse", "euler"))
    assert result(euler_rows, "C1", "paper").measurement == "solver_converged 40/40; grid incomplete"


def test_protocol_of_name():
    assert collect.protocol_of_name("ur5_waypoints-euler-iddp-dt0.1-seed0") == "regularized"
    assert collect.protocol_of_name("ur5_waypoints-euler-iddp-dt0.1-seed0[protocol=paper]") == "paper"
    assert collect.protocol_of_name("ur5_waypoints-euler-iddp-dt0.1-seed0[protocol=paper,solver.max_iter=3]") is None
    assert collect.protocol_of_name("ur5_waypoints-euler-iddp-dt0.1-seed0[solver.max_iter=3]") is None


# -- C2 ----------------------------------------------------------------------------------------------

def croco_grid(rk4_fails, euler_fails_100ms):
    rows = []
    for dt, k in zip(DTS, rk4_fails):
        rows += [run("croco_rk4", dt, s, converged=s >= k) for s in SEEDS]
    rows += [run("croco_euler", dt, s, converged=not (dt == 0.1 and s < euler_fails_100ms)) for dt in DTS for s in SEEDS]
    return frame(rows)


def test_c2_monotone_and_euler_failures():
    r = result(croco_grid([3, 4, 4, 7], 2), "C2")  # the paper's Table I
    assert r.verdict == HOLDS and r.n == 80
    assert r.measurement.startswith("RK4 failures 3/10, 4/10, 4/10, 7/10 (10, 20, 50, 100 ms)") and "Euler at 100 ms 2/10" in r.measurement
    assert result(croco_grid([3, 5, 4, 7], 2), "C2").verdict == PARTLY  # a drop 0.5 -> 0.4: not monotone
    assert result(croco_grid([3, 5, 4, 7], 2), "C2", config=cfg(**{"C2.monotone_slack": 0.1})).verdict == HOLDS
    assert result(croco_grid([4, 4, 4, 4], 2), "C2").verdict == PARTLY  # flat: not "more as Δt grows"
    assert result(croco_grid([3, 4, 4, 7], 0), "C2").verdict == PARTLY  # Euler never fails at 100 ms
    assert result(croco_grid([7, 4, 4, 3], 0), "C2").verdict == DOES_NOT_HOLD
    assert result(iddp_grid(0), "C2").verdict == NOT_RUN  # no Croco run under the protocol
    only_euler = croco_grid([3, 4, 4, 7], 2)
    only_euler = only_euler[only_euler["integrator"] == "euler"]
    r = result(only_euler, "C2")
    assert r.verdict == PARTLY and r.parts["RK4 fails more as Δt grows"] == NOT_RUN


# -- C3 ----------------------------------------------------------------------------------------------

def cost_grid(delta_euler, delta_var=None, croco_converged=True, seeds=SEEDS):
    """IDDP costs spread over 1..10 by seed; Croco's = IDDP-Euler's + ``delta`` on the same instance."""
    delta_var = delta_euler if delta_var is None else delta_var
    rows = []
    for dt in DTS:
        for s in seeds:
            base = 1.0 + s
            rows += [run("iddp_euler", dt, s, cost=base), run("iddp_variational", dt, s, cost=base + delta_euler - delta_var),
                     run("croco_euler", dt, s, cost=base + delta_euler, converged=croco_converged)]
    return frame(rows)


def test_c3_paired_cost_differences():
    r = result(cost_grid(0.1), "C3")
    # paired: every instance 0.1 lower, although the costs spread over 1..10 (unpaired intervals would overlap)
    assert r.verdict == HOLDS and r.n == 80
    assert r.values["iddp_euler < croco_euler"].median == pytest.approx(0.1)
    assert result(cost_grid(-0.1), "C3").verdict == DOES_NOT_HOLD
    assert result(cost_grid(0.1, delta_var=-0.1), "C3").verdict == PARTLY  # variational above Croco
    # half the instances above, half below by the same amount: the interval holds 0 -> inconclusive
    mixed = cost_grid(0.1)
    flip = (mixed["solver"] == "crocoddyl_fddp") & (mixed["seed"] < 5)
    mixed.loc[flip, "cost"] -= 0.2
    rm = result(mixed, "C3")
    assert rm.verdict == PARTLY and set(rm.parts.values()) == {"mixed"}
    # a failed run has no optimum: Croco never converged -> nothing to compare
    assert result(cost_grid(0.1, croco_converged=False), "C3").verdict == NOT_RUN
    assert result(cost_grid(0.1, croco_converged=False), "C3",
                  config=cfg(**{"C3.require_converged": False})).verdict == HOLDS
    # fewer shared instances than min_pairs: inconclusive
    few = cost_grid(0.1, seeds=[0])
    few = few[few["dt"] <= 0.02]
    assert result(few, "C3").verdict == PARTLY
    assert result(few, "C3", config=cfg(min_pairs=2)).verdict == HOLDS


def test_bootstrap_interval_is_seeded_and_covers_the_median():
    x = np.random.default_rng(5).normal(1.0, 1.0, 40)
    a = claims.bootstrap_interval(x, seed=0)
    assert a == claims.bootstrap_interval(x, seed=0)
    assert claims.bootstrap_interval(x, np.mean, seed=0) != claims.bootstrap_interval(x, np.mean, seed=1)
    assert a[0] < np.median(x) < a[1]
    assert claims.bootstrap_interval(np.full(7, 2.0)) == (2.0, 2.0)
    assert all(math.isnan(v) for v in claims.bootstrap_interval([]))


# -- C4 ----------------------------------------------------------------------------------------------

def power_grid(iddp=5.0, croco=10.0, var_large=3.0, var=5.0):
    rows = []
    for dt in DTS:
        for s in SEEDS:
            jitter = 0.01 * s  # instance-to-instance spread, shared by every method
            rows += [run("iddp_euler", dt, s, power=iddp + jitter),
                     run("iddp_variational", dt, s, power=(var_large if dt == 0.1 else var) + jitter),
                     run("croco_euler", dt, s, power=croco + jitter, converged=s != 0)]  # failed runs count too
    return frame(rows)


def test_c4_below_croco_and_lowest_at_large_dt():
    r = result(power_grid(), "C4")
    assert r.verdict == HOLDS and all(v == "yes" for v in r.parts.values())
    assert r.n == 80 + 10 + 10  # two pairs over the grid + the two comparisons at 100 ms
    # variational above IDDP-Euler at 100 ms (still below Croco): partly
    r = result(power_grid(var_large=6.0), "C4")
    assert r.verdict == PARTLY and r.parts["iddp_variational < iddp_euler at 100 ms"] == "no"
    # Croco below both IDDP rows, variational not lowest: does not hold
    assert result(power_grid(croco=1.0, var_large=6.0), "C4").verdict == DOES_NOT_HOLD
    # records made before the power residual existed: nothing to compare
    assert result(power_grid().assign(power_residual=np.nan), "C4").verdict == NOT_RUN
    # the work–energy balance can be asked for instead (a config key)
    assert result(power_grid(), "C4", config=cfg(**{"C4.metric": "energy_residual"})).verdict == HOLDS


# -- C5, C6 -----------------------------------------------------------------------------------------------

def test_c5_acrobot_converges():
    ok = frame([run("acrobot", 0.1, 0, problem="acrobot", iterations=53)])
    r = result(ok, "C5")
    assert (r.verdict, r.n, r.protocol) == (HOLDS, 1, claims.TASK_DEFAULT) and "iterations 53" in r.measurement
    assert result(frame([run("acrobot", 0.1, 0, problem="acrobot", converged=False)]), "C5").verdict == DOES_NOT_HOLD
    assert result(frame([run("acrobot", 0.05, 0, problem="acrobot")]), "C5").verdict == NOT_RUN  # other Δt
    assert result(iddp_grid(0), "C5").verdict == NOT_RUN


def solo(iterations=27, converged=True):
    return frame([run("solo", 0.02, 0, problem="solo8_bowing", iterations=iterations, converged=converged)])


def trace(primal):
    return [{"primal_residual": p, "dual_residual": 1.0, "mu": 10.0, "alpha": 1.0} for p in primal]


def test_c6_iterations_and_flat_primal():
    df = solo()
    key = df["key"].iloc[0]
    flat = trace([0.2] * 26 + [1e-3, 1e-9])  # the paper's shape: no progress until the last two iterates
    steady = trace(list(0.2 * 0.5 ** np.arange(28)))  # ours: decreases from the start
    r = result(df, "C6", traces={key: flat})
    assert r.verdict == HOLDS and "= 1 × the first" in r.measurement
    assert result(df, "C6", traces={key: steady}).verdict == PARTLY
    assert result(df, "C6", traces={key: trace([0.2] * 25 + [0.05, 1e-3, 1e-9])}).verdict == HOLDS  # 0.25 >= 0.1
    assert result(df, "C6", traces={key: trace([0.2] * 25 + [0.01, 1e-3, 1e-9])}).verdict == PARTLY  # 0.05 < 0.1
    assert result(df, "C6", traces={}).parts["primal flat until the end"] == NOT_RUN  # trace not available
    assert result(df, "C6", traces={}).verdict == PARTLY
    assert result(solo(iterations=40), "C6", traces={solo(iterations=40)["key"].iloc[0]: flat}).verdict == HOLDS
    assert result(solo(iterations=41), "C6", traces={solo(iterations=41)["key"].iloc[0]: flat}).verdict == PARTLY
    assert result(solo(converged=False), "C6", traces={key: flat}).verdict == DOES_NOT_HOLD
    assert result(iddp_grid(0), "C6").verdict == NOT_RUN


# -- the whole table ---------------------------------------------------------------------------------------

def test_every_claim_every_protocol_and_markdown():
    df = pd.concat([iddp_grid(0), croco_grid([3, 4, 4, 7], 2)], ignore_index=True)
    res = claims.evaluate(df, cfg())
    assert [(r.claim, r.protocol, r.reading) for r in res][:3] == [("C1", "regularized", "default"),
                                                                   ("C1", "regularized", "paper_II"),
                                                                   ("C1", "paper", "default")]
    # C1, C3, C4 per protocol and C5, C6 once, for each of the two readings; C2 (Crocoddyl) once per protocol
    assert len(res) == 2 * (3 * 3 + 2) + 3
    assert [r.reading for r in res if r.claim == "C2"] == [claims.NO_READING] * 3
    assert {r.verdict for r in res if r.protocol in ("paper", "workspace")} == {NOT_RUN}
    assert {r.verdict for r in res if r.reading == "paper_II"} == {NOT_RUN}  # no iddp_paper run
    md = claims.markdown(res)
    lines = md.splitlines()
    assert lines[0].startswith("| claim | the paper | protocol | IDDP | measurement | 95 % interval | n | verdict |")
    assert len(lines) == 2 + len(res)
    assert "| C1 | IDDP solves every instance" in md and "**holds**" in md and "**not run**" in md


def test_claims_read_the_collected_records(tmp_path):
    """Through the real pipeline: records written, collected, then the claims."""
    from tests.runners.test_tables import frame as collected, make_record

    recs = [make_record(m, dt, s, energy=1.0) for m in ("iddp_euler", "iddp_variational") for dt in DTS for s in SEEDS]
    df = collected(tmp_path, recs)
    r = [x for x in claims.evaluate(df) if x.claim == "C1" and x.protocol == "paper" and x.reading == "default"][0]
    assert r.verdict == HOLDS and r.n == 80


def test_cli_writes_the_claims_table(tmp_path, capsys):
    from tests.runners.test_tables import frame as collected, make_record

    recs = [make_record("iddp_euler", dt, s) for dt in DTS for s in SEEDS]
    collected(tmp_path, recs)  # writes tmp_path/rec/*.json
    out = tmp_path / "claims.md"
    assert claims.main(["--records", str(tmp_path / "rec"), "--runs", str(tmp_path / "runs.parquet"),
                        "--out", str(out)]) == 0
    text = out.read_text()
    assert text == capsys.readouterr().out.split("-> ")[0]
    assert "| C1 |" in text and "solver_converged 40/40; grid incomplete" in text  # IDDP-variational not run
    assert "no runs" in text and "no shared instance" in text


def test_cli_seed_set_is_checked(tmp_path):
    """`--seeds` is START:STOP with 0 <= START < STOP; anything else exits 2 naming the flag."""
    import contextlib
    import io

    from runners.reporting import claims as claims_cli

    for bad in ("5:3", "a:b", "3"):
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            assert claims_cli.main(["--seeds", bad, "--records", str(tmp_path), "--runs", str(tmp_path / "x.parquet"),
                                    "--out", str(tmp_path / "c.md")]) == 2
        assert "--seeds" in err.getvalue()
