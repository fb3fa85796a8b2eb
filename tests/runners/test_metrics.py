"""The harness metrics (runners/metrics.py) on trajectories whose values are known."""
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from integrators.euler import SemiImplicitEuler
from problems.robot import Robot
from problems.spec import ProblemSpec
from problems.terms import ConfigurationTarget, ControlEffort, JointVelocity
from runners.metrics import energy_residual, evaluate, power_residual
from solvers.result import Result

G = 9.81


# -- energy residual -----------------------------------------------------------------------------

def _point_pendulum(m=1.3, length=0.7, g=G):
    """A point mass on a massless rod, *continuous* revolute joint about y (q = (cos θ, sin θ))."""
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelRUBY(), pin.SE3.Identity(), "hinge")
    model.appendBodyToJoint(j, pin.Inertia(m, np.array([0.0, 0.0, -length]), np.zeros((3, 3))), pin.SE3.Identity())
    model.gravity.linear = np.array([0.0, 0.0, -g])
    data = model.createData()

    def energy(q, v):
        return float(pin.computeKineticEnergy(model, data, q, v) + pin.computePotentialEnergy(model, data, q))

    robot = SimpleNamespace(model=model, nq=model.nq, nv=model.nv, B=np.array([[1.0]]), mechanical_energy=energy)
    return robot, m, length


def test_point_pendulum_energy_residual_matches_closed_form():
    """Closed form E = ½ m l² θ̇² − m g l cos θ, W_k = u_k (θ_{k+1} − θ_k): independent of Pinocchio,
    and on a continuous joint so that a plain q_{k+1} − q_k (of the (cos, sin) pair) would be wrong."""
    robot, m, length = _point_pendulum()
    rng = np.random.default_rng(3)
    N = 12
    theta = np.cumsum(rng.uniform(-0.4, 0.4, N + 1)) + 2.5  # crosses ±π: wrap-around on the manifold
    theta_dot = rng.uniform(-2.0, 2.0, N + 1)
    u = rng.uniform(-3.0, 3.0, N)
    xs = np.column_stack([np.cos(theta), np.sin(theta), theta_dot])
    E = 0.5 * m * length ** 2 * theta_dot ** 2 - m * G * length * np.cos(theta)
    expected = np.sum(np.abs(np.diff(E) - u * np.diff(theta)))
    got = energy_residual(robot, xs, u[:, None])
    assert expected > 1.0  # a non-trivial value
    assert got == pytest.approx(expected, rel=1e-12)


def test_energy_residual_zero_for_energy_conserving_motion():
    """Free pendulum, exact trajectory sampled: E constant, u = 0 → the residual is round-off only;
    and an exact work balance (E_{k+1} − E_k = u_k Δθ_k) also gives zero."""
    robot, m, length = _point_pendulum()
    # exact conservation: same energy level, velocity sign flips are allowed by |θ̇| from E
    theta = np.linspace(-0.8, 0.8, 9)
    E0 = -m * G * length * np.cos(1.0)  # turning point at θ = 1 rad
    theta_dot = np.sqrt(2 * (E0 + m * G * length * np.cos(theta)) / (m * length ** 2))
    xs = np.column_stack([np.cos(theta), np.sin(theta), theta_dot])
    assert energy_residual(robot, xs, np.zeros((8, 1))) < 1e-12
    # driven: choose u_k so that the work equals the energy change
    rng = np.random.default_rng(0)
    theta_dot = rng.uniform(0.5, 2.0, 9)
    E = 0.5 * m * length ** 2 * theta_dot ** 2 - m * G * length * np.cos(theta)
    u = np.diff(E) / np.diff(theta)
    xs = np.column_stack([np.cos(theta), np.sin(theta), theta_dot])
    assert energy_residual(robot, xs, u[:, None]) < 1e-12
    # and one torque off by 0.1 on a step of Δθ = 0.2 rad gives exactly 0.02
    u[3] += 0.1
    assert energy_residual(robot, xs, u[:, None]) == pytest.approx(0.1 * 0.2, rel=1e-9)


def test_energy_residual_uses_the_actuation_matrix():
    """Acrobot (only the elbow actuated): a shoulder displacement does no work whatever u is."""
    robot = Robot("double_pendulum", actuated=[1])
    q0, q1 = np.array([0.3, -0.2]), np.array([0.5, -0.2])  # only the shoulder moves
    xs = np.array([np.r_[q0, 0.0, 0.0], np.r_[q1, 0.0, 0.0]])
    dE = robot.mechanical_energy(q1, np.zeros(2)) - robot.mechanical_energy(q0, np.zeros(2))
    assert abs(dE) > 1e-2
    for u in (0.0, 5.0):
        assert energy_residual(robot, xs, np.array([[u]])) == pytest.approx(abs(dE), rel=1e-12)
    q2 = np.array([0.3, 0.1])  # only the elbow moves: W = u Δq_2
    xs = np.array([np.r_[q0, 0.0, 0.0], np.r_[q2, 0.0, 0.0]])
    dE = robot.mechanical_energy(q2, np.zeros(2)) - robot.mechanical_energy(q0, np.zeros(2))
    assert energy_residual(robot, xs, np.array([[2.0]])) == pytest.approx(abs(dE - 2.0 * 0.3), rel=1e-12)


# -- power residual (paper §IV, Table III) ---------------------------------------------------------

def _pendulum_states(theta, theta_dot):
    return np.column_stack([np.cos(theta), np.sin(theta), theta_dot])


def _euler_pendulum(dt, T, torque, m, length, g=G, theta0=0.4):
    """Semi-implicit Euler on θ̈ = (u − m g l sin θ)/(m l²): v⁺ = v + Δt θ̈(θ, u), θ⁺ = θ + Δt v⁺
    (the scheme of integrators/euler.py, written out so that the test does not depend on it)."""
    n = round(T / dt)
    t = dt * np.arange(n)
    u = torque(t)
    theta, v = [theta0], [0.0]
    for k in range(n):
        v.append(v[-1] + dt * (u[k] - m * g * length * np.sin(theta[-1])) / (m * length ** 2))
        theta.append(theta[-1] + dt * v[-1])
    return _pendulum_states(np.array(theta), np.array(v)), u[:, None]


def test_power_residual_constant_torque_rotor_closed_form():
    """No gravity, constant torque τ on inertia I = m l²: semi-implicit Euler's one-step defect is exactly
    ΔE_k − W_k = ½Δt τ (v_k + v_{k+1}) − Δt τ v_{k+1} = −½ Δt² τ²/I, so the power residual is
    N · ½ Δt τ²/I = ½ T τ²/I at every Δt (and the work–energy residual ½ T Δt τ²/I ∝ Δt).
    The exact motion θ = ½ (τ/I) t² sampled at the nodes has ΔE_k = W_k: residual 0."""
    m, length, tau, T = 1.3, 0.7, 2.0, 1.0
    robot, _, _ = _point_pendulum(m, length, g=0.0)
    inertia = m * length ** 2
    expected = 0.5 * T * tau ** 2 / inertia
    for dt in (0.1, 0.05, 0.01):
        xs, us = _euler_pendulum(dt, T, lambda t: np.full_like(t, tau), m, length, g=0.0, theta0=0.0)
        assert power_residual(robot, xs, us, dt) == pytest.approx(expected, rel=1e-9)
        assert energy_residual(robot, xs, us) == pytest.approx(expected * dt, rel=1e-9)
        t = dt * np.arange(round(T / dt) + 1)
        exact = _pendulum_states(0.5 * tau / inertia * t ** 2, tau / inertia * t)
        assert power_residual(robot, exact, np.full((len(t) - 1, 1), tau), dt) < 1e-9


def test_power_residual_is_order_one_in_dt_for_euler():
    """A driven pendulum, u(t) = 1.5 sin 3t, 2 s from θ = 0.4 at rest, semi-implicit Euler.

    Expanding one step to second order (a = θ̈ at the node): ΔE_k − W_k = Δt² c(t_k) + O(Δt³) with
    c = ½ (m g l cos θ θ̇² − m l² a²). The power residual is Σ_k |ΔE_k − W_k|/Δt = Σ_k Δt |c(t_k)| + O(Δt):
    a Riemann sum of ∫|c| dt, so it converges to that integral at first order in Δt (the Euler trajectory
    is itself O(Δt) off the exact one). Checked: within 3 % of ∫|c| dt at Δt = 1 ms, its ratio between Δt
    and Δt/2 is 1 + O(Δt) (within 5 % for Δt ≤ 20 ms), and the gap to the limit halves with Δt (first order).
    The work–energy residual (the Δt-weighted sum) halves instead: a mean or a Δt-weighted sum fails this."""
    m, length, T = 1.3, 0.7, 2.0
    robot, _, _ = _point_pendulum(m, length)
    torque = lambda t: 1.5 * np.sin(3.0 * t)  # noqa: E731
    # ∫|c| dt on a fine Euler trajectory (Δt = 1e-5: O(Δt) from the exact one), trapezoidal rule
    fine_dt = 1e-5
    xs, us = _euler_pendulum(fine_dt, T, torque, m, length)
    theta, v = np.arctan2(xs[:-1, 1], xs[:-1, 0]), xs[:-1, 2]
    a = (us[:, 0] - m * G * length * np.sin(theta)) / (m * length ** 2)
    c = 0.5 * np.abs(m * G * length * np.cos(theta) * v ** 2 - m * length ** 2 * a ** 2)
    limit = float(np.sum(c) * fine_dt)
    assert limit > 1.0  # a non-trivial value
    dts = (0.02, 0.01, 0.005, 0.001)
    power = {dt: power_residual(robot, *_euler_pendulum(dt, T, torque, m, length), dt) for dt in dts}
    energy = {dt: energy_residual(robot, *_euler_pendulum(dt, T, torque, m, length)) for dt in dts}
    assert power[0.001] == pytest.approx(limit, rel=0.03)
    for dt in (0.02, 0.01):
        assert power[dt] / power[dt / 2] == pytest.approx(1.0, abs=0.05)
        assert energy[dt] / energy[dt / 2] == pytest.approx(2.0, rel=0.1)
    gaps = [abs(power[dt] - limit) for dt in (0.02, 0.01, 0.005)]
    assert 0.3 < gaps[1] / gaps[0] < 0.7 and 0.3 < gaps[2] / gaps[1] < 0.7


def test_power_residual_rejects_a_bad_dt():
    robot, _, _ = _point_pendulum()
    with pytest.raises(ValueError, match="dt must be > 0"):
        power_residual(robot, np.zeros((2, 3)) + [1.0, 0.0, 0.0], np.zeros((1, 1)), 0.0)


# -- evaluate ------------------------------------------------------------------------------------

DT, T = 0.02, 0.2  # the light double pendulum needs a small Euler step
N = 10


def _rollout(robot, spec, us):
    step = SemiImplicitEuler().step(robot, spec, DT)
    xs = [spec.x0]
    for u in us:
        xs.append(np.asarray(step(xs[-1], u)).ravel())
    return np.array(xs)


@pytest.fixture(scope="module")
def acrobot_case():
    """A dynamically exact Euler rollout, with hard targets placed on it (so it is feasible)."""
    robot = Robot("double_pendulum", actuated=[1])
    rng = np.random.default_rng(1)
    us = rng.uniform(-0.1, 0.1, (N, 1))
    spec0 = ProblemSpec(name="t", robot=robot, T=T, q0=np.array([np.pi - 0.3, 0.2]), v0=np.array([0.5, -0.1]),
                        terms=[])
    xs = _rollout(robot, spec0, us)
    return robot, spec0, xs, us


def _spec(case, q_offset=0.0, v_offset=0.0, tolerance=1e-6):
    robot, spec0, xs, us = case
    nq = robot.nq
    return ProblemSpec(
        name="t", robot=robot, T=T, q0=spec0.q0, v0=spec0.v0, tolerance=tolerance,
        terms=[
            ControlEffort("effort", weight=2.0),
            JointVelocity("damping", weight=0.5),  # a soft running term
            JointVelocity("mid_speed", times=[0.1], hard=True, target=xs[5, nq:] + v_offset),  # path
            ConfigurationTarget("final", times=[T], hard=True, target=xs[N, :nq] + q_offset),  # terminal
        ],
    )


def _result(xs, us, status="converged"):
    return Result(status=status, xs=xs, us=us, iterations=3)


def test_evaluate_feasible_trajectory(acrobot_case):
    robot, _, xs, us = acrobot_case
    m = evaluate(_spec(acrobot_case), SemiImplicitEuler(), DT, _result(xs, us))
    assert m["success"] is True
    assert set(m["constraint_errors"]) == {"mid_speed", "final"}
    assert m["max_constraint_violation"] < 1e-12
    assert m["max_dynamics_defect"] < 1e-12
    assert m["initial_state_defect"] == 0.0
    vs = xs[:, 2:]
    # task cost: the soft terms only, ½ w ‖r‖² Δt, the hard terms add nothing
    expected_cost = 0.5 * 2.0 * DT * np.sum(us ** 2) + 0.5 * 0.5 * DT * np.sum(vs[:-1] ** 2)
    assert m["cost"] == pytest.approx(expected_cost, rel=1e-12)
    assert m["final_joint_speed"] == pytest.approx(np.max(np.abs(vs[-1])), rel=1e-15)
    assert m["N"] == N
    # energy residual: the formula evaluated directly (acrobot: B = [0, 1]ᵀ, Euclidean q)
    E = np.array([robot.mechanical_energy(x[:2], x[2:]) for x in xs])
    W = us[:, 0] * np.diff(xs[:, 1])
    assert m["energy_residual"] == pytest.approx(np.sum(np.abs(np.diff(E) - W)), rel=1e-12)
    assert m["energy_residual"] > 1e-3  # Euler does not conserve energy
    assert m["power_residual"] == pytest.approx(m["energy_residual"] / DT, rel=1e-12)


@pytest.mark.parametrize("which", ["final", "mid_speed"])
def test_constraint_violated_by_1e_3_is_not_a_success(acrobot_case, which):
    _, _, xs, us = acrobot_case
    off = {"q_offset": 1e-3} if which == "final" else {"v_offset": np.array([0.0, -1e-3])}
    m = evaluate(_spec(acrobot_case, **off), SemiImplicitEuler(), DT, _result(xs, us))
    assert m["constraint_errors"][which] == pytest.approx(1e-3, rel=1e-6)
    other = ({"mid_speed", "final"} - {which}).pop()
    assert m["constraint_errors"][other] < 1e-12
    assert m["max_constraint_violation"] == pytest.approx(1e-3, rel=1e-6)
    assert m["success"] is False
    # the same error passes with a looser named tolerance
    assert evaluate(_spec(acrobot_case, tolerance=2e-3, **off), SemiImplicitEuler(), DT, _result(xs, us))["success"]


def test_dynamics_defect_and_initial_state(acrobot_case):
    _, _, xs, us = acrobot_case
    spec = _spec(acrobot_case)
    bad = xs.copy()
    bad[4, 3] += 1e-3  # elbow velocity at stage 4 off the rollout
    m = evaluate(spec, SemiImplicitEuler(), DT, _result(bad, us))
    assert m["max_dynamics_defect"] >= 1e-3 * (1 - 1e-9)
    assert m["max_dynamics_defect"] < 1e-2
    assert m["success"] is False
    shifted = xs.copy()
    shifted[0, 0] += 1e-3  # does not start at x̄_0
    m = evaluate(spec, SemiImplicitEuler(), DT, _result(shifted, us))
    assert m["initial_state_defect"] == pytest.approx(1e-3, rel=1e-9)
    assert m["success"] is False


def test_solver_flag_is_required(acrobot_case):
    _, _, xs, us = acrobot_case
    m = evaluate(_spec(acrobot_case), SemiImplicitEuler(), DT, _result(xs, us, status="max_iter"))
    assert m["max_constraint_violation"] < 1e-12 and m["success"] is False


def test_non_finite_trajectory(acrobot_case):
    _, _, xs, us = acrobot_case
    bad = xs.copy()
    bad[6, 2] = np.nan
    m = evaluate(_spec(acrobot_case), SemiImplicitEuler(), DT, _result(bad, us))
    assert m["success"] is False
    assert np.isnan(m["energy_residual"]) and np.isnan(m["max_dynamics_defect"]) and np.isnan(m["power_residual"])


def test_wrong_shape_is_rejected(acrobot_case):
    _, _, xs, us = acrobot_case
    with pytest.raises(ValueError, match="do not match"):
        evaluate(_spec(acrobot_case), SemiImplicitEuler(), DT, _result(xs[:-1], us))


def test_ur5_at_rest_with_gravity_compensation():
    """At rest with u = g(q): ΔE = 0, W = 0 and the Euler dynamics hold; the waypoints are not met."""
    from problems.ur5_waypoints import build

    spec = build(seed=0)
    robot = spec.robot
    n = round(spec.T / DT)
    xs = np.tile(spec.x0, (n + 1, 1))
    us = np.tile(robot.gravity_compensation(spec.q0), (n, 1))
    m = evaluate(spec, SemiImplicitEuler(), DT, _result(xs, us))
    assert m["energy_residual"] < 1e-12
    assert m["power_residual"] < 1e-10  # ΔE = 0 and P = ⟨B g(q), 0⟩ = 0 at every node
    assert m["max_dynamics_defect"] < 1e-10
    assert m["final_joint_speed"] == 0.0
    assert m["cost"] < 1e-20  # gravity-compensated effort and velocity cost are both zero
    assert set(m["constraint_errors"]) == {"waypoint_0", "waypoint_1", "terminal_position", "terminal_rest"}
    assert m["constraint_errors"]["terminal_rest"] == 0.0
    p = robot.frame_position(spec.q0, "tool0")
    wp = np.array(spec.info["waypoints"])
    assert m["constraint_errors"]["waypoint_0"] == pytest.approx(np.max(np.abs(p - wp[0])), rel=1e-9)
    assert m["max_constraint_violation"] > 1e-2 and m["success"] is False


# -- the variational integrator measured with its own discrete energy ------------------------------------

def _free_rotor(inertia=0.7):
    """One revolute joint about y, no gravity: E = ½ I θ̇², M constant."""
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelRY(), pin.SE3.Identity(), "hinge")
    model.appendBodyToJoint(j, pin.Inertia(1.0, np.zeros(3), np.diag([1.0, inertia, 1.0])), pin.SE3.Identity())
    model.gravity.linear = np.zeros(3)
    data = model.createData()

    def energy(q, v):
        return float(pin.computeKineticEnergy(model, data, q, v))

    return SimpleNamespace(model=model, nq=1, nv=1, B=np.array([[1.0]]), mechanical_energy=energy), inertia


def test_variational_energy_balance_is_exact_on_a_free_rotor():
    """The forced DEL of a free rotor is I(θ_{k+1} − 2θ_k + θ_{k−1})/Δt² = u_k. Its discrete energy
    E_d = ½ I v_{k+1}² changes by exactly ⟨u_k, (θ_{k+1} − θ_{k−1})/2⟩ (zero residual to round-off),
    whereas E(q_k, v_k) with the work ⟨u_k, θ_{k+1} − θ_k⟩ misses by ½ I Δt² a_k² per node
    (a_k = u_k/I), which the continuous-energy power residual sums as Σ ½ I Δt a_k²."""
    from runners.metrics import VARIATIONAL, variational_energy_defects, work_energy_defects

    assert "variational" in VARIATIONAL
    robot, I = _free_rotor()
    rng = np.random.default_rng(1)
    dt, N = 0.05, 20
    u = rng.uniform(-2.0, 2.0, N)
    theta, v = [0.3], [0.8]  # v_0: the backward velocity of the initial state
    for k in range(N):
        v.append(v[-1] + dt * u[k] / I)
        theta.append(theta[-1] + dt * v[-1])
    xs = np.column_stack([theta, v])
    d = variational_energy_defects(robot, xs, u[:, None], dt)
    scale = max(abs(robot.mechanical_energy(np.array([0.0]), np.array([x]))) for x in v)
    assert np.max(np.abs(d)) <= 50 * N * np.finfo(float).eps * scale
    cont = np.abs(work_energy_defects(robot, xs, u[:, None])) / dt
    np.testing.assert_allclose(cont, 0.5 * I * dt * (u / I) ** 2, rtol=1e-9)


def test_variational_power_residual_vanishes_as_dt_with_its_own_energy():
    """Double pendulum (acrobot, elbow torque 0.02 sin 3t, 1 s from a 0.4 rad swing) simulated with the
    variational integrator: with the scheme's own energy the power residual is O(Δt) (a node defect
    O(Δt³), e.g. ¼ k Δt² a_k (q_{k+1} − q_{k−1}) for a linear spring, over N = T/Δt nodes, divided by Δt):
    halving Δt halves it (measured 0.504, 0.501, 0.495 from 10 ms to 1.25 ms); with E(q_k, v_k) it stays
    O(1) (3.41 → 3.44)."""
    from integrators.simulate import simulate
    from integrators.variational import VariationalIntegrator
    from runners.metrics import variational_energy_defects, work_energy_defects

    robot = Robot("double_pendulum", actuated=[1])
    out = {}
    for dt in (0.005, 0.0025):
        t = dt * np.arange(round(1.0 / dt))
        us = (0.02 * np.sin(3 * t))[:, None]
        xs = simulate(robot, VariationalIntegrator(), np.array([np.pi + 0.4, -0.3, 0.0, 0.0]), us, dt,
                      raise_on_failure=True).xs
        out[dt] = (np.abs(variational_energy_defects(robot, xs, us, dt)).sum() / dt,
                   np.abs(work_energy_defects(robot, xs, us)).sum() / dt)
    own, cont = out[0.0025][0] / out[0.005][0], out[0.0025][1] / out[0.005][1]
    assert 0.4 < own < 0.6, out
    assert 0.9 < cont < 1.1, out
