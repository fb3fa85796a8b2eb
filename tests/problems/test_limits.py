"""The UR5's limits as hard boxes (problem.limits): the transcription, the harness's violation
metric, the penalty / constraint forms of the peers, and IDDP against IPOPT on the limited protocol."""
from __future__ import annotations

import numpy as np
import pytest

from integrators.euler import SemiImplicitEuler
from problems import ur5_waypoints
from problems.spec import transcribe
from runners.metrics import evaluate
from solvers.crocoddyl_problem import build_problem
from solvers.result import Result

DT = 0.1
LIMITED = dict(velocity_weight=0.0, T=1.5, waypoint_times=(0.5, 1.0), limits=("effort", "velocity", "position"))


def _spec(seed=0, **kw):
    return ur5_waypoints.build(seed=seed, **{**LIMITED, **kw})


def _trajectory(spec, N, speed):
    """Every joint at constant speed ``speed`` (rad/s), the controls at 1.5x the effort limit on joint 0."""
    nv = spec.robot.nv
    xs = np.zeros((N + 1, 2 * nv))
    for k in range(N + 1):
        xs[k, :nv] = spec.q0 + speed * k * DT
        xs[k, nv:] = speed
    us = np.zeros((N, nv))
    us[:, 0] = 1.5 * spec.robot.model.effortLimit[0]
    return xs, us


def test_limits_come_from_the_urdf_and_are_overridable():
    spec = _spec()
    boxes = {t.name: t for t in spec.terms if t.inequality}
    assert set(boxes) == {"effort_limit", "velocity_limit", "position_limit"}
    m = spec.robot.model
    np.testing.assert_array_equal(boxes["effort_limit"].upper, m.effortLimit)
    np.testing.assert_array_equal(boxes["velocity_limit"].lower, -m.velocityLimit)
    np.testing.assert_array_equal(boxes["position_limit"].upper, m.upperPositionLimit)
    spec = _spec(limits=("velocity",), velocity_limit=[2.0] * 6)
    (box,) = [t for t in spec.terms if t.inequality]
    np.testing.assert_array_equal(box.upper, 2.0)


@pytest.mark.parametrize("kw, key", [(dict(limits=("speed",)), "problem.limits"),
                                     (dict(limits="velocity"), "problem.limits"),
                                     (dict(velocity_limit=[1.0] * 5), "problem.velocity_limit"),
                                     (dict(effort_limit=[0.0] * 6), "problem.effort_limit"),
                                     (dict(position_lower=[1.0] * 6, position_upper=[0.0] * 6), "problem.position_lower")])
def test_bad_limits_name_their_key(kw, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        _spec(**kw)


def test_box_rows_are_the_last_rows_with_their_bounds():
    spec = _spec()
    ocp = transcribe(spec, SemiImplicitEuler(), DT)
    assert ocp.n_inequality == 18
    labels = ocp.constraint_labels[ocp.inequality_rows]
    assert labels == ["effort_limit"] * 6 + ["velocity_limit"] * 6 + ["position_limit"] * 6
    np.testing.assert_array_equal(ocp.stage_upper[:, :6], np.tile(spec.robot.model.effortLimit, (ocp.N, 1)))
    # without limits the transcription is the equality-only one (same rows, no boxes)
    plain = transcribe(ur5_waypoints.build(seed=0, velocity_weight=0.0, T=1.5, waypoint_times=(0.5, 1.0)),
                       SemiImplicitEuler(), DT)
    assert plain.n_inequality == 0 and plain.nc == ocp.nc - 18


def test_bound_violation_is_measured_and_fails_success():
    spec = _spec()
    N = round(spec.T / DT)
    speed = 4.0  # above every velocity limit (3.15 / 3.2 rad/s)
    xs, us = _trajectory(spec, N, speed)
    res = Result(status="converged", xs=xs, us=us, iterations=1)
    m = evaluate(spec, SemiImplicitEuler(), DT, res)
    effort = 0.5 * spec.robot.model.effortLimit[0]
    assert m["constraint_errors"]["velocity_limit"] == pytest.approx(speed - 3.15, abs=1e-12)
    assert m["constraint_errors"]["effort_limit"] == pytest.approx(effort, abs=1e-9)
    assert m["max_bound_violation"] == pytest.approx(effort, abs=1e-9)
    assert m["success"] is False
    # inside the box: no violation (q stays within the position limits over 1.5 s at 1 rad/s)
    xs, us = _trajectory(spec, N, 1.0)
    us[:] = 0.0
    m = evaluate(spec, SemiImplicitEuler(), DT, Result(status="converged", xs=xs, us=us, iterations=1))
    assert m["max_bound_violation"] == 0.0
    assert m["constraint_errors"]["velocity_limit"] == 0.0


def test_penalty_and_constraint_forms_of_the_boxes_match_the_transcription():
    """Crocoddyl's QuadraticBarrier penalty = w_g‖r − Π(r)‖² of `transcribe(hard_as_penalty=True)`;
    CSQP's box rows = the OCP's box rows with the same bounds."""
    spec = _spec(limits=("velocity", "position"))
    pen = transcribe(spec, SemiImplicitEuler(), DT, hard_as_penalty=True, penalty_weight=600.0)
    croc = build_problem(spec, "euler", DT, penalty_weight=600.0)
    xs, us = _trajectory(spec, pen.N, 4.0)
    total = croc.calc(list(xs), list(us))
    expected = pen.values(xs, us).total_cost
    assert abs(total - expected) <= 1e-9 * expected
    assert expected > 600.0 * DT * pen.N * (4.0 - 3.2) ** 2  # the velocity penalty is in it
    # the torque box becomes the control limits of SolverBoxFDDP
    boxed = build_problem(_spec(limits=("effort",)), "euler", DT, control_limits=True)
    np.testing.assert_array_equal(boxed.runningModels[0].u_ub, spec.robot.model.effortLimit)
    cons = build_problem(spec, "euler", DT, hard_as="constraint")
    m = cons.runningModels[3]
    ub = np.asarray(m.differential.constraints.constraints["velocity_limit"].constraint.ub)
    np.testing.assert_array_equal(ub[6:], spec.robot.model.velocityLimit)
    assert np.isinf(ub[:6]).all()


@pytest.fixture(scope="module")
def limited_solutions():
    from solvers.iddp import IDDP
    from solvers.nlp import Ipopt

    out = {}
    for seed in SAME_MINIMUM:
        spec = _spec(seed=seed)
        out[seed] = {name: solver.solve_problem(spec, SemiImplicitEuler(), DT) for name, solver in
                     (("iddp", IDDP(compile=False)), ("ipopt", Ipopt(tol=1e-10, compile=False)))}
        out[seed]["spec"] = spec
    return out


#: instances on which IDDP and IPOPT, from the shared guess, land in the same local minimum at Δt = 0.1
#: (measured with IDDP's defaults, box_model=predicted: seeds 3, 4, 5, 9 agree to 1e-4; seeds 0, 1, 6, 7, 8
#: end in different minima (seed 0: 1.913 against 1.803), both feasible: the problem is not convex, and the
#: limits table reports those differences; with box_model=current seeds 0, 4, 5, 9 agreed)
SAME_MINIMUM = (4, 5)


@pytest.mark.parametrize("seed", SAME_MINIMUM)
def test_iddp_meets_the_limits_and_matches_ipopt(limited_solutions, seed):
    """Both solve the instance to 1e-6 with every bound met; their costs agree to 1e-4 (relative):
    the same KKT point, reached through two different treatments of the boxes (projection in the
    AL vs. interior point)."""
    sols = limited_solutions[seed]
    spec = sols["spec"]
    metrics = {k: evaluate(spec, SemiImplicitEuler(), DT, sols[k]) for k in ("iddp", "ipopt")}
    for name, m in metrics.items():
        assert m["success"], (name, m["constraint_errors"])
        assert m["max_bound_violation"] <= 1e-6
    ci, cp = metrics["iddp"]["cost"], metrics["ipopt"]["cost"]
    assert abs(ci - cp) <= 1e-4 * abs(cp), (ci, cp)
    # some limit is active at the solution (else the test would not exercise the boxes)
    ocp = transcribe(spec, SemiImplicitEuler(), DT)
    b = ocp.values(sols["iddp"].xs, sols["iddp"].us).c[:, ocp.inequality_rows]
    assert np.min(np.minimum(ocp.stage_upper - b, b - ocp.stage_lower)) < 1e-6


# -- the limits table (runners/reporting/limits_report.py) --------------------------------------------------------

def _record(solver, seed, success, cost, bound=0.0, protocol="limited", speed=0.0):
    name = f"ur5_waypoints-euler-{solver}-dt0.1-seed{seed}" + (f"[protocol={protocol}]" if protocol else "")
    return {"run_name": name, "config": {"problem": "ur5_waypoints", "solver": solver, "integrator": "euler",
                                          "dt": 0.1, "seed": seed},
            "success": success, "status": "converged" if success else "max_iter", "cost": cost, "iterations": 10 + seed,
            "max_bound_violation": bound, "provenance": {"date": "2026-12-17"},
            "replay": {"feedback": {"replay_constraint_errors": {"velocity_limit": speed}, "replay_waypoint_error": 1e-3}}}


def test_limits_table_counts_compares_costs_and_keeps_other_protocols_out():
    from runners.reporting import limits_report

    recs = [_record("ipopt", s, True, 1.0 + s) for s in range(4)]
    recs += [_record("iddp_paper", 0, True, 1.0 + 5e-5), _record("iddp_paper", 1, True, 2.5),  # same / other minimum
             _record("iddp_paper", 2, False, 9.0, bound=0.3), _record("iddp_paper", 3, True, 4.0, speed=0.7),
             _record("iddp_paper", 4, True, 1.0, protocol=None),  # not the limited protocol
             _record("iddp_paper", 5, True, 1.0, protocol="paper")]
    rows = {r["solver"]: r for r in limits_report.summarize(recs)}
    assert set(rows) == {"ipopt", "iddp_paper"}
    r = rows["iddp_paper"]
    assert (r["n"], r["solved"]) == (4, 3)
    assert (r["same_cost"], r["compared"]) == (2, 3)  # seeds 0 and 3 at IPOPT's cost to 1e-4, seed 1 not
    assert r["worst_bound"] == 0.3 and r["replay_speed_worst"] == 0.7
    assert r["median_iter"] == 11.0  # seeds 0, 1, 3 solved: 10, 11, 13
    assert rows["ipopt"]["compared"] is None
    assert "3/4" in limits_report.markdown([r])


def test_a_run_with_limits_is_not_read_as_an_unlimited_protocol():
    from runners.reporting.robustness import protocol_of, protocol_overrides

    protocols = protocol_overrides()
    limited = {"velocity_weight": 0.0, "T": 1.5, "waypoint_times": [0.5, 1.0], "limits": ["effort", "velocity", "position"],
               "effort_limit": None, "velocity_limit": None, "position_lower": None, "position_upper": None}
    assert protocol_of(limited, protocols) == "limited"
    assert protocol_of({"velocity_weight": 0.0, "limits": ["velocity"]}, protocols) is None
    assert protocol_of({"velocity_weight": 0.0}, protocols) == "paper"
