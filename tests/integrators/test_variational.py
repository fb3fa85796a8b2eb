"""Variational integrators (integrators/variational.py): manifold Jacobians against
finite differences, exact discrete trajectories, energy behaviour of a free
double pendulum against semi-implicit Euler, and the contact constraint of the
constrained integrator along a Solo simulation."""
from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from integrators.euler import SemiImplicitEuler
from integrators.rk4 import RK4
from integrators.simulate import NewtonStepper, simulate
from integrators.variational import ConstrainedVariationalIntegrator, VariationalIntegrator
from problems import solo
from problems.robot import Robot
from problems.spec import ProblemSpec

FEET = list(solo.FEET)


@lru_cache(maxsize=None)
def robot(name: str) -> Robot:
    return Robot(name)


def standing_spec(name: str) -> ProblemSpec:
    """Solo on its four feet, feet at z = 0 (the Solo tasks' contact setup, problems/solo.py)."""
    r = robot(name)
    return ProblemSpec(name=f"{name}_standing", robot=r, T=1.0, q0=solo.standing_configuration(r),
                       v0=np.zeros(r.nv), terms=[], contact_frames=FEET)


def random_state(r: Robot, sp, rng) -> np.ndarray:
    """q: random joints in [−1, 1] and a random base pose; v ~ N(0, 1); extra entries ~ N(0, 1)."""
    q = pin.randomConfiguration(r.model, -np.ones(r.nq), np.ones(r.nq))
    if r.has_free_flyer:
        quat = rng.normal(size=4)
        q[3:7] = quat / np.linalg.norm(quat)
    return np.concatenate([q, rng.normal(size=r.nv), rng.normal(size=sp.n_extra)])


# --------------------------------------------------------------------------- Jacobians
CASES = [("double_pendulum", "variational"), ("ur5", "variational"), ("solo8", "variational"),
         ("solo12", "variational"), ("solo8", "variational_constrained"), ("solo12", "variational_constrained")]


@pytest.mark.parametrize("name,scheme", CASES)
def test_jacobians_match_manifold_finite_differences(name, scheme):
    r = robot(name)
    dt = 0.05
    if scheme == "variational":
        integ, spec = VariationalIntegrator(), None
    else:
        integ, spec = ConstrainedVariationalIntegrator(), standing_spec(name)
    sp = integ.state_space(r, spec)
    F = integ.residual(r, spec, dt)
    x, y, u = ca.SX.sym("x", sp.nx), ca.SX.sym("y", sp.nx), ca.SX.sym("u", r.nu)
    dz = ca.SX.sym("dz", 2 * sp.ndx + r.nu)
    dx, du, dy = dz[:sp.ndx], dz[sp.ndx:sp.ndx + r.nu], dz[sp.ndx + r.nu:]
    Fe = F(sp.integrate_sym(x, dx), u + du, sp.integrate_sym(y, dy))
    jac = ca.Function("J", [x, u, y], [ca.substitute(ca.jacobian(Fe, dz), dz, ca.DM.zeros(dz.shape))])
    rng = np.random.default_rng(0)
    h = 1e-5
    for _ in range(2):
        xv, yv, uv = random_state(r, sp, rng), random_state(r, sp, rng), rng.normal(size=r.nu)
        J = np.asarray(jac(xv, uv, yv))
        assert J.shape == (sp.ndx, 2 * sp.ndx + r.nu)  # square in y: F has ndx rows
        fd = np.empty_like(J)
        for j in range(J.shape[1]):
            e = np.zeros(J.shape[1])
            e[j] = h
            vals = []
            for s in (1.0, -1.0):
                ex, eu, ey = s * e[:sp.ndx], s * e[sp.ndx:sp.ndx + r.nu], s * e[sp.ndx + r.nu:]
                vals.append(np.asarray(F(sp.integrate(xv, ex), uv + eu, sp.integrate(yv, ey))).ravel())
            fd[:, j] = (vals[0] - vals[1]) / (2 * h)
        err = np.max(np.abs(J - fd))
        assert np.all(np.isfinite(J))
        # central difference: truncation h²/6·|F‴| ≈ 2e-11·|F‴| plus rounding ≈ u·|F|/h ≈ 1e-11·|F|;
        # 1e-6 leaves room for |F‴|, |F| up to ~1e4 relative to |J|; a wrong Jacobian entry fails
        assert err <= 1e-6 * max(1.0, np.max(np.abs(J))), f"{name}/{scheme}: |J - FD| = {err:.2e}"


# --------------------------------------------------------------------------- exact trajectories
def test_residual_vanishes_at_rest_in_the_hanging_equilibrium():
    """At rest (q_{k-1} = q_k = q_{k+1}) the DEL reduces to −dt g(q): zero exactly at an
    equilibrium. q = 0 is upright for this model; the hanging equilibrium is near
    (π, 0) (the link COMs are slightly off-axis), found by Newton on g(q) = 0."""
    r = robot("double_pendulum")
    q = np.array([np.pi, 0.0])
    for _ in range(20):
        g = pin.computeGeneralizedGravity(r.model, r.data, q)
        q = q - np.linalg.solve(pin.computeGeneralizedGravityDerivatives(r.model, r.data, q), g)
    assert np.max(np.abs(pin.computeGeneralizedGravity(r.model, r.data, q))) < 1e-14
    for dt in (0.01, 0.1):
        F = VariationalIntegrator().residual(r, None, dt)
        x = np.concatenate([q, np.zeros(2)])
        assert np.max(np.abs(np.asarray(F(x, np.zeros(r.nu), x)))) < 1e-14


@pytest.mark.parametrize("name", ["solo8", "solo12"])
def test_residual_vanishes_on_rigid_free_fall(name):
    """An unactuated multibody in free fall with locked joints and constant base
    orientation translates along p(t) = p0 + v0 t + g t²/2. The trapezoidal DEL is
    exact on it (the central second difference of a parabola is exact), including
    the rotational and joint rows of the DEL."""
    r = robot(name)
    dt = 0.05
    F = VariationalIntegrator().residual(r, None, dt)
    q_ref = pin.randomConfiguration(r.model, -np.ones(r.nq), np.ones(r.nq))
    q_ref[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(0.3, -0.2, 0.5)).coeffs()
    v0, g = np.array([0.3, -0.2, 1.0]), r.model.gravity.linear

    def q_at(k):
        q = q_ref.copy()
        t = k * dt
        q[:3] += v0 * t + 0.5 * g * t * t
        return q

    def x_at(k):  # v_k = (q_k ⊖ q_{k-1}) / dt
        return np.concatenate([q_at(k), pin.difference(r.model, q_at(k - 1), q_at(k)) / dt])

    for k in (1, 5):
        assert np.max(np.abs(np.asarray(F(x_at(k), np.zeros(r.nu), x_at(k + 1))))) < 1e-12


def test_second_order_convergence_on_the_double_pendulum():
    """Configuration error at t = 0.5 s against a fine RK4 reference: order ≈ 2.

    Released from rest at t = 0, the motion is time-symmetric, q(−dt) = q(dt), so the
    consistent discrete velocity is v_0 = (q_0 ⊖ q(dt))/dt (v_0 = 0 would be an O(dt)
    start)."""
    r = robot("double_pendulum")
    x0 = np.array([np.pi + 1.0, 0.5, 0.0, 0.0])
    h = 2.5e-4
    ref = simulate(r, RK4(), x0, np.zeros((2000, r.nu)), h).xs
    errs = []
    for dt in (0.01, 0.005):
        v0 = (x0[:2] - ref[round(dt / h)][:2]) / dt
        xs = simulate(r, VariationalIntegrator(), np.concatenate([x0[:2], v0]), np.zeros((round(0.5 / dt), r.nu)), dt).xs
        errs.append(np.max(np.abs(xs[-1][:2] - ref[-1][:2])))
    order = np.log2(errs[0] / errs[1])
    assert 1.7 < order < 2.5, f"observed order {order:.2f} (errors {errs})"


# --------------------------------------------------------------------------- energy
def _segment_energy(r: Robot, xs: np.ndarray) -> np.ndarray:
    """Discrete energy of segment k → k+1: the mean of E_m at both ends with the segment
    velocity v_{k+1} = (q_{k+1} ⊖ q_k)/dt (−∂L_d/∂dt of the trapezoidal L_d). Both
    schemes here have that state meaning (semi-implicit Euler: q_{k+1} = q_k ⊕ dt v_{k+1})."""
    nq = r.nq
    return np.array([0.5 * (r.mechanical_energy(xs[k][:nq], xs[k + 1][nq:])
                            + r.mechanical_energy(xs[k + 1][:nq], xs[k + 1][nq:])) for k in range(len(xs) - 1)])


def test_free_double_pendulum_energy_bounded_and_better_than_euler():
    """10 s of free motion at dt = 0.05 from a 1 rad swing (q = (π + 1, 0.5), at rest).

    The error is relative to the energy above the hanging rest state. This 10 cm
    pendulum's fast linear mode has ω ≈ 19.9 rad/s, so ω·dt ≈ 1 and errors of a few
    percent are what a second-order scheme gives at this step; measured (VI): max
    0.17, mean over the first second 0.015, over the last 0.011. Semi-implicit
    Euler at the same step blows up (non-finite state) within the 10 s."""
    r = robot("double_pendulum")
    dt, N = 0.05, 200
    x0 = np.array([np.pi + 1.0, 0.5, 0.0, 0.0])
    E0 = r.mechanical_energy(x0[:2], x0[2:])
    scale = E0 - r.mechanical_energy(np.array([np.pi, 0.0]), np.zeros(2))
    per_second = round(1.0 / dt)
    errors = {}
    for integ in (VariationalIntegrator(), SemiImplicitEuler()):
        res = simulate(r, integ, x0, np.zeros((N, r.nu)), dt)
        assert res.success, res.message
        with np.errstate(invalid="ignore", over="ignore"):
            rel = np.abs(_segment_energy(r, res.xs) - E0) / scale
        rel = np.where(np.isfinite(rel), rel, np.inf)
        errors[integ.name] = (rel.max(), rel[:per_second].mean(), rel[-per_second:].mean())
    vi_max, vi_first, vi_last = errors["variational"]
    assert vi_max < 0.3, errors
    assert vi_last <= 2.0 * vi_first, f"energy drift: {errors}"
    eu_max, _, eu_last = errors["euler"]
    assert eu_max > 2 * vi_max and eu_last > 2 * vi_last, errors


# --------------------------------------------------------------------------- contacts
def _standing_torques(r: Robot, integ, spec) -> np.ndarray:
    """Minimum-norm (u, λ) with B u + Dφᵀ λ = g(q0): torques that hold Solo at rest."""
    q0 = spec.q0
    J = np.asarray(integ.constraint_jacobian(r, spec)(q0))
    g = pin.computeGeneralizedGravity(r.model, r.data, q0)
    sol = np.linalg.lstsq(np.hstack([r.B, J.T]), g, rcond=None)[0]
    return sol[:r.nu]


def _foot_errors(r: Robot, spec, xs) -> np.ndarray:
    targets = [r.frame_position(spec.q0, f) for f in FEET]
    return np.array([[np.linalg.norm(r.frame_position(x[:r.nq], f) - p) for f, p in zip(FEET, targets)] for x in xs])


@pytest.mark.parametrize("name", ["solo8", "solo12"])
def test_constrained_integrator_keeps_feet_fixed(name):
    """(a) Standing-equilibrium torques, 1 s at dt = 0.01: the robot stays at rest with
    its feet on their targets. (b) Zero torques, 0.25 s: Solo collapses (the base
    drops > 5 cm; open loop it reaches the stretched-leg singularity after ≈ 0.3 s),
    and ‖φ(q)‖ stays at round-off along the way."""
    r = robot(name)
    spec = standing_spec(name)
    integ = ConstrainedVariationalIntegrator()
    x0 = integ.initial_state(r, spec)
    assert x0.size == r.nq + r.nv + 12
    dt = 0.01
    u_stand = _standing_torques(r, integ, spec)
    res = simulate(r, integ, x0, np.tile(u_stand, (100, 1)), dt, spec=spec, tol=1e-10)
    assert res.success, res.message
    assert np.max(_foot_errors(r, spec, res.xs)) <= 1e-9
    assert np.max(np.abs(res.xs[:, r.nq:r.nq + r.nv])) < 1e-9  # at rest
    res = simulate(r, integ, x0, np.zeros((25, r.nu)), dt, spec=spec, tol=1e-10)
    assert res.success, res.message
    assert res.xs[0, 2] - res.xs[-1, 2] > 0.05
    assert np.max(_foot_errors(r, spec, res.xs)) <= 1e-9


def test_static_force_balances_the_base():
    """λ0 of the initial state: least-squares standing forces for the guess torques
    u = g_joints(q0); they carry the robot's weight up to the least-squares compromise
    with the joint rows (measured: 99.7 %)."""
    r = robot("solo12")
    spec = standing_spec("solo12")
    lam = ConstrainedVariationalIntegrator().initial_state(r, spec)[r.nq + r.nv:].reshape(4, 3)
    weight = -sum(r.model.inertias[i].mass for i in range(1, r.model.njoints)) * r.model.gravity.linear[2]
    assert abs(lam[:, 2].sum() - weight) < 1e-2 * weight


def test_newton_stepper_reports_failure():
    r = robot("double_pendulum")
    stepper = NewtonStepper(r, VariationalIntegrator(), 0.05, tol=1e-30, max_iter=2)
    y, info = stepper.step(np.array([np.pi + 1.0, 0.5, 0.0, 0.0]), np.zeros(r.nu))
    assert not info.converged and info.iterations == 2
    with pytest.raises(RuntimeError, match="Newton did not converge"):
        stepper.step(np.array([np.pi + 1.0, 0.5, 0.0, 0.0]), np.zeros(r.nu), raise_on_failure=True)


# --------------------------------------------------------------------------- Solo tasks
@pytest.mark.parametrize("task", ["solo8_bowing", "solo12_spin"])
def test_solo_task_yaml_matches_build_and_is_feasible_at_start(task):
    import importlib

    import yaml

    cfg = yaml.safe_load(open(f"configs/problem/{task}.yaml"))
    module, fn = cfg.pop("_target_").rsplit(".", 1)
    build = getattr(importlib.import_module(module), fn)
    spec, default = build(**cfg), build()
    assert spec.T == default.T and [t.name for t in spec.terms] == [t.name for t in default.terms]
    r = spec.robot
    assert list(spec.contact_frames) == FEET
    for f in FEET:  # feet on the ground plane at the start
        assert abs(r.frame_position(spec.q0, f)[2]) < 1e-12
    for dt in (0.01, 0.02, 0.05, 0.1):
        for term in spec.terms:
            spec.stages_of(term, dt)  # raises when a target time is off the grid


def test_iddp_converges_on_solo8_bowing():
    """The paper reports ≈ 30 iterations (μ0 = 10); measured 27 at dt = 0.02."""
    from problems import solo8_bowing
    from solvers.iddp import IDDP

    spec = solo8_bowing.build()
    res = IDDP(max_iter=100, compile=False).solve_problem(spec, ConstrainedVariationalIntegrator(), 0.02)
    assert res.status == "converged", res.message
    assert res.trace[-1]["primal_residual"] <= 1e-8
    r = spec.robot
    assert np.max(_foot_errors(r, spec, res.xs)) <= 1e-8
    # the bow was made: base pitched by the target at T/2
    q_mid = res.xs[25, :r.nq]
    pitch = pin.rpy.matrixToRpy(pin.Quaternion(q_mid[6], q_mid[3], q_mid[4], q_mid[5]).toRotationMatrix())[1]
    assert abs(pitch - 0.2) < 1e-6
