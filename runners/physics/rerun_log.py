"""A run as a Rerun recording (``trajectory.rrd``): the motion in 3D and the solver trace.

``write_rrd(path, spec, xs, us, dt, trace=...)`` writes, with rerun-sdk's file sink:

* timeline ``time`` (seconds, one row per node ``k = 0…N``, i.e. N+1 frames):
  ``world/robot/skeleton`` (line strips between the joint origins of Pinocchio's forward
  kinematics, plus joint → tracked/contact frame), ``world/robot/joints`` (points),
  ``world/robot/links/<joint>`` (the joint placement as a ``Transform3D``) under which the
  link's visual meshes are logged once, statically (``Asset3D`` of the ``.stl``/``.obj`` files,
  ``meshes=True``), ``world/plan/ee`` (the tracked frame / base position) and
  ``controls/u<i>`` (scalars, nodes 0…N−1);
* static: ``world/targets`` (the hard FramePosition targets and free-flyer base targets, with
  their names as labels), ``world/plan/path`` (the whole planned end-effector / base path);
* with ``replay`` (``{"feedback": qs, "feedforward": qs}`` of `runners.physics.replay.simulate`):
  ``world/replay/<variant>/skeleton`` on the same timeline and ``world/replay/<variant>/path``;
* timeline ``iteration``: ``solver/<key>`` for ``primal_residual``, ``dual_residual``, ``mu``,
  ``alpha`` (and ``cost``, ``rho`` where the trace has them), plus ``solver/log10_<key>`` of the
  residuals and ``mu`` (the residuals span many decades).

Open it with ``python -m runners.physics.view <run dir>`` (or ``rerun trajectory.rrd``).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin

#: trace keys logged as scalar series (those present in the trace)
TRACE_SERIES = ("primal_residual", "dual_residual", "mu", "alpha", "cost", "rho")
LOG_SERIES = ("primal_residual", "dual_residual", "mu")
COLORS = {"plan": (80, 80, 90), "feedback": (30, 140, 230), "feedforward": (230, 80, 40)}


def _segments(robot, q: np.ndarray, extra_frames) -> tuple[list[np.ndarray], np.ndarray]:
    """Skeleton strips (`runners.physics.motion_figures.skeleton`) and joint origins at ``q``."""
    from runners.physics.motion_figures import skeleton

    strips = [np.array(seg) for seg in skeleton(robot, q, extra_frames)]  # runs the forward kinematics
    return strips, np.array([robot.data.oMi[i].translation for i in range(1, robot.model.njoints)])


def _targets(spec, dt: float) -> tuple[np.ndarray, list[str]]:
    """The task's point targets (`runners.physics.motion_figures.markers`) and their names."""
    from runners.physics.motion_figures import markers

    ms = markers(spec, dt)
    return (np.array([m["pos"] for m in ms]) if ms else np.zeros((0, 3))), [m["name"] for m in ms]


def write_rrd(path: str | Path, spec, xs, us, dt: float, trace: list[dict] | None = None, title: str | None = None,
              replay: dict | None = None, meshes: bool = True) -> Path:
    """Write the recording to ``path`` (overwritten); return the path."""
    import rerun as rr

    from runners.physics.motion_figures import path_points
    from runners.physics.replay import tracked_frames

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    robot = spec.robot
    xs, us = np.asarray(xs, float), np.asarray(us, float)
    qs = xs[:, :robot.nq]
    N = len(xs) - 1
    times = dt * np.arange(N + 1)
    frames = tracked_frames(spec)
    extra = list(dict.fromkeys(list(spec.contact_frames) + frames))

    rec = rr.RecordingStream("iddp_bench", recording_id=title or spec.name)
    rec.save(str(path))
    rec.send_recording_name(title or spec.name)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    pts, labels = _targets(spec, dt)
    if len(pts):
        rec.log("world/targets", rr.Points3D(pts, radii=0.02, colors=(220, 30, 30), labels=labels, show_labels=True),
                static=True)

    plan_path = path_points(spec, qs)
    rec.log("world/plan/path", rr.LineStrips3D([plan_path], radii=0.004, colors=(255, 140, 0)), static=True)
    mesh_list = _log_meshes(rec, robot) if meshes else {}

    sims = {k: np.asarray(v, float) for k, v in (replay or {}).items() if v is not None}
    for name, qsim in sims.items():
        ok = ~np.isnan(qsim).any(axis=1)
        if ok.any():
            rec.log(f"world/replay/{name}/path", rr.LineStrips3D([path_points(spec, qsim[ok])], radii=0.003, colors=COLORS[name]),
                    static=True)

    for k in range(N + 1):
        rec.set_time("time", duration=float(times[k]))
        strips, joints = _segments(robot, qs[k], extra)
        rec.log("world/robot/skeleton", rr.LineStrips3D(strips, radii=0.012, colors=COLORS["plan"]))
        rec.log("world/robot/joints", rr.Points3D(joints, radii=0.018, colors=(40, 40, 40)))
        rec.log("world/plan/ee", rr.Points3D([plan_path[k]], radii=0.02, colors=(255, 140, 0)))
        for j in mesh_list:
            M = robot.data.oMi[j]
            quat = pin.Quaternion(M.rotation).coeffs()  # x, y, z, w
            rec.log(f"world/robot/links/{robot.model.names[j]}",
                    rr.Transform3D(translation=M.translation, quaternion=rr.Quaternion(xyzw=quat)))
        for name, qsim in sims.items():
            if not np.isnan(qsim[k]).any():
                s, _ = _segments(robot, qsim[k], extra)
                rec.log(f"world/replay/{name}/skeleton", rr.LineStrips3D(s, radii=0.008, colors=COLORS[name]))
        if k < N:
            for i in range(us.shape[1]):
                rec.log(f"controls/u{i}", rr.Scalars(float(us[k, i])))

    rec.reset_time()
    trace = list(trace or [])
    if trace:
        its = np.array([int(e.get("iter", i)) if e.get("iter") is not None else i for i, e in enumerate(trace)])
        for key in TRACE_SERIES:
            vals = np.array([_num(e.get(key)) for e in trace], float)
            if key not in trace[0] and np.isnan(vals).all():
                continue
            idx = [rr.TimeColumn("iteration", sequence=its)]
            rec.send_columns(f"solver/{key}", indexes=idx, columns=rr.Scalars.columns(scalars=vals))
            if key in LOG_SERIES:
                with np.errstate(divide="ignore", invalid="ignore"):
                    lv = np.where(vals > 0, np.log10(vals), np.nan)
                rec.send_columns(f"solver/log10_{key}", indexes=idx, columns=rr.Scalars.columns(scalars=lv))
    rec.flush()
    rec.disconnect()
    return path


def _num(v) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return math.nan
    return x if math.isfinite(x) else math.nan


def _log_meshes(rec, robot) -> list[int]:
    """Static ``Asset3D`` meshes under ``world/robot/links/<joint>/<geom>``; the joints that have some."""
    import rerun as rr

    from runners.physics.mujoco_model import visual_meshes

    joints = []
    for n, vm in enumerate(visual_meshes(robot)):
        if vm.joint == 0 and not robot.has_free_flyer:
            base = "world/robot/fixed"
        else:
            base = f"world/robot/links/{robot.model.names[vm.joint]}"
            joints.append(vm.joint)
        ent = f"{base}/{rr.escape_entity_path_part(vm.name)}_{n}"
        P = vm.placement
        rec.log(ent, rr.Transform3D(translation=P.translation, quaternion=rr.Quaternion(xyzw=pin.Quaternion(P.rotation).coeffs()),
                                    scale=vm.scale), static=True)
        rec.log(ent, rr.Asset3D(path=vm.path, albedo_factor=tuple(float(c) for c in vm.rgba)), static=True)
    return sorted(set(joints))
