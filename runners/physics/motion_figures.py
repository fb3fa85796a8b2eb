"""Motion filmstrips (paper Figs. 3–5): a planned trajectory drawn as ~6 snapshots side by side.

    python -m runners.physics.motion_figures <run_dir> [--out file.png] [--frames 6] [--renderer auto|mujoco|matplotlib]

``<run_dir>`` holds ``record.json`` + ``trajectory.npz`` (what ``python -m runners.solve`` writes);
the task is rebuilt from the record's resolved problem options and seed. Default output by task:
``paper/figures/figure3_ur5.png`` (ur5_waypoints), ``figure4_solo8_bowing.png``,
``figure5_solo12_spin.png``; other tasks ``<run_dir>/motion.png``.

Renderer: offscreen MuJoCo (the twin of `runners.physics.mujoco_model`, the robot's meshes) through EGL
(``MUJOCO_GL=egl``; OSMesa when only that is installed); when no GL context can be made, a
matplotlib stick figure of the Pinocchio joint/frame placements. The renderer used is printed and
returned. Markers: the hard FramePosition targets (red; green in the snapshot at their time), the
planned end-effector / base path (orange), and for free-flyer tasks the base heading (orange
arrow, body x axis) and the base targets (blue; with the target heading at their time).
The snapshots are the configurations *of the plan* (kinematic playback), not of a simulation.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

from runners.physics import mujoco_model  # selects the offscreen GL backend before mujoco is imported
from problems.terms import ConfigurationTarget, FramePosition

ROOT = Path(__file__).resolve().parents[2]
FIGURES = {"ur5_waypoints": "figure3_ur5.png", "solo8_bowing": "figure4_solo8_bowing.png",
           "solo12_spin": "figure5_solo12_spin.png"}
#: camera (azimuth, elevation [deg], distance factor) per task family
CAMERAS = {"ur5": (135.0, -22.0, 1.45), "solo8": (90.0, -8.0, 1.5), "solo12": (120.0, -35.0, 1.5),
           "double_pendulum": (0.0, -5.0, 2.0)}
RENDERERS = ("auto", "mujoco", "matplotlib")
HEADING = 0.3  # length of the drawn base-heading arrows [m]
LIFT = np.array([0.0, 0.0, 0.1])  # heading arrows are drawn this far above the base (outside the body)


# -- loading ----------------------------------------------------------------------------------------

def load_run(run_dir: str | Path):
    """``(spec, xs, us, dt, record)`` from a run directory of `runners.solve`, or from a cached
    record ``results/records/<key>.json`` (its trajectory is ``<key>.npz`` beside it)."""
    from runners.targets import instantiate

    run_dir = Path(run_dir)
    if run_dir.suffix == ".json":
        rec_path, npz_path = run_dir, run_dir.with_suffix(".npz")
    else:
        rec_path, npz_path = run_dir / "record.json", run_dir / "trajectory.npz"
    if not rec_path.is_file() or not npz_path.is_file():
        raise FileNotFoundError(f"{run_dir} must contain record.json and trajectory.npz (a runners.solve run directory)")
    record = json.loads(rec_path.read_text())
    cfg = record["config"]
    spec = instantiate(cfg["options"]["problem"], "options.problem", seed=cfg["seed"])  # a record is data: allowlisted
    with np.load(npz_path) as z:
        xs, us = np.array(z["xs"]), np.array(z["us"])
    return spec, xs, us, float(cfg["dt"]), record


def default_output(problem: str, run_dir: Path | None = None) -> Path:
    if problem in FIGURES:
        return ROOT / "paper" / "figures" / FIGURES[problem]
    return (run_dir or Path(".")) / "motion.png"


# -- what to draw -----------------------------------------------------------------------------------

def frame_nodes(spec, N: int, dt: float, n_frames: int = 6) -> list[int]:
    """``n_frames`` node indices from 0 to N, snapped so that every hard target time is shown."""
    nodes = list(np.round(np.linspace(0, N, n_frames)).astype(int))
    key = sorted({k for t in spec.terms if t.hard and t.times != "running" for k in spec.stages_of(t, dt) if k <= N})
    for k in key:
        if k in nodes:
            continue
        free = [i for i in range(1, len(nodes) - 1) if nodes[i] not in key]
        if not free:
            break
        i = min(free, key=lambda i: abs(nodes[i] - k))
        nodes[i] = k
    return sorted(set(nodes))


def markers(spec, dt: float) -> list[dict]:
    """Task targets: ``{"pos", "nodes", "kind", "name"}`` (FramePosition targets; base targets)."""
    out = []
    for t in spec.terms:
        if not t.hard or t.times == "running":
            continue
        if isinstance(t, FramePosition):
            out.append({"pos": np.asarray(t.target, float), "nodes": spec.stages_of(t, dt), "kind": "waypoint", "name": t.name})
        elif isinstance(t, ConfigurationTarget) and spec.robot.has_free_flyer and np.size(t.target) == spec.robot.nq:
            tq = np.asarray(t.target, float)
            R = pin.Quaternion(tq[6], tq[3], tq[4], tq[5]).normalized().toRotationMatrix()
            out.append({"pos": tq[:3], "R": R, "nodes": spec.stages_of(t, dt), "kind": "base", "name": t.name})
    return out


def path_points(spec, qs: np.ndarray) -> np.ndarray:
    """The drawn path: end-effector (tracked frame) for fixed-base robots, base position otherwise."""
    from runners.physics.replay import tracked_frames

    robot = spec.robot
    if robot.has_free_flyer:
        return qs[:, :3].copy()
    fid = robot.frame_id(tracked_frames(spec)[0])
    out = []
    for q in qs:
        pin.framesForwardKinematics(robot.model, robot.data, q)
        out.append(robot.data.oMf[fid].translation.copy())
    return np.array(out)


def skeleton(robot, q: np.ndarray, extra_frames=()) -> list[tuple[np.ndarray, np.ndarray]]:
    """Segments between joint origins (and to ``extra_frames``) from Pinocchio's placements."""
    model, data = robot.model, robot.data
    pin.framesForwardKinematics(model, data, q)
    segs = []
    for i in range(1, model.njoints):
        p = model.parents[i]
        a = data.oMi[p].translation if p > 0 else np.zeros(3)
        if p == 0 and robot.has_free_flyer:
            continue
        segs.append((a.copy(), data.oMi[i].translation.copy()))
    for f in extra_frames:
        fr = model.frames[robot.frame_id(f)]
        segs.append((data.oMi[fr.parentJoint].translation.copy(), data.oMf[robot.frame_id(f)].translation.copy()))
    return segs


# -- renderers --------------------------------------------------------------------------------------

def _camera_target(spec, qs: np.ndarray, extra_frames) -> tuple[np.ndarray, float]:
    pts = []
    for q in qs:
        for a, b in skeleton(spec.robot, q, extra_frames):
            pts += [a, b]
    pts = np.array(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    if not spec.robot.has_free_flyer:
        lo = np.minimum(lo, 0.0)
    return 0.5 * (lo + hi), float(max(np.max(hi - lo), 0.3))


def render_mujoco(spec, qs_frames: list[np.ndarray], path: np.ndarray, marks: list[dict], nodes: list[int],
                  width: int = 480, height: int = 480) -> list[np.ndarray]:
    """One RGB image per configuration (offscreen MuJoCo). Raises when no GL context is available."""
    import mujoco

    mj = mujoco_model.model_for_spec(spec)
    m, d = mj.model, mujoco.MjData(mj.model)
    extra = [f for f in spec.contact_frames] + ([] if spec.robot.has_free_flyer else _tracked(spec))
    center, extent = _camera_target(spec, qs_frames, extra)
    az, el, dist = CAMERAS.get(spec.robot.name, (135.0, -20.0, 1.6))
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:], cam.azimuth, cam.elevation, cam.distance = center, az, el, dist * extent + 0.3
    images = []
    with mujoco.Renderer(m, height=height, width=width) as r:
        for q, k in zip(qs_frames, nodes):
            mj.set_state(d, q)
            mujoco.mj_forward(m, d)
            r.update_scene(d, camera=cam)
            scn = r.scene
            for a, b in zip(path[:-1], path[1:]):
                _add_connector(scn, a, b, 0.004, (1.0, 0.55, 0.0, 0.9))
            for mk in marks:
                active = k in mk["nodes"]
                if mk["kind"] == "waypoint":  # the reached target: a larger translucent green ball around the tool
                    rgba, size = ((0.1, 0.85, 0.2, 0.55), 0.045) if active else ((0.85, 0.1, 0.1, 0.9), 0.022)
                else:
                    rgba, size = ((0.1, 0.4, 0.95, 1.0), 0.015) if active else ((0.1, 0.4, 0.95, 0.5), 0.01)
                _add_sphere(scn, mk["pos"], size, rgba)
                if mk["kind"] == "base" and active:  # the target heading
                    a = mk["pos"] + LIFT
                    _add_connector(scn, a, a + HEADING * mk["R"][:, 0], 0.008, (0.1, 0.4, 0.95, 1.0), arrow=True)
            if spec.robot.has_free_flyer:  # the base heading (body x axis)
                R = mj.base_rotation(q)
                a = q[:3] + LIFT
                _add_connector(scn, a, a + HEADING * R[:, 0], 0.008, (1.0, 0.55, 0.0, 1.0), arrow=True)
            images.append(np.array(r.render()))
    return images


def _tracked(spec) -> list[str]:
    from runners.physics.replay import tracked_frames

    return tracked_frames(spec)


def _add_sphere(scn, pos, radius, rgba) -> None:
    import mujoco

    if scn.ngeom >= scn.maxgeom:
        return
    mujoco.mjv_initGeom(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius, 0, 0], float),
                        np.asarray(pos, float), np.eye(3).ravel(), np.asarray(rgba, np.float32))
    scn.ngeom += 1


def _add_connector(scn, a, b, width, rgba, arrow: bool = False) -> None:
    import mujoco

    if scn.ngeom >= scn.maxgeom or np.linalg.norm(np.asarray(b) - np.asarray(a)) < 1e-9:
        return
    g = scn.geoms[scn.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                        np.asarray(rgba, np.float32))
    kind = mujoco.mjtGeom.mjGEOM_ARROW if arrow else mujoco.mjtGeom.mjGEOM_CAPSULE
    mujoco.mjv_connector(g, kind, width, np.asarray(a, float), np.asarray(b, float))
    scn.ngeom += 1


def render_matplotlib(spec, qs_frames, path, marks, nodes, axes) -> None:
    """Stick figures (Pinocchio placements) on the given 3D axes."""
    extra = [f for f in spec.contact_frames] + ([] if spec.robot.has_free_flyer else _tracked(spec))
    center, extent = _camera_target(spec, qs_frames, extra)
    az, el, _ = CAMERAS.get(spec.robot.name, (135.0, -20.0, 1.6))
    for ax, q, k in zip(axes, qs_frames, nodes):
        for a, b in skeleton(spec.robot, q, extra):
            ax.plot(*np.c_[a, b], color="0.25", lw=3, solid_capstyle="round")
            ax.scatter(*b, color="0.1", s=10)
        ax.plot(*path.T, color="orange", lw=1.2)
        for mk in marks:
            active = k in mk["nodes"]
            color = ("tab:green" if active else "tab:red") if mk["kind"] == "waypoint" else "tab:blue"
            ax.scatter(*mk["pos"], color=color, s=60 if active else 30, depthshade=False)
            if mk["kind"] == "base" and active:
                ax.plot(*np.c_[mk["pos"], mk["pos"] + HEADING * mk["R"][:, 0]], color="tab:blue", lw=2)
        if spec.robot.has_free_flyer:
            R = pin.Quaternion(q[6], q[3], q[4], q[5]).normalized().toRotationMatrix()
            ax.plot(*np.c_[q[:3], q[:3] + HEADING * R[:, 0]], color="orange", lw=2)
        h = 0.6 * extent
        ax.set_xlim(center[0] - h, center[0] + h), ax.set_ylim(center[1] - h, center[1] + h)
        ax.set_zlim(center[2] - h, center[2] + h)
        ax.view_init(elev=-el, azim=az - 90.0)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xticks([]), ax.set_yticks([]), ax.set_zticks([])


def filmstrip(spec, xs: np.ndarray, dt: float, out: str | Path, n_frames: int = 6, renderer: str = "auto",
              title: str | None = None) -> str:
    """Write the filmstrip PNG; return the renderer used (``mujoco`` or ``matplotlib``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}")
    robot = spec.robot
    xs = np.asarray(xs, float)
    qs = xs[:, :robot.nq]
    N = len(xs) - 1
    nodes = frame_nodes(spec, N, dt, n_frames)
    qs_frames = [qs[k] for k in nodes]
    path, marks = path_points(spec, qs), markers(spec, dt)
    images, used, why = None, "matplotlib", ""
    if renderer in ("auto", "mujoco"):
        try:
            images = render_mujoco(spec, qs_frames, path, marks, nodes)
            used = "mujoco"
        except Exception as exc:  # noqa: BLE001 — no GL here: fall back to the stick figure
            if renderer == "mujoco":
                raise
            why = f" (MuJoCo offscreen rendering unavailable: {type(exc).__name__}: {exc})"
    n = len(nodes)
    fig = plt.figure(figsize=(2.6 * n, 3.2), dpi=150)
    if images is not None:
        axes = [fig.add_subplot(1, n, i + 1) for i in range(n)]
        for ax, img in zip(axes, images):
            h, w = img.shape[:2]
            ax.imshow(img[int(0.08 * h):int(0.92 * h), int(0.08 * w):int(0.92 * w)])
            ax.set_axis_off()
    else:
        axes = [fig.add_subplot(1, n, i + 1, projection="3d") for i in range(n)]
        render_matplotlib(spec, qs_frames, path, marks, nodes, axes)
    for ax, k in zip(axes, nodes):
        hit = [mk["name"] for mk in marks if k in mk["nodes"]]
        ax.set_title(f"t = {k * dt:.2f} s" + (f"\n{', '.join(hit)}" if hit else "\n"), fontsize=9)
    fig.suptitle(title or spec.name, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    import os

    print(f"{out}: {n} frames, renderer: {used}" + (f" (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')})" if used == "mujoco" else why))
    return used


#: the runs behind the paper's motion figures: (problem, solver, integrator, dt, seed)
PAPER_RUNS = (("ur5_waypoints", "iddp", "variational", 0.05, 0), ("solo8_bowing", "iddp", "variational_constrained", 0.02, 0),
              ("solo12_spin", "iddp", "variational_constrained", 0.02, 0))


def paper_figures(records_dir: Path) -> int:
    """Figures 3–5 from the newest converged cached record of each of `PAPER_RUNS`."""
    from runners.reporting.collect import load_records
    from runners.reporting.figures import TraceFigure, select_run

    df = load_records(records_dir)
    converged = df[df["status"] == "converged"] if len(df) else df
    missing = 0
    for problem, solver, integrator, dt, seed in PAPER_RUNS:
        row = select_run(converged, TraceFigure(FIGURES[problem], "", problem, solver, integrator, dt, seed))
        if row is None:
            print(f"[motion figures] no converged record of {problem}/{solver}/{integrator} dt={dt} seed={seed}: "
                  f"{FIGURES[problem]} not regenerated", file=sys.stderr)
            missing += 1
            continue
        spec, xs, _, run_dt, record = load_run(Path(records_dir) / f"{row['key']}.json")
        used = filmstrip(spec, xs, run_dt, default_output(problem), title=f"{record['run_name']} ({record['status']})")
        print(f"[motion figures] {FIGURES[problem]}: {record['run_name']} ({used})")
    return 0 if not missing else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runners.physics.motion_figures", description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", nargs="?", help="a runners.solve run directory (record.json + trajectory.npz) "
                                               "or a cached record results/records/<key>.json")
    ap.add_argument("--paper", action="store_true", help="figures 3-5 of paper/figures from the records cache")
    ap.add_argument("--records", default=str(ROOT / "results" / "records"))
    ap.add_argument("--out", help="output PNG (default: paper/figures/<figure for the task>.png)")
    ap.add_argument("--frames", type=int, default=6, help="number of snapshots (default 6)")
    ap.add_argument("--renderer", choices=RENDERERS, default="auto")
    args = ap.parse_args(argv)
    if args.paper:
        return paper_figures(Path(args.records))
    if not args.run_dir:
        ap.error("give a run directory (or --paper)")
    try:
        spec, xs, _, dt, record = load_run(args.run_dir)
    except (FileNotFoundError, KeyError, json.JSONDecodeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else default_output(record["config"]["problem"], Path(args.run_dir))
    title = f"{record.get('run_name', spec.name)} ({record.get('status', '?')})"
    filmstrip(spec, xs, dt, out, n_frames=args.frames, renderer=args.renderer, title=title)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
