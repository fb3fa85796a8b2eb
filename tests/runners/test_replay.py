"""MuJoCo twin (identical dynamics to Pinocchio), the replay metrics, and the motion filmstrips."""
import numpy as np
import pinocchio as pin
import pytest

from conftest import random_state

from runners.physics.mujoco_model import build_model, model_for_spec  # noqa: E402  (first: picks the offscreen GL)

mujoco = pytest.importorskip("mujoco")
from runners.physics.replay import replay, simulate  # noqa: E402

FEET = ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]


@pytest.fixture(scope="module")
def twins(robots):
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = build_model(robots(name), contact_frames=FEET if name.startswith("solo") else ())
        return cache[name]

    return get


@pytest.mark.parametrize("name", ["ur5", "double_pendulum", "solo12"])
def test_mass_matrix_and_bias_match_pinocchio(robots, twins, name):
    """mj_fullM = S crba Sᵀ and qfrc_bias = S (nle − M [ω×v_lin; 0]) with v_mj = S v_pin (module doc)."""
    robot, mj = robots(name), twins(name)
    m, d = mj.model, mujoco.MjData(mj.model)
    assert (m.nv, m.nq) == (robot.nv, robot.nq)
    assert np.all(m.dof_damping == 0) and np.all(m.dof_armature == 0) and np.all(m.dof_frictionloss == 0)
    assert np.allclose(m.opt.gravity, robot.model.gravity.linear)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = random_state(robot, rng, v_scale=2.0)
        q, v = x[:robot.nq], x[robot.nq:]
        mj.set_state(d, q, v)
        mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        M_ref, bias_ref = mj.pinocchio_dynamics_in_mujoco_coordinates(q, v)
        assert np.abs(M - M_ref).max() < 1e-6
        assert np.abs(d.qfrc_bias - bias_ref).max() < 1e-6
        q2, v2 = mj.get_state(d)  # the conversions round-trip
        assert np.abs(pin.difference(robot.model, q, q2)).max() < 1e-12 and np.abs(v - v2).max() < 1e-12


def test_free_flyer_velocity_convention(robots, twins):
    """MuJoCo's free-joint linear velocity is the world-frame ṗ: a pure Pinocchio body-frame
    velocity v_lin moves the base by R v_lin in MuJoCo."""
    robot, mj = robots("solo12"), twins("solo12")
    q = pin.randomConfiguration(robot.model, -np.ones(robot.nq), np.ones(robot.nq))
    v = np.zeros(robot.nv)
    v[:3] = [0.3, -0.2, 0.5]
    d = mujoco.MjData(mj.model)
    mj.set_state(d, q, v)
    R = pin.Quaternion(q[6], q[3], q[4], q[5]).normalized().toRotationMatrix()
    assert np.allclose(d.qvel[:3], R @ v[:3])
    assert np.allclose(d.qpos[3:7], np.array([q[6], q[3], q[4], q[5]]) / np.linalg.norm(q[3:7]))


def test_energy_matches_pinocchio(robots, twins):
    robot, mj = robots("ur5"), twins("ur5")
    m, d = mj.model, mujoco.MjData(mj.model)
    assert m.opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_ENERGY)  # set by the generated XML
    x = random_state(robot, np.random.default_rng(0))
    mj.set_state(d, x[:6], x[6:])
    mujoco.mj_forward(m, d)
    assert abs(d.energy.sum() - robot.mechanical_energy(x[:6], x[6:])) < 1e-9


# -- replay --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def ur5_plan():
    """A UR5 trajectory that is exactly an Euler rollout at dt = 0.1 of gravity compensation + a
    small torque, with the task's own waypoints replaced by the points it reaches."""
    from problems.terms import FramePosition
    from problems.ur5_waypoints import build

    spec = build(seed=0)
    robot = spec.robot
    dt, N = 0.1, 10
    q, v = spec.q0.copy(), np.zeros(6)
    xs, us = [np.r_[q, v]], []
    for k in range(N):
        u = robot.gravity_compensation(q) + 0.5 * np.sin(np.arange(6) + k / 3)
        a = pin.aba(robot.model, robot.data, q, v, robot.B @ u)
        v = v + dt * a
        q = pin.integrate(robot.model, q, dt * v)
        xs.append(np.r_[q, v]), us.append(u)
    xs, us = np.array(xs), np.array(us)
    for t in spec.terms:
        if isinstance(t, FramePosition):
            t.target = robot.frame_position(xs[spec.stages_of(t, dt)[0], :6], t.frame)
    return spec, xs, us, dt


def test_replay_at_the_plan_step_with_euler_reproduces_the_plan(ur5_plan):
    """MuJoCo's semi-implicit Euler at sim_dt = dt is the plan's own integrator: zero deviation."""
    spec, xs, us, dt = ur5_plan
    mj = model_for_spec(spec, timestep=dt, integrator="Euler")
    r = replay(spec, xs, us, dt, sim_dt=dt, mj=mj, feedback=False)
    assert r["replay_tracking_error"] < 1e-9 and r["replay_joint_error"] < 1e-9
    assert r["replay_waypoint_error"] < 1e-9
    assert set(r["replay_waypoint_errors"]) == {"waypoint_0", "waypoint_1", "terminal_position"}


def test_replay_at_1ms_measures_the_discretization_error(ur5_plan):
    """At 1 ms the 0.1 s Euler plan is not reproduced; the work–energy balance of the simulation
    holds (RK4 at 1 ms) and the solver-style feedback reduces the deviation."""
    spec, xs, us, dt = ur5_plan
    ff = simulate(spec, xs, us, dt, feedback=False)
    m = ff["metrics"]
    assert m["replay_steps"] == 1000 and not m["replay_diverged"]
    assert m["replay_waypoint_error"] > 1e-3  # the discretization error shows
    assert m["replay_energy_residual"] < 1e-4 * max(1.0, abs(m["replay_actuation_work"]))
    assert ff["qs"].shape == (11, 6) and np.allclose(ff["qs"][0], spec.q0)
    # feedback δu = K δx (a joint PD scaled by the inertia) corrects a torque bias the feedforward cannot
    robot = spec.robot
    M = pin.crba(robot.model, robot.data, spec.q0)
    M = np.triu(M) + np.triu(M, 1).T
    K = np.tile(-M @ np.hstack([40.0 * np.eye(6), 10.0 * np.eye(6)]), (10, 1, 1))
    biased = us + 0.3
    off = replay(spec, xs, biased, dt, feedback=False)
    on = replay(spec, xs, biased, dt, K=K, feedback=True)
    assert on["replay_tracking_error"] < 0.1 * off["replay_tracking_error"]
    assert on["replay_joint_error"] < 0.1 * off["replay_joint_error"]
    with pytest.raises(ValueError, match="gains K"):
        replay(spec, xs, us, dt, feedback=True)
    with pytest.raises(ValueError, match="multiple of sim_dt"):
        replay(spec, xs, us, dt, sim_dt=0.003, feedback=False)


def _standing(spec, T: float, dt: float):
    """Solo standing still: static-equilibrium torques (least squares with foot forces)."""
    robot = spec.robot
    m, d = robot.model, robot.data
    q = spec.q0
    N = round(T / dt)
    g = pin.computeGeneralizedGravity(m, d, q)
    pin.computeJointJacobians(m, d, q)
    pin.framesForwardKinematics(m, d, q)
    Jc = np.vstack([pin.getFrameJacobian(m, d, robot.frame_id(f), pin.LOCAL_WORLD_ALIGNED)[:3] for f in FEET])
    u = np.linalg.lstsq(np.hstack([robot.B, Jc.T]), g, rcond=None)[0][:robot.nu]
    xs = np.tile(np.r_[q, np.zeros(robot.nv)], (N + 1, 1))
    return xs, np.tile(u, (N, 1))


def test_solo_standing_keeps_its_feet(robots):
    """Feet on the ground plane (contacts), a joint PD on the standing plan: no slip, no lift."""
    from problems.solo import standing_configuration
    from problems.spec import ProblemSpec

    robot = robots("solo12")
    T, dt = 0.3, 0.01
    spec = ProblemSpec("solo_standing", robot, T, standing_configuration(robot), np.zeros(robot.nv), [],
                       contact_frames=list(FEET))
    xs, us = _standing(spec, T, dt)
    nv, nu = robot.nv, robot.nu
    K = np.zeros((len(us), nu, 2 * nv))
    K[:, :, 6:nv], K[:, :, nv + 6:] = -2.0 * np.eye(nu), -0.02 * np.eye(nu)
    r = replay(spec, xs, us, dt, K=K, feedback=True)
    assert not r["replay_diverged"]
    assert r["foot_slip"] < 1e-3 and r["foot_lift"] < 1e-3 and r["foot_contact_fraction"] == 1.0
    assert r["replay_base_error"] < 5e-3 and r["replay_base_rotation_error"] < 1e-2


# -- figures -------------------------------------------------------------------------------------------

def test_filmstrip_writes_a_png(ur5_plan, tmp_path):
    from runners.physics.motion_figures import filmstrip, frame_nodes

    spec, xs, us, dt = ur5_plan
    assert set(frame_nodes(spec, 10, dt, 6)) >= {0, 3, 7, 10}  # the waypoint times are shown
    out = tmp_path / "strip.png"
    used = filmstrip(spec, xs, dt, out, n_frames=3, renderer="matplotlib")
    assert used == "matplotlib" and out.stat().st_size > 10_000


def test_filmstrip_offscreen_renderer_or_fallback(ur5_plan, tmp_path):
    from runners.physics.motion_figures import filmstrip

    spec, xs, us, dt = ur5_plan
    out = tmp_path / "strip.png"
    used = filmstrip(spec, xs, dt, out, n_frames=2, renderer="auto")
    assert used in ("mujoco", "matplotlib") and out.stat().st_size > 10_000


def test_the_twin_is_reused_for_the_same_robot_and_options():
    """`model_for_spec` builds the MuJoCo model once per robot content and options (a sweep replays many runs)."""
    from problems import ur5_waypoints

    spec, again = ur5_waypoints.build(seed=0), ur5_waypoints.build(seed=1)
    first = model_for_spec(spec, timestep=0.001)
    assert model_for_spec(again, timestep=0.001) is first
    assert model_for_spec(spec, timestep=0.002) is not first
    limited = ur5_waypoints.build(seed=0, limits=["effort"])
    boxed = model_for_spec(limited, timestep=0.001)
    assert boxed is not first and boxed.model.nu == limited.robot.nu and first.model.nu == 0


def test_replay_stops_where_mujoco_resets_an_unstable_state(ur5_plan):
    """Torques of 1e12 N·m blow the state up within the first interval: MuJoCo resets it (and counts a
    warning), and the replay stops there instead of simulating on from the reset: diverged, the node
    states after it missing, the whole-horizon metrics NaN."""
    spec, xs, us, dt = ur5_plan
    m = simulate(spec, xs, np.full_like(us, 1e12), dt, feedback=False)
    r = m["metrics"]
    assert r["replay_diverged"] and r["replay_steps"] <= round(dt / 0.001)
    assert np.isnan(m["qs"][1:]).all()
    assert np.isnan(r["replay_energy_residual"]) and np.isnan(r["replay_tracking_error"])
