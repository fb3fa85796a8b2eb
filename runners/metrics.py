"""The harness's own evaluation of a returned trajectory, the same for every solver.

Pure module (no Hydra, no IO): ``evaluate(spec, integrator, dt, result)`` rebuilds
the *hard* transcription of the task (hard terms as constraints, penalties as
costs — whatever the solver used internally) and measures on ``(xs, us)``:

* ``cost``: the task objective without any penalty on hard terms;
* ``constraint_errors``: ``max |r|`` per hard task term (path and terminal rows); for a box term
  ``lower ≤ r ≤ upper`` its violation ``max(r − upper, lower − r, 0)``;
* ``max_bound_violation``: the largest violation of the box terms (0 when the task has none);
* ``max_constraint_violation``: the largest of those (0 when there are none);
* ``max_dynamics_defect``: ``max |F(x_k, u_k, x_{k+1})|`` over the dynamics rows;
* ``initial_state_defect``: ``|x_0 ⊖ x̄_0|∞`` (a trajectory must start at the initial state);
* ``power_residual``: ``Σ_k |ΔE_m,k/Δt − P_k|``, ``P_k = ⟨B u_k, (q_{k+1} ⊖ q_k)/Δt⟩``, for the
  variational integrators with their own discrete energy (`variational_energy_defects`): the paper's
  "residual between the instantaneous mechanical power dE_m/dt and the control power ⟨u, q̇⟩" (§IV,
  Table III) summed over the nodes. A one-step defect of order Δt² divided by Δt, summed over
  N = T/Δt nodes: O(1) in Δt (a Riemann sum of the integrator's leading defect coefficient);
* ``energy_residual``: ``Σ_k |ΔE_m,k − ⟨B u_k, q_{k+1} ⊖ q_k⟩|`` with ``E_m`` from Pinocchio,
  the discrete work–energy balance (zero for an integrator that conserves it exactly); it is
  ``Δt ×`` the power residual, so O(Δt);
* ``final_joint_speed``: ``|v_N|∞``;
* ``success``: the solver reports convergence **and** every hard constraint, the dynamics and
  the initial state are met to ``spec.tolerance`` — measured here, never taken from the solver.

Non-finite trajectories give non-finite metrics and ``success = False``.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from problems import fixed_order
from problems.spec import transcribe

def _absmax(a: np.ndarray) -> float:
    """``max |a|`` (0 for an empty array; NaN if any entry is NaN)."""
    a = np.asarray(a, float)
    if a.size == 0:
        return 0.0
    if np.isnan(a).any():
        return math.nan
    return float(np.max(np.abs(a)))


def constraint_errors(ocp, values) -> dict[str, float]:
    """``{term name: max |r|}`` over the hard path rows (by label) and terminal rows; a box row
    counts its violation ``max(r − upper, lower − r, 0)``."""
    errors: dict[str, float] = {}
    labels = list(ocp.constraint_labels[ocp.n_dynamics:])
    path = values.c[:, ocp.n_dynamics:].copy()
    if ocp.n_inequality:
        path[:, path.shape[1] - ocp.n_inequality:] = bound_violations(ocp, values)
    for name in dict.fromkeys(labels):  # first-appearance order, unique
        cols = [i for i, lab in enumerate(labels) if lab == name]
        errors[name] = _absmax(path[:, cols])
    for name in dict.fromkeys(ocp.terminal_labels):
        rows = [i for i, lab in enumerate(ocp.terminal_labels) if lab == name]
        err = _absmax(values.cT[rows])
        errors[name] = max(errors[name], err) if name in errors else err
    return errors


def bound_violations(ocp, values) -> np.ndarray:
    """``max(b − upper, lower − b, 0)`` per box row and stage, ``(N, n_inequality)`` (NaN stays NaN)."""
    b = values.c[:, ocp.inequality_rows]
    v = np.maximum(b - ocp.stage_upper, ocp.stage_lower - b)
    return np.where(np.isnan(b), np.nan, np.maximum(v, 0.0))


def work_energy_defects(robot, xs: np.ndarray, us: np.ndarray) -> np.ndarray:
    """Per interval ``E_m(q_{k+1}, v_{k+1}) − E_m(q_k, v_k) − ⟨B u_k, q_{k+1} ⊖ q_k⟩`` (length N).

    ``E_m`` = kinetic + potential energy (Pinocchio); ``⊖`` is ``pinocchio.difference``
    (the displacement on the configuration manifold). States are ``x = (q, v, …)``;
    anything after ``v`` (contact impulses) is ignored. All NaN if the trajectory is not finite.
    """
    xs, us = np.asarray(xs, float), np.asarray(us, float)
    nq, nv = robot.nq, robot.nv
    if not (np.isfinite(xs).all() and np.isfinite(us).all()):
        return np.full(len(us), math.nan)
    qs, vs = xs[:, :nq], xs[:, nq:nq + nv]
    energies = np.array([robot.mechanical_energy(q, v) for q, v in zip(qs, vs)])
    # B u and the work in a fixed order (problems/fixed_order.py): BLAS's dot rounds by the CPU's kernels
    B = robot.B
    work = np.array([fixed_order.dot(fixed_order.matvec(B, us[k]), pin.difference(robot.model, qs[k], qs[k + 1]))
                     for k in range(len(us))])
    return np.diff(energies)[:len(us)] - work


#: integrators whose own discrete energy the power residual uses (integrators/variational.py)
VARIATIONAL = ("variational", "variational_constrained")


def variational_energy_defects(robot, xs: np.ndarray, us: np.ndarray, dt: float) -> np.ndarray:
    """Per node ``k = 0 … N−1``: ``E_d(q_k, q_{k+1}) − E_d(q_{k−1}, q_k) − ⟨B u_k, (q_{k+1} ⊖ q_{k−1})/2⟩``.

    ``E_d(q_a, q_b) = ½[T(q_a, ξ/Δt) + T(q_b, ξ/Δt)] + ½[V(q_a) + V(q_b)]``, ``ξ = q_b ⊖ q_a``, is
    ``−∂L_d/∂Δt`` of the trapezoidal discrete Lagrangian of the variational integrator (eq. 28): the
    scheme's own energy of interval ``(q_a, q_b)``. Its forced DEL (eq. 29–30) applies ``Δt B u_k`` at
    node ``k``, which works over half of each adjacent interval. ``q_{−1} = q_0 ⊕ (−Δt v_0)`` (the state
    holds the backward velocity). Contact impulses are not counted: on fixed feet they do no work to
    first order. All NaN if the trajectory is not finite.
    """
    xs, us = np.asarray(xs, float), np.asarray(us, float)
    model, nq, nv = robot.model, robot.nq, robot.nv
    if not (np.isfinite(xs).all() and np.isfinite(us).all()):
        return np.full(len(us), math.nan)
    qs = xs[:, :nq]
    q_prev = pin.integrate(model, qs[0], -dt * xs[0, nq:nq + nv])
    qs = np.vstack([q_prev, qs])  # qs[j] = q_{j−1}

    def energy(qa, qb):  # E_d = ½[E_m(q_a, v) + E_m(q_b, v)], one interval velocity v = ξ/Δt at both ends
        v = pin.difference(model, qa, qb) / dt
        return 0.5 * (robot.mechanical_energy(qa, v) + robot.mechanical_energy(qb, v))

    E = np.array([energy(qs[j], qs[j + 1]) for j in range(len(us) + 1)])  # E[j] = E_{j−½}
    B = robot.B
    work = np.array([fixed_order.dot(fixed_order.matvec(B, us[k]), pin.difference(model, qs[k], qs[k + 2])) / 2
                     for k in range(len(us))])
    return np.diff(E) - work


def _sum_abs(d: np.ndarray) -> float:
    return math.nan if np.isnan(d).any() else float(np.sum(np.abs(d)))


def energy_residual(robot, xs: np.ndarray, us: np.ndarray) -> float:
    """``Σ_k |ΔE_m,k − W_k|``: the discrete work–energy balance (see `work_energy_defects`)."""
    return _sum_abs(work_energy_defects(robot, xs, us))


def power_residual(robot, xs: np.ndarray, us: np.ndarray, dt: float, integrator: str = "") -> float:
    """``Σ_k |ΔE_m,k/Δt − P_k|`` with ``P_k = ⟨B u_k, (q_{k+1} ⊖ q_k)/Δt⟩`` (paper §IV, Table III);
    for an ``integrator`` in `VARIATIONAL`, with that scheme's own energy (`variational_energy_defects`).

    Summed, not averaged, over the nodes: the mean over intervals (``/N``) and the Δt-weighted sum
    (``×Δt``, which is `energy_residual`) would both be O(Δt), whereas the paper's values are flat in Δt.
    """
    return _power(robot, xs, us, dt, integrator, work_energy_defects(robot, xs, us))


def _power(robot, xs, us, dt: float, integrator: str, work_energy: np.ndarray) -> float:
    """`power_residual`, reusing the work–energy defects when the integrator's own energy is E_m."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    defects = variational_energy_defects(robot, xs, us, dt) if integrator in VARIATIONAL else work_energy
    return _sum_abs(defects / dt)


def evaluate(spec, integrator, dt: float, result) -> dict:
    """All harness metrics of ``result`` (see the module docstring)."""
    robot = spec.robot
    ocp = transcribe(spec, integrator, dt)  # hard transcription, built once per call
    xs, us = np.asarray(result.xs, float), np.asarray(result.us, float)
    N = ocp.N
    if xs.shape != (N + 1, ocp.space.nx) or us.shape != (N, ocp.nu):
        raise ValueError(f"result trajectory shapes xs {xs.shape}, us {us.shape} do not match "
                         f"N={N}, nx={ocp.space.nx}, nu={ocp.nu}")
    values = ocp.values(xs, us)
    errors = constraint_errors(ocp, values)
    max_violation = max(errors.values()) if errors else 0.0
    if any(math.isnan(e) for e in errors.values()):
        max_violation = math.nan
    dyn = _absmax(values.c[:, :ocp.n_dynamics])
    bound = _absmax(bound_violations(ocp, values)) if ocp.n_inequality else 0.0
    x0_defect = _absmax(ocp.space.difference(ocp.x0, xs[0]))
    cost = values.total_cost
    defects = work_energy_defects(robot, xs, us)
    tol = float(spec.tolerance)
    success = bool(result.solver_converged and math.isfinite(cost)
                   and max_violation <= tol and bound <= tol and dyn <= tol and x0_defect <= tol)
    return {
        "success": success,
        "cost": float(cost),
        "constraint_errors": errors,
        "max_constraint_violation": float(max_violation),
        "max_bound_violation": float(bound),
        "max_dynamics_defect": float(dyn),
        "initial_state_defect": float(x0_defect),
        "energy_residual": _sum_abs(defects),
        "power_residual": _power(robot, xs, us, float(dt), integrator.name, defects),
        "final_joint_speed": _absmax(xs[-1, robot.nq:robot.nq + robot.nv]),
        "N": N,
    }
