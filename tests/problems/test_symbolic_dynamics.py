"""Check problems.symbolic_dynamics against Pinocchio numerics (tolerance 1e-9)."""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from problems.symbolic_dynamics import SymbolicDynamics

ROBOTS = ["double_pendulum", "double_pendulum_continuous", "ur5", "solo8", "solo12"]
N_STATES = 5
TOL = 1e-9


def _has_free_flyer(model: pin.Model) -> bool:
    return any(model.joints[i].shortname() == "JointModelFreeFlyer" for i in range(1, model.njoints))


def assert_close(value, ref, tol: float = TOL, what: str = "") -> None:
    """Absolute error for O(1) quantities, relative for large ones."""
    value = np.asarray(ca.DM(value) if isinstance(value, (ca.DM, ca.SX)) else value, dtype=float).ravel()
    ref = np.asarray(ref, dtype=float).ravel()
    assert value.shape == ref.shape, what
    assert np.all(np.isfinite(value)), f"{what}: non-finite values"
    err = np.max(np.abs(value - ref)) if ref.size else 0.0
    scale = max(1.0, float(np.max(np.abs(ref)))) if ref.size else 1.0
    assert err <= tol * scale, f"{what}: error {err:.3e} > {tol:.0e} (scale {scale:.2g})"


@dataclass
class Robot:
    """One robot: Pinocchio model/data, the symbolic model, compiled-once CasADi Functions, test states."""

    name: str
    model: pin.Model
    data: pin.Data
    sd: SymbolicDynamics
    fn: dict[str, ca.Function] = field(default_factory=dict)
    states: list[tuple[np.ndarray, ...]] = field(default_factory=list)


def _build_functions(sd: SymbolicDynamics, model: pin.Model) -> dict[str, ca.Function]:
    q, q1 = ca.SX.sym("q", sd.nq), ca.SX.sym("q1", sd.nq)
    v, a = ca.SX.sym("v", sd.nv), ca.SX.sym("a", sd.nv)
    eps = ca.SX.sym("eps", sd.nv)
    fn: dict[str, ca.Function] = {}
    fn["integrate"] = ca.Function("integrate", [q, v], [sd.integrate(q, v)])
    fn["difference"] = ca.Function("difference", [q, q1], [sd.difference(q, q1)])
    fn["rnea"] = ca.Function("rnea", [q, v, a], [sd.rnea(q, v, a)])
    fn["crba"] = ca.Function("crba", [q], [sd.mass_matrix(q)])
    fn["nle"] = ca.Function("nle", [q, v], [sd.nonlinear_effects(q, v)])
    fn["gravity"] = ca.Function("gravity", [q], [sd.gravity_torque(q)])
    fn["aba"] = ca.Function("aba", [q, v, a], [sd.aba(q, v, a)])
    fn["kinetic"] = ca.Function("kinetic", [q, v], [sd.kinetic_energy(q, v)])
    fn["potential"] = ca.Function("potential", [q], [sd.potential_energy(q)])

    joints = sd.joint_placements(q)
    fn["joints"] = ca.Function("joints", [q], [ca.vertcat(*[ca.vertcat(ca.vec(R), p) for R, p in joints])])
    frames = [sd.frame_placement(q, fid) for fid in range(model.nframes)]
    fn["frames"] = ca.Function("frames", [q], [ca.vertcat(*[ca.vertcat(ca.vec(R), p) for R, p in frames])])
    fn["frame_vel"] = ca.Function(
        "frame_vel", [q, v], [ca.horzcat(*[sd.frame_velocity(q, v, fid) for fid in range(model.nframes)])]
    )

    # Tangent-space derivatives of difference, d/d eps at any eps (eps = 0 in most checks).
    d1 = sd.difference(q, sd.integrate(q1, eps))  # perturb the second argument
    d0 = sd.difference(sd.integrate(q, eps), q1)  # perturb the first argument
    w = ca.SX.sym("w", sd.nv)  # random contraction for Hessians
    fn["diff_tangent"] = ca.Function(
        "diff_tangent", [q, q1, eps, w],
        [ca.jacobian(d1, eps), ca.jacobian(d0, eps), ca.hessian(ca.dot(w, d1), eps)[0],
         ca.hessian(ca.dot(w, d0), eps)[0]],
    )
    d = sd.difference(q, q1)
    fn["diff_jac_q1"] = ca.Function("diff_jac_q1", [q, q1], [ca.jacobian(d, q1), ca.hessian(ca.sumsqr(d), q1)[0]])
    return fn


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request) -> Robot:
    import example_robot_data

    model = example_robot_data.load(request.param).model
    if _has_free_flyer(model):
        # randomConfiguration needs finite bounds on the free-flyer translation.
        model.lowerPositionLimit[:3] = -1.0
        model.upperPositionLimit[:3] = 1.0
    sd = SymbolicDynamics(model)
    rob = Robot(request.param, model, model.createData(), sd, _build_functions(sd, model))
    rng = np.random.default_rng(1234)
    pin.seed(1234)  # randomConfiguration draws from Pinocchio's own generator
    for _ in range(N_STATES):
        rob.states.append(
            (pin.randomConfiguration(model), rng.normal(size=model.nv), rng.normal(size=model.nv),
             rng.normal(size=model.nv))
        )
    return rob


# --------------------------------------------------------------------- Lie group
def test_integrate(robot: Robot) -> None:
    m = robot.model
    for q, v, _, _ in robot.states:
        for scale in (1.0, 3.0, 1e-8, 0.0):  # 3.0 drives free-flyer rotations past pi
            assert_close(robot.fn["integrate"](q, scale * v), pin.integrate(m, q, scale * v), what="integrate")


def test_difference(robot: Robot) -> None:
    m = robot.model
    for q0, v, _, _ in robot.states:
        q1 = pin.randomConfiguration(m)
        assert_close(robot.fn["difference"](q0, q1), pin.difference(m, q0, q1), what="difference random")
        for scale in (1.0, 1e-7, 0.0):
            q1 = pin.integrate(m, q0, scale * v)
            assert_close(robot.fn["difference"](q0, q1), pin.difference(m, q0, q1), what=f"difference {scale}")


def test_difference_near_pi(robot: Robot) -> None:
    if not _has_free_flyer(robot.model):
        pytest.skip("no free-flyer")
    m = robot.model
    q0 = robot.states[0][0]
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    for angle in (np.pi - 1e-3, np.pi - 1e-6, 2.0):
        dq = np.zeros(m.nv)
        dq[:3] = [0.2, -0.1, 0.4]
        dq[3:6] = angle * axis
        q1 = pin.integrate(m, q0, dq)
        assert_close(robot.fn["difference"](q0, q1), pin.difference(m, q0, q1), tol=1e-8, what=f"angle {angle}")


def test_difference_quaternion_sign(robot: Robot) -> None:
    if not _has_free_flyer(robot.model):
        pytest.skip("no free-flyer")
    m = robot.model
    for q0, v, _, _ in robot.states:
        for q1 in (pin.randomConfiguration(m), q0.copy()):
            q1_neg = q1.copy()
            q1_neg[3:7] *= -1.0  # same rotation, opposite quaternion hemisphere
            assert_close(robot.fn["difference"](q0, q1_neg), pin.difference(m, q0, q1), what="q vs -q")


def test_difference_derivatives(robot: Robot) -> None:
    """AD through difference: finite at q0 == q1 and equal to pinocchio.dDifference."""
    m = robot.model
    rng = np.random.default_rng(7)
    zero = np.zeros(m.nv)
    w = rng.normal(size=m.nv)
    for q0, v, _, _ in robot.states[:3]:
        cases = {
            "generic": pin.randomConfiguration(m),
            "equal": q0.copy(),
            "near": pin.integrate(m, q0, 1e-7 * v),
        }
        for label, q1 in cases.items():
            d = np.asarray(robot.fn["difference"](q0, q1))
            jac_q1, hess_q1 = (np.asarray(x) for x in robot.fn["diff_jac_q1"](q0, q1))
            assert np.all(np.isfinite(d)) and np.all(np.isfinite(jac_q1)) and np.all(np.isfinite(hess_q1)), label
            j1, j0, h1, h0 = (np.asarray(x) for x in robot.fn["diff_tangent"](q0, q1, zero, w))
            assert_close(j1, pin.dDifference(m, q0, q1, pin.ARG1), tol=1e-7, what=f"dDifference ARG1 {label}")
            assert_close(j0, pin.dDifference(m, q0, q1, pin.ARG0), tol=1e-7, what=f"dDifference ARG0 {label}")
            assert np.all(np.isfinite(h1)) and np.all(np.isfinite(h0)), label
            if _has_free_flyer(m):
                # Second derivatives vs a central finite-difference Hessian of Pinocchio's own difference.
                def g1(e, q0=q0, q1=q1):
                    return w @ pin.difference(m, q0, pin.integrate(m, q1, e))

                def g0(e, q0=q0, q1=q1):
                    return w @ pin.difference(m, pin.integrate(m, q0, e), q1)

                idx = list(range(min(9, m.nv)))  # free-flyer block plus the first joints
                assert_close(h1[np.ix_(idx, idx)], _fd_hessian(g1, m.nv, idx), tol=1e-6, what=f"hess ARG1 {label}")
                assert_close(h0[np.ix_(idx, idx)], _fd_hessian(g0, m.nv, idx), tol=1e-6, what=f"hess ARG0 {label}")


def _fd_hessian(g, n: int, idx: list[int], h: float = 5e-4) -> np.ndarray:
    H = np.zeros((len(idx), len(idx)))
    for a, k in enumerate(idx):
        for b, l in enumerate(idx[a:], start=a):
            ek, el = np.zeros(n), np.zeros(n)
            ek[k], el[l] = h, h
            H[a, b] = H[b, a] = (g(ek + el) - g(ek - el) - g(el - ek) + g(-ek - el)) / (4 * h * h)
    return H


# -------------------------------------------------------------------- kinematics
def test_joint_and_frame_placements(robot: Robot) -> None:
    m, d = robot.model, robot.data
    for q, _, _, _ in robot.states:
        pin.forwardKinematics(m, d, q)
        pin.updateFramePlacements(m, d)
        ref_j = np.concatenate([np.concatenate([d.oMi[i].rotation.ravel("F"), d.oMi[i].translation])
                                for i in range(1, m.njoints)])
        assert_close(robot.fn["joints"](q), ref_j, what="oMi")
        ref_f = np.concatenate([np.concatenate([d.oMf[f].rotation.ravel("F"), d.oMf[f].translation])
                                for f in range(m.nframes)])
        assert_close(robot.fn["frames"](q), ref_f, what="oMf")


def test_frame_velocity_local(robot: Robot) -> None:
    m, d = robot.model, robot.data
    for q, v, _, _ in robot.states:
        pin.forwardKinematics(m, d, q, v)
        ref = np.column_stack([pin.getFrameVelocity(m, d, f, pin.LOCAL).vector for f in range(m.nframes)])
        assert_close(np.asarray(robot.fn["frame_vel"](q, v)), ref, what="frame velocity LOCAL")


# ---------------------------------------------------------------------- dynamics
def test_rnea_crba_nle_gravity(robot: Robot) -> None:
    m, d = robot.model, robot.data
    for q, v, a, _ in robot.states:
        assert_close(robot.fn["rnea"](q, v, a), pin.rnea(m, d, q, v, a), what="rnea")
        M = np.asarray(robot.fn["crba"](q))
        assert_close(M, pin.crba(m, d, q), what="crba")
        assert_close(robot.fn["nle"](q, v), pin.nonLinearEffects(m, d, q, v), what="nle")
        assert_close(robot.fn["gravity"](q), pin.computeGeneralizedGravity(m, d, q), what="gravity")


def test_aba(robot: Robot) -> None:
    m, d = robot.model, robot.data
    for q, v, _, tau in robot.states:
        ddq = np.asarray(robot.fn["aba"](q, v, tau)).ravel()
        assert_close(ddq, pin.aba(m, d, q, v, tau), what="aba")
        # Consistency with inverse dynamics.
        assert_close(robot.fn["rnea"](q, v, ddq), tau, tol=1e-8, what="rnea(aba)")


def test_energies(robot: Robot) -> None:
    m, d = robot.model, robot.data
    for q, v, _, _ in robot.states:
        assert_close(robot.fn["kinetic"](q, v), pin.computeKineticEnergy(m, d, q, v), what="kinetic")
        assert_close(robot.fn["potential"](q), pin.computePotentialEnergy(m, d, q), what="potential")


def test_uses_model_gravity(robot: Robot) -> None:
    """Changing model.gravity must change the symbolic model (no hard-coded constant)."""
    m = robot.model.copy()
    m.gravity = pin.Motion(np.array([0.5, 0.0, -3.7]), np.zeros(3))
    sd, d = SymbolicDynamics(m), m.createData()
    q = robot.states[0][0]
    assert_close(ca.evalf(sd.gravity_torque(q)), pin.computeGeneralizedGravity(m, d, q), what="custom gravity")


# ------------------------------------------------------------------------- misc
def test_numeric_inputs() -> None:
    model = pin.buildSampleModelManipulator()
    sd = SymbolicDynamics(model)
    q, v = pin.neutral(model), np.linspace(-1, 1, model.nv)
    assert_close(ca.evalf(sd.rnea(q, v, ca.DM.zeros(model.nv))),
                 pin.rnea(model, model.createData(), q, v, np.zeros(model.nv)), what="numpy/DM input")


def test_unsupported_joint() -> None:
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(ValueError, match="JointModelSpherical"):
        SymbolicDynamics(model)


def test_traced_algorithms_are_shared_per_model_content_and_agree_with_pinocchio():
    """`Robot.sym` is one `SymbolicDynamics` per model content per process: two robots of the same URDF share
    it (each algorithm traced once), a model with other dynamics gets its own; numeric arguments go through
    the traced function too and give Pinocchio's values."""
    from problems.robot import Robot

    a, b = Robot("ur5"), Robot("ur5")
    assert a.sym is b.sym
    other = Robot("ur5")
    other.model.gravity.linear = np.array([0.0, 0.0, -1.62])
    assert other.sym is not a.sym
    q = np.linspace(-1.0, 1.0, a.nq)
    for robot in (a, other):
        g = np.array(ca.DM(ca.evalf(robot.sym.gravity_torque(q)))).ravel()
        ref = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)
        assert_close(g, ref, what="gravity torque through the traced RNEA")
    a.sym.aba(q, np.zeros(a.nv), np.zeros(a.nv))
    n = len(a.sym._traced)
    b.sym.aba(q, np.ones(a.nv), np.ones(a.nv))
    assert len(b.sym._traced) == n  # the second use reuses the first trace
