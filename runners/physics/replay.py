"""Physical check: play a planned trajectory's torques back in MuJoCo at 1 ms.

``replay(spec, xs, us, dt, K)`` starts MuJoCo (the twin of `runners.physics.mujoco_model`, identical
rigid-body dynamics) at the task's initial state and integrates it with RK4 at ``sim_dt``
under the planned controls, then measures how the *physical* motion differs from the plan:
the discretization error of the transcription (an Euler step of 0.1 s is not a 1 ms RK4
simulation) shows up here and nowhere else.

Control law (choices):

* feedforward: ``u_k`` held constant (zero-order hold, what a torque-controlled robot does with a
  control sequence). ``control_timing="interval"`` (the default, for every integrator) holds it on
  ``[t_k, t_{k+1})``; ``"node"`` holds it on ``[t_k − dt/2, t_k + dt/2)`` (clipped to ``[0, T]``,
  ``u_{N−1}`` for the last half step), the continuous reading of the variational integrators'
  impulse ``dt B u_k`` lumped at node ``k`` (paper eq. 30). Measured on smooth controls rolled out
  by the variational integrator (UR5, dt = 0.1/0.05/0.02), ``node`` replays drift *more*: the plan's
  initial state ``v_0 = (q_0 ⊖ q_{−1})/dt = 0`` gives it the whole impulse ``dt (B u_0 − g)`` by
  ``t = dt/2`` while a simulation starting at rest at ``t = 0`` gets half of it, a velocity offset
  that persists; with ``interval`` the offset ``dt (B u_k − g)/2`` changes sign along the motion.
  So the runner replays every integrator with ``interval``.
* feedback (``feedback=True``): the solver's own discrete policy, evaluated **once per interval
  at its start** and held with the feedforward: ``u = u_ff + K_k (x_sim(t_k) ⊖ x̄_k)``,
  ``⊖`` on the state manifold (``q_sim ⊖ q̄`` by ``pinocchio.difference``, ``v_sim − v̄``). That is
  the policy the Riccati/KKT gains were computed for (δu_k = K_k δx_k in the discrete problem);
  re-evaluating it at every 1 ms step against an interpolated plan would be a different
  controller. For states with appended contact forces (``z = (q, v, λ)``) only the ``(q, v)``
  columns of ``K`` are used (δλ = 0: forces are not a MuJoCo state). For the variational
  integrators ``v̄_k`` is the backward discrete velocity, compared as is with MuJoCo's
  instantaneous one (an O(dt) mismatch the feedback partly fights).

Measured (keys of the returned dict; lengths in m, angles in rad, energies in J):

* ``replay_tracking_error`` / ``_final``: max over nodes (and at ``T``) of ``‖p_sim − p̄‖`` of the
  tracked frames (the task's FramePosition frames, else its contact frames, else the model's last
  frame);
  ``replay_joint_error``: max ``|q_sim ⊖ q̄|∞`` over the joint coordinates;
* free-flyer: ``replay_base_error`` / ``_final`` (base position) and ``replay_base_rotation_error``;
* ``replay_constraint_errors``: ``{term: max |r|∞}`` of every *hard* task term evaluated on the
  MuJoCo state at its times (and the applied control), ``replay_constraint_error`` their max;
  ``replay_waypoint_error``: the largest Euclidean miss of the hard FramePosition terms (m);
* ``replay_energy_residual``: ``Σ_k |E(t_{k+1}) − E(t_k) − ∫ τ·q̇ dt|`` over the plan intervals,
  ``E`` = MuJoCo's kinetic + potential energy, ``τ`` the applied joint torques (exact work of the
  held torque over each 1 ms step: ``τ·Δq``); with contacts, ``replay_contact_work`` (the work of
  the contact forces, left-Riemann estimate, included in the residual's imbalance) is reported too;
* legged robots: ``foot_slip`` (max horizontal displacement of a foot from its initial position),
  ``foot_lift`` (max rise of a foot), ``foot_contact_fraction`` (smallest fraction of the steps a
  foot touched the ground);
* ``replay_diverged`` (non-finite state or a MuJoCo instability warning: the metrics then cover the
  part simulated), ``replay_final_joint_speed``, and the settings used.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from problems import fixed_order
from problems.terms import FramePosition, residual_function
from runners.physics.mujoco_model import MjRobot, model_for_spec

CONTROL_TIMINGS = ("interval", "node")


def tracked_frames(spec) -> list[str]:
    frames = [t.frame for t in spec.terms if isinstance(t, FramePosition) and t.frame]
    if not frames:
        frames = list(spec.contact_frames) or [spec.robot.model.frames[len(spec.robot.model.frames) - 1].name]
    return list(dict.fromkeys(frames))


def replay(spec, xs, us, dt: float, K=None, sim_dt: float = 0.001, feedback: bool = True,
           control_timing: str = "interval", mj: MjRobot | None = None) -> dict:
    """Simulate the plan ``(xs, us)`` in MuJoCo and measure it (see the module docstring)."""
    return simulate(spec, xs, us, dt, K=K, sim_dt=sim_dt, feedback=feedback, control_timing=control_timing,
                    mj=mj)["metrics"]


def simulate(spec, xs, us, dt: float, K=None, sim_dt: float = 0.001, feedback: bool = True,
             control_timing: str = "interval", mj: MjRobot | None = None, residuals: dict | None = None) -> dict:
    """`replay` plus the simulated node states: ``{"metrics", "qs", "vs", "us_applied"}``.
    ``residuals``: the hard terms' `hard_residuals` (built here when not given)."""
    import mujoco

    robot = spec.robot
    nq, nv, nu = robot.nq, robot.nv, robot.nu
    xs, us = np.asarray(xs, float), np.asarray(us, float)
    N = len(us)
    if us.ndim != 2 or us.shape[1] != nu or xs.shape[0] != N + 1 or xs.shape[1] < nq + nv:
        raise ValueError(f"replay: xs {xs.shape} / us {us.shape} do not match nq={nq}, nv={nv}, nu={nu}")
    if abs(N * dt - spec.T) > 1e-9 * max(1.0, spec.T):
        raise ValueError(f"replay: {N} intervals of dt={dt} do not span the task horizon T={spec.T}")
    if control_timing not in CONTROL_TIMINGS:
        raise ValueError(f"control_timing must be one of {CONTROL_TIMINGS}, got {control_timing!r}")
    if not sim_dt > 0:
        raise ValueError(f"sim_dt must be > 0, got {sim_dt}")
    n_sub = round(dt / sim_dt)
    if n_sub < 1 or abs(n_sub * sim_dt - dt) > 1e-9 * dt:
        raise ValueError(f"dt={dt} must be a multiple of sim_dt={sim_dt}")
    if feedback:
        if K is None:
            raise ValueError("replay with feedback needs the solver's gains K (N, nu, ndx)")
        K = np.asarray(K, float)
        if K.shape[:2] != (N, nu) or K.shape[2] < 2 * nv:
            raise ValueError(f"gains K {K.shape} do not match (N={N}, nu={nu}, ndx>={2 * nv})")
        K = K[:, :, :2 * nv]
    qbar, vbar = xs[:, :nq], xs[:, nq:nq + nv]
    if mj is None:
        mj = model_for_spec(spec, timestep=sim_dt)
    elif abs(mj.model.opt.timestep - sim_dt) > 1e-15:
        raise ValueError(f"the MuJoCo model's timestep {mj.model.opt.timestep} differs from sim_dt={sim_dt}")
    m = mj.model
    d = mujoco.MjData(m)
    mj.set_state(d, spec.q0, spec.v0)
    mujoco.mj_forward(m, d)

    qs, vs, energies = np.full((N + 1, nq), np.nan), np.full((N + 1, nv), np.nan), np.full(N + 1, np.nan)
    u_applied = np.full((N, nu), np.nan)
    work, contact_work = np.zeros(N), np.zeros(N)
    act_v = np.asarray(robot.actuated, int)  # Pinocchio velocity indices of the actuated joints
    dof_of_pin_v = dict(zip(mj.pin_v.tolist(), mj.mj_v.tolist()))
    q_of_pin_v = dict(zip(mj.pin_v.tolist(), mj.mj_q.tolist()))
    act_dof = np.array([dof_of_pin_v[i] for i in act_v], int)
    act_qadr = np.array([q_of_pin_v[i] for i in act_v], int)
    Bsel = robot.B[act_v]  # τ_actuated = Bsel u
    motors = m.nu > 0  # a model with drives (ctrl_range): controls go through d.ctrl, one motor per control
    feet = list(mj.foot_geoms)
    foot0 = np.array(d.geom_xpos[feet]) if feet else np.zeros((0, 3))
    foot_slip, foot_lift = 0.0, 0.0
    foot_touch = np.zeros(len(feet))
    n_steps, diverged = 0, False
    T = N * dt

    def ff_index(t_mid: float) -> int:
        if control_timing == "interval":
            return min(int(t_mid // dt), N - 1)
        return min(int(math.floor(t_mid / dt + 0.5)), N - 1)

    def node(k: int) -> None:
        q, v = mj.get_state(d)
        qs[k], vs[k] = q, v
        energies[k] = float(d.energy[0] + d.energy[1])

    ctrl_lo, ctrl_hi = m.actuator_ctrlrange[:, 0].copy(), m.actuator_ctrlrange[:, 1].copy()
    # MuJoCo resets the state (and counts a warning) on a non-finite or huge position, velocity or
    # acceleration: any of the three ends the replay
    unstable = [d.warning[w] for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                                       mujoco.mjtWarning.mjWARN_BADQACC)]
    # the step loop runs ~1500 times per replay: views bound once (d.qpos etc. build a new array per access),
    # the actuated coordinates as a slice when they are contiguous (a copy by slice, not by index array)
    qpos, qvel, qfrc_applied, ctrl = d.qpos, d.qvel, d.qfrc_applied, d.ctrl
    lo = int(act_qadr[0]) if act_qadr.size else 0
    act_q = slice(lo, lo + act_qadr.size) if np.array_equal(act_qadr, np.arange(lo, lo + act_qadr.size)) else act_qadr
    step = mujoco.mj_step
    node(0)
    for k in range(N):
        u_fb = np.zeros(nu)
        if feedback:
            dx = np.concatenate([pin.difference(robot.model, qbar[k], qs[k]), vs[k] - vbar[k]])
            u_fb = fixed_order.matvec(K[k], dx)  # fixed order: BLAS's dgemv rounds by the CPU's kernels
        held = -1  # the feedforward index the applied control was computed for (it changes at most per interval)
        work_k = 0.0
        for s in range(n_sub):
            i_ff = ff_index((k * n_sub + s + 0.5) * sim_dt)
            if i_ff != held:  # MuJoCo keeps ctrl and qfrc_applied between steps: set them when they change
                held = i_ff
                u = us[i_ff] + u_fb
                if motors:  # the drives saturate at their ctrlrange (the task's torque limits)
                    u = np.clip(u, ctrl_lo, ctrl_hi)
                    ctrl[:] = u
                    tau = Bsel @ u
                else:
                    tau = Bsel @ u
                    qfrc_applied[:] = 0.0
                    qfrc_applied[act_dof] = tau
            if s == 0:
                u_applied[k] = u
            qpos_before = qpos[act_q].copy()
            if feet:
                qvel_before = qvel.copy()
            step(m, d)  # forward(state) → integrate; d.qfrc_constraint belongs to the pre-step state
            n_steps += 1
            work_k += fixed_order.dot(tau, qpos[act_q] - qpos_before)
            if feet:
                contact_work[k] += fixed_order.dot(d.qfrc_constraint, qvel_before) * sim_dt
                pos = d.geom_xpos[feet]
                foot_slip = max(foot_slip, float(np.max(np.linalg.norm(pos[:, :2] - foot0[:, :2], axis=1))))
                foot_lift = max(foot_lift, float(np.max(pos[:, 2] - foot0[:, 2])))
                touching = set(np.asarray(d.contact.geom[:d.ncon]).ravel().tolist())
                foot_touch += [g in touching for g in feet]
            if unstable[0].number or unstable[1].number or unstable[2].number or not (
                    math.isfinite(qpos.sum()) and math.isfinite(qvel.sum())):
                diverged = True
                break
        work[k] = work_k
        if diverged:
            break
        mujoco.mj_forward(m, d)  # energy and kinematics of the node state
        node(k + 1)

    metrics = _metrics(spec, mj, dt, qbar, vbar, qs, vs, energies, work, contact_work, u_applied,
                       hard_residuals(spec) if residuals is None else residuals)
    metrics.update(replay_feedback=bool(feedback), replay_control_timing=control_timing, replay_sim_dt=float(sim_dt),
                   replay_steps=int(n_steps), replay_diverged=bool(diverged), replay_horizon=float(T))
    if feet:
        metrics.update(foot_slip=foot_slip, foot_lift=foot_lift,
                       foot_contact_fraction=float(np.min(foot_touch) / max(n_steps, 1)),
                       replay_contact_work=float(np.nansum(np.abs(contact_work))))
    return {"metrics": metrics, "qs": qs, "vs": vs, "us_applied": u_applied}


def _nanmax(values) -> float:
    a = np.asarray(list(values), float)
    return float(np.max(a)) if a.size and not np.isnan(a).all() and not np.isnan(a).any() else math.nan


def hard_residuals(spec) -> dict:
    """``r(q, v, u, target)`` of every hard term of the task, by name (CasADi functions: build once per task)."""
    robot = spec.robot
    return {t.name: residual_function(t, robot, robot.nq, robot.nv, robot.nu) for t in spec.terms if t.hard}


def _metrics(spec, mj, dt, qbar, vbar, qs, vs, energies, work, contact_work, u_applied, residuals) -> dict:
    robot = spec.robot
    model, data = robot.model, robot.data
    N = len(work)
    done = ~np.isnan(qs).any(axis=1)  # nodes reached
    frames = tracked_frames(spec)
    fids = [robot.frame_id(f) for f in frames]

    def positions(q):
        pin.framesForwardKinematics(model, data, q)
        return np.array([data.oMf[f].translation for f in fids])

    ee_err = np.full(N + 1, np.nan)
    joint_err = np.full(N + 1, np.nan)
    base_err, base_rot = np.full(N + 1, np.nan), np.full(N + 1, np.nan)
    j0 = 6 if mj.free_flyer else 0
    for k in np.flatnonzero(done):
        ee_err[k] = float(np.max(np.linalg.norm(positions(qs[k]) - positions(qbar[k]), axis=1)))
        dq = pin.difference(model, qbar[k], qs[k])
        joint_err[k] = float(np.max(np.abs(dq[j0:]))) if dq.size > j0 else 0.0
        if mj.free_flyer:
            base_err[k] = fixed_order.norm(qs[k][:3] - qbar[k][:3])
            Ra, Rb = mj.base_rotation(qbar[k]), mj.base_rotation(qs[k])
            base_rot[k] = fixed_order.norm(pin.log3(fixed_order.matmul(Ra.T, Rb)))
    complete = bool(done.all())

    def mx(a):
        return float(np.nanmax(a)) if complete else math.nan

    out = {
        "replay_tracked_frames": frames,
        "replay_tracking_error": mx(ee_err),
        "replay_tracking_error_final": float(ee_err[N]),
        "replay_joint_error": mx(joint_err),
        "replay_final_joint_speed": float(np.max(np.abs(vs[N]))) if complete else math.nan,
    }
    if mj.free_flyer:
        out.update(replay_base_error=mx(base_err), replay_base_error_final=float(base_err[N]),
                   replay_base_rotation_error=mx(base_rot))

    # hard task terms on the simulated state (and the control actually applied)
    errors, waypoints = {}, {}
    for term in spec.terms:
        if not term.hard:
            continue
        f = residuals[term.name]
        target = np.asarray(term.target, float).ravel()
        errs, dists = [], []
        for k in spec.stages_of(term, dt):
            if not done[k]:
                errs.append(math.nan), dists.append(math.nan)
                continue
            u = u_applied[min(k, N - 1)] if term.uses_control else np.zeros(robot.nu)
            r = np.asarray(f(qs[k], vs[k], u, target), float).ravel()
            if term.inequality:  # a box counts its violation
                lo, up = term.bounds(r.size)
                r = r - np.clip(r, lo, up)
            errs.append(float(np.max(np.abs(r))) if r.size else 0.0)
            dists.append(fixed_order.norm(r))
        errors[term.name] = _nanmax(errs)
        if isinstance(term, FramePosition):
            waypoints[term.name] = _nanmax(dists)
    out["replay_constraint_errors"] = errors
    out["replay_constraint_error"] = _nanmax(errors.values()) if errors else 0.0
    out["replay_waypoint_errors"] = waypoints
    out["replay_waypoint_error"] = _nanmax(waypoints.values()) if waypoints else None

    dE = np.diff(energies)
    out["replay_energy_residual"] = float(np.sum(np.abs(dE - work))) if complete else math.nan
    out["replay_actuation_work"] = float(np.sum(work)) if complete else math.nan
    return out


def replay_record(spec, integrator, dt: float, result, sim_dt: float = 0.001) -> tuple[dict, dict | None]:
    """The record's ``replay`` entry for a solver result: both variants (with the solver's
    feedback gains when it has them, and feedforward only), plus the simulated node
    configurations ``{"feedback": qs, "feedforward": qs}`` for visualization."""
    import mujoco

    timing = "interval"  # for every integrator: see the module docstring
    entry = {"engine": "mujoco", "mujoco_version": mujoco.__version__, "sim_dt": sim_dt, "integrator": "RK4",
             "control_timing": timing, "feedback_policy": "u_k + K_k (x_sim(t_k) [-] x_k), held over interval k"}
    xs, us = np.asarray(result.xs, float), np.asarray(result.us, float)
    if not (np.isfinite(xs).all() and np.isfinite(us).all()):
        entry.update(feedback=None, feedforward=None, message="non-finite trajectory: not replayed")
        return entry, None
    mj = model_for_spec(spec, timestep=sim_dt)
    sims, residuals = {}, hard_residuals(spec)
    ff = simulate(spec, xs, us, dt, sim_dt=sim_dt, feedback=False, control_timing=timing, mj=mj, residuals=residuals)
    entry["feedforward"], sims["feedforward"] = ff["metrics"], ff["qs"]
    K = getattr(result, "K", None)
    if K is None:
        entry["feedback"] = None
        entry["message"] = f"solver {getattr(result, 'solver', '')!r} returned no feedback gains"
    else:
        fb = simulate(spec, xs, us, dt, K=K, sim_dt=sim_dt, feedback=True, control_timing=timing, mj=mj,
                      residuals=residuals)
        entry["feedback"], sims["feedback"] = fb["metrics"], fb["qs"]
    return entry, sims
