"""A MuJoCo twin of a suite robot, generated from its Pinocchio model (identical dynamics).

Why not load the URDF into MuJoCo directly: example-robot-data ships UR5 visual meshes
as COLLADA (``.dae``, which MuJoCo cannot read), and MuJoCo's URDF importer re-derives
inertias, merges fixed links its own way and adds its own defaults. Instead the MJCF is
written here from the *Pinocchio* model the solvers use:

* one MuJoCo body per Pinocchio joint, nested as ``model.parents``, placed by
  ``model.jointPlacements`` (relative to the parent joint frame); Pinocchio's bodies already
  carry the inertia of every fixed link merged into them;
* the same joint axes (``hinge``/``slide`` on the x, y, z or unaligned axis; the free-flyer
  becomes a ``<freejoint>``), no limits, damping, armature, friction loss or springs;
* ``<inertial>`` = ``model.inertias[i]`` exactly: mass, centre of mass (``lever``) and the full
  rotational inertia about it (``fullinertia``, printed with round-trip ``repr`` precision);
  ``inertiafromgeom="false"`` so no geom adds mass; gravity = ``model.gravity``;
* visual geoms from the example-robot-data geometry models (``.stl``/``.obj`` meshes, resolved
  to absolute paths by Pinocchio; a ``.dae`` visual is replaced by the collision mesh of the
  same link, and a link without a usable mesh by capsules between its joint origins). They
  never collide (``contype=conaffinity=0``) and have no mass;
* for legged robots (``contact_frames``): a small sphere at each foot frame and a ground plane
  ``radius`` below the world plane z = 0, so a sphere touches the ground exactly when its foot
  frame is at z = 0 (the plan's contact condition). Only foot–ground contacts exist
  (elliptic cone, high friction, stiff ``solref``).

State conventions (`MjRobot.set_state` / `MjRobot.get_state` convert): Pinocchio's free-flyer
``q = [p, quat (x, y, z, w), joints]``, ``v = [R^T ṗ, ω_body, q̇_joints]`` (linear *and* angular
velocity in the base frame); MuJoCo's free joint ``qpos = [p, quat (w, x, y, z), joints]``,
``qvel = [ṗ (world frame), ω_body, q̇_joints]``. So ``v_mj = S v_pin`` with
``S = blkdiag(R, I₃, I)`` (orthogonal), hence ``M_mj = S M_pin Sᵀ``, ``τ_mj = S τ_pin`` and, since
``d/dt(R v_lin) = R (ω × v_lin + v̇_lin)``, ``c_mj = S (nle_pin − M_pin [ω × v_lin; 0; 0])``
(`MjRobot.pinocchio_dynamics_in_mujoco_coordinates`; checked in tests/runners/test_replay.py).
"""
from __future__ import annotations

import ctypes.util
import logging
import os
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from problems import fixed_order


def select_offscreen_gl() -> str:
    """Pick MuJoCo's offscreen OpenGL backend before ``mujoco`` is first imported (it reads
    ``MUJOCO_GL`` at import): EGL when ``libEGL`` is installed, else OSMesa, else leave it to
    MuJoCo (GLFW, which needs a display). An explicit ``MUJOCO_GL`` is kept. Returns the choice."""
    if "MUJOCO_GL" not in os.environ and "mujoco" not in sys.modules:
        if ctypes.util.find_library("EGL"):
            os.environ["MUJOCO_GL"] = "egl"
        elif ctypes.util.find_library("OSMesa"):
            os.environ["MUJOCO_GL"] = "osmesa"
    return os.environ.get("MUJOCO_GL", "")


select_offscreen_gl()
logging.getLogger("OpenGL.acceleratesupport").setLevel(logging.WARNING)  # PyOpenGL's import-time INFO line

#: Pinocchio joint short names → (MuJoCo joint type, axis)
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
_MESH_EXT = (".stl", ".obj", ".msh")
#: colours of the generated geoms (RGBA)
LINK_RGBA = (0.62, 0.66, 0.72, 1.0)
FOOT_RGBA = (0.15, 0.15, 0.15, 1.0)


def _r(x) -> str:
    """Round-trip float formatting (no precision lost through the XML)."""
    return " ".join(repr(float(v)) for v in np.ravel(x))


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    c = pin.Quaternion(np.asarray(R, float)).coeffs()  # x, y, z, w
    return np.array([c[3], c[0], c[1], c[2]])


def _joint_xml(jmodel, name: str) -> str:
    short = jmodel.shortname()
    if short == "JointModelFreeFlyer":
        return f'<freejoint name="{name}"/>'
    if short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return f'<joint name="{name}" type="hinge" axis="{_r(_AXES[short[-1]])}"/>'
    if short in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return f'<joint name="{name}" type="slide" axis="{_r(_AXES[short[-1]])}"/>'
    if short in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        kind = "hinge" if "Revolute" in short else "slide"
        return f'<joint name="{name}" type="{kind}" axis="{_r(jmodel.extract().axis)}"/>'
    raise ValueError(f"joint {name!r}: Pinocchio joint type {short} has no MuJoCo equivalent here "
                     "(supported: free-flyer, revolute and prismatic joints)")


@lru_cache(maxsize=None)
def _geometry_models(name: str):
    """(visual, collision) geometry models of an example-robot-data robot (meshes only)."""
    import example_robot_data as erd

    r = erd.load(name)
    return r.visual_model, r.collision_model


@dataclass
class MjRobot:
    """A compiled MuJoCo model twin of ``robot`` with the state conversions."""

    robot: object  # problems.robot.Robot
    model: object  # mujoco.MjModel
    xml: str
    free_flyer: bool
    #: per 1-dof joint: Pinocchio (idx_q, idx_v) and MuJoCo (qposadr, dofadr)
    pin_q: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    pin_v: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    mj_q: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    mj_v: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    contact_frames: list[str] = field(default_factory=list)
    foot_geoms: list[int] = field(default_factory=list)  # MuJoCo geom ids, as contact_frames
    foot_radius: float = 0.0

    # -- conversions ----------------------------------------------------------------------
    def base_rotation(self, q: np.ndarray) -> np.ndarray:
        quat = np.asarray(q[3:7], float)
        return pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).normalized().toRotationMatrix()

    def velocity_map(self, q: np.ndarray) -> np.ndarray:
        """``S`` with ``v_mj = S v_pin`` (identity for fixed-base robots), in Pinocchio's v order."""
        nv = self.robot.nv
        S = np.zeros((nv, nv))
        if self.free_flyer:
            S[:3, :3] = self.base_rotation(q)
            S[3:6, 3:6] = np.eye(3)
        S[self.mj_v, self.pin_v] = 1.0
        return S

    def qpos(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, float)
        out = np.zeros(self.model.nq)
        if self.free_flyer:
            out[:3] = q[:3]
            quat = q[3:7] / fixed_order.norm(q[3:7])  # fixed order: BLAS's ddot rounds by the CPU's kernels
            out[3:7] = quat[[3, 0, 1, 2]]
        out[self.mj_q] = q[self.pin_q]
        return out

    def qvel(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return fixed_order.matvec(self.velocity_map(q), v)

    def set_state(self, data, q: np.ndarray, v: np.ndarray | None = None) -> None:
        data.qpos[:] = self.qpos(q)
        data.qvel[:] = 0.0 if v is None else self.qvel(q, v)

    def get_state(self, data) -> tuple[np.ndarray, np.ndarray]:
        """``(q, v)`` in Pinocchio conventions."""
        qpos, qvel = np.array(data.qpos), np.array(data.qvel)
        q, v = np.zeros(self.robot.nq), np.zeros(self.robot.nv)
        if self.free_flyer:
            q[:3] = qpos[:3]
            w, x, y, z = qpos[3:7] / fixed_order.norm(qpos[3:7])
            q[3:7] = (x, y, z, w)
        q[self.pin_q] = qpos[self.mj_q]
        S = self.velocity_map(q)
        v[:] = fixed_order.matvec(S.T, qvel)  # S orthogonal; the joint part is a permutation
        return q, v

    def pinocchio_dynamics_in_mujoco_coordinates(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio's ``(M, nle)`` at ``(q, v)`` mapped to MuJoCo's ``(qM, qfrc_bias)``."""
        model, data = self.robot.model, self.robot.data
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        nle = pin.nonLinearEffects(model, data, q, v)
        S = self.velocity_map(q)
        corr = np.zeros(self.robot.nv)
        if self.free_flyer:
            corr[:3] = np.cross(v[3:6], v[:3])
        return S @ M @ S.T, S @ (nle - M @ corr)


def build_model(robot, *, contact_frames=(), foot_radius: float = 0.005, ground: bool = True,
                timestep: float = 0.001, integrator: str = "RK4", friction: float = 2.0,
                solref: tuple[float, float] = (0.004, 1.0), meshes: bool = True,
                ctrl_range: tuple[np.ndarray, np.ndarray] | None = None) -> MjRobot:
    """Generate and compile the MJCF twin of ``robot`` (a `problems.robot.Robot`).

    ``contact_frames``: frames that get a foot sphere of ``foot_radius`` colliding with a ground
    plane at ``z = −foot_radius``; without feet the ground plane (``ground``) is drawn for
    rendering only, at z = 0, and collides with nothing.

    ``ctrl_range = (lower, upper)``, one entry per control of a fully actuated robot: a
    ``<motor>`` per actuated joint (gear 1) with that ``ctrlrange``, so the simulator saturates
    the torque as the robot's drives would; without it torques are applied unclipped as
    generalized forces.
    """
    import mujoco

    model = robot.model
    free_flyer = model.njoints > 1 and model.joints[1].shortname() == "JointModelFreeFlyer"
    if free_flyer and not model.jointPlacements[1].isIdentity():
        raise ValueError(f"{robot.name}: the free-flyer's joint placement must be the identity")
    contact_frames = list(contact_frames)
    children: dict[int, list[int]] = {i: [] for i in range(model.njoints)}
    for i in range(1, model.njoints):
        children[model.parents[i]].append(i)

    assets: list[str] = []
    geoms: dict[int, list[str]] = {i: [] for i in range(model.njoints)}
    if meshes:
        _mesh_geoms(robot, assets, geoms)
    for i in range(model.njoints):
        if not geoms[i]:
            geoms[i] = _capsule_geoms(model, i, children[i])
    for k, frame in enumerate(contact_frames):
        f = model.frames[robot.frame_id(frame)]
        geoms[f.parentJoint].append(
            f'<geom name="foot_{frame}" type="sphere" size="{_r(foot_radius)}" pos="{_r(f.placement.translation)}" '
            f'contype="1" conaffinity="0" condim="3" friction="{_r([friction, 0.005, 0.0001])}" '
            f'solref="{_r(solref)}" rgba="{_r(FOOT_RGBA)}"/>')

    def body(i: int, indent: str) -> str:
        M, I = model.jointPlacements[i], model.inertias[i]
        if I.mass <= 1e-12:
            raise ValueError(f"{robot.name}: joint {model.names[i]!r} carries no mass; MuJoCo needs a positive one")
        Ic = I.inertia
        full = [Ic[0, 0], Ic[1, 1], Ic[2, 2], Ic[0, 1], Ic[0, 2], Ic[1, 2]]
        lines = [f'{indent}<body name="{model.names[i]}" pos="{_r(M.translation)}" quat="{_r(_quat_wxyz(M.rotation))}">',
                 f'{indent}  {_joint_xml(model.joints[i], model.names[i])}',
                 f'{indent}  <inertial pos="{_r(I.lever)}" mass="{_r(I.mass)}" fullinertia="{_r(full)}"/>']
        lines += [f"{indent}  {g}" for g in geoms[i]]
        lines += [body(c, indent + "  ") for c in children[i]]
        lines.append(f"{indent}</body>")
        return "\n".join(lines)

    g = model.gravity.linear
    z_ground = -foot_radius if contact_frames else 0.0
    plane_collides = 'conaffinity="1"' if contact_frames else 'conaffinity="0"'
    world = ['<light name="sun" pos="0 0 3" dir="0 0 -1" directional="true" diffuse="0.5 0.5 0.5"/>']
    if ground:
        world.append(f'<geom name="ground" type="plane" size="0 0 0.05" pos="0 0 {_r(z_ground)}" material="grid" '
                     f'contype="0" {plane_collides} condim="3" friction="{_r([friction, 0.005, 0.0001])}" '
                     f'solref="{_r(solref)}"/>')
    world += geoms[0]
    world += [body(c, "    ") for c in children[0]]
    actuators = []
    if ctrl_range is not None:
        lo, up = (np.asarray(b, float) for b in ctrl_range)
        if robot.nu != robot.nv or lo.shape != (robot.nu,) or up.shape != (robot.nu,):
            raise ValueError(f"ctrl_range needs a fully actuated robot and {robot.nu} entries per side")
        names = [model.names[_joint_of_v(model, int(i))] for i in robot.actuated]
        actuators = ['  <actuator>'] + [
            f'    <motor name="drive_{n}" joint="{n}" gear="1" ctrllimited="true" ctrlrange="{_r([a, b])}"/>'
            for n, a, b in zip(names, lo, up)] + ['  </actuator>']
    xml = "\n".join([
        f'<mujoco model="{robot.name}">',
        '  <compiler angle="radian" inertiafromgeom="false" balanceinertia="false" boundmass="0" boundinertia="0"/>',
        f'  <option timestep="{_r(timestep)}" gravity="{_r(g)}" integrator="{integrator}" cone="elliptic" impratio="10">',
        '    <flag energy="enable"/>',  # energies for the replay metrics, in the model, not patched on a shared one
        '  </option>',
        '  <default><joint damping="0" armature="0" frictionloss="0" stiffness="0"/>'
        '<geom contype="0" conaffinity="0"/></default>',
        '  <visual><global offwidth="1280" offheight="960"/><quality shadowsize="2048"/>'
        '<headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/></visual>',
        '  <asset>',
        '    <texture name="sky" type="skybox" builtin="gradient" width="256" height="256" rgb1="1 1 1" rgb2="0.82 0.87 0.93"/>',
        '    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.92 0.92 0.92" rgb2="0.80 0.80 0.82"/>',
        '    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.0"/>',
        '    <material name="link" rgba="' + _r(LINK_RGBA) + '" specular="0.3" shininess="0.4"/>',
        *[f"    {a}" for a in assets],
        '  </asset>',
        '  <worldbody>',
        *[f"    {w}" if not w.startswith("    ") else w for w in world],
        '  </worldbody>',
        *actuators,
        '</mujoco>',
    ])
    mj = _compile(xml)
    out = MjRobot(robot=robot, model=mj, xml=xml, free_flyer=free_flyer, contact_frames=contact_frames,
                  foot_radius=float(foot_radius) if contact_frames else 0.0)
    pin_q, pin_v, mj_q, mj_v = [], [], [], []
    for i in range(2 if free_flyer else 1, model.njoints):
        jid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, model.names[i])
        pin_q.append(model.idx_qs[i]), pin_v.append(model.idx_vs[i])
        mj_q.append(mj.jnt_qposadr[jid]), mj_v.append(mj.jnt_dofadr[jid])
    out.pin_q, out.pin_v, out.mj_q, out.mj_v = (np.array(a, int) for a in (pin_q, pin_v, mj_q, mj_v))
    if free_flyer:
        jid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, model.names[1])
        assert mj.jnt_qposadr[jid] == 0 and mj.jnt_dofadr[jid] == 0, "the free joint must come first"
    out.foot_geoms = [mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, f"foot_{f}") for f in contact_frames]
    return out


def _joint_of_v(model, iv: int) -> int:
    """The Pinocchio joint whose velocity block holds index ``iv``."""
    for j in range(1, model.njoints):
        if model.idx_vs[j] <= iv < model.idx_vs[j] + model.nvs[j]:
            return j
    raise ValueError(f"no joint holds velocity index {iv}")


@lru_cache(maxsize=8)
def _compile(xml: str):
    import mujoco

    return mujoco.MjModel.from_xml_string(xml)


_MODELS: dict[tuple, MjRobot] = {}


def model_for_spec(spec, **kwargs) -> MjRobot:
    """`build_model` for a problem: feet from ``spec.contact_frames``; the task's control box, if it has
    one (``problem.limits: [effort, …]``), as the motors' ``ctrlrange``.

    Kept per process for a robot of the same content and the same options (building the MJCF twin
    costs ~0.2 s, once per run of a sweep otherwise); the returned model is shared: callers make
    their own ``MjData`` and do not modify it."""
    from problems.robot import model_fingerprint

    if "ctrl_range" not in kwargs:
        kwargs["ctrl_range"] = control_box(spec)
    kwargs["contact_frames"] = tuple(kwargs.pop("contact_frames", spec.contact_frames))
    box = kwargs["ctrl_range"]
    key = (model_fingerprint(spec.robot.model), tuple(spec.robot.actuated),
           None if box is None else tuple(np.concatenate([np.ravel(b) for b in box]).tolist()),
           tuple(sorted((k, repr(v)) for k, v in kwargs.items() if k != "ctrl_range")))
    if key not in _MODELS:
        if len(_MODELS) >= 8:
            _MODELS.pop(next(iter(_MODELS)))
        _MODELS[key] = build_model(spec.robot, **kwargs)
    return _MODELS[key]


def control_box(spec) -> tuple[np.ndarray, np.ndarray] | None:
    """``(lower, upper)`` of the task's box on the control itself, or None."""
    from problems.terms import ControlEffort

    for term in spec.terms:
        if type(term) is ControlEffort and term.inequality and not np.size(term.target):
            return term.bounds(spec.robot.nu)
    return None


@dataclass
class VisualMesh:
    """One visual mesh of a robot link: file, placement in its parent joint frame, scale, colour."""

    joint: int
    name: str
    path: str
    placement: pin.SE3
    scale: np.ndarray
    rgba: np.ndarray


def visual_meshes(robot) -> list[VisualMesh]:
    """The example-robot-data visual meshes MuJoCo (and Rerun) can read: ``.stl``/``.obj``; a
    COLLADA visual is replaced by the collision mesh of the same geometry object. Empty when
    the robot's geometry files cannot be loaded."""
    try:
        visual, collision = _geometry_models(robot.name)
    except Exception:  # noqa: BLE001 — a robot without geometry files still simulates (capsules)
        return []
    by_name = {g.name: g for g in collision.geometryObjects}
    out = []
    for g in visual.geometryObjects:
        src = g
        if Path(g.meshPath).suffix.lower() not in _MESH_EXT:
            alt = by_name.get(g.name)
            if alt is None or Path(alt.meshPath).suffix.lower() not in _MESH_EXT:
                continue
            src = alt
        path = Path(src.meshPath).resolve()
        if not path.is_file() or int(src.parentJoint) >= robot.model.njoints:
            continue
        rgba = np.asarray(getattr(g, "meshColor", LINK_RGBA), float)
        if rgba.size != 4 or not np.isfinite(rgba).all() or rgba[3] <= 0 or np.allclose(rgba[:3], 0.0):
            rgba = np.asarray(LINK_RGBA)
        out.append(VisualMesh(int(src.parentJoint), g.name, str(path), pin.SE3(src.placement),
                              np.asarray(src.meshScale, float).copy(), rgba))
    return out


def _mesh_geoms(robot, assets: list[str], geoms: dict[int, list[str]]) -> None:
    """Visual mesh geoms (no mass, no collision)."""
    seen: dict[str, str] = {}
    for vm in visual_meshes(robot):
        key = f"{vm.path}|{_r(vm.scale)}"
        if key not in seen:
            seen[key] = f"mesh{len(seen)}"
            assets.append(f'<mesh name="{seen[key]}" file="{vm.path}" scale="{_r(vm.scale)}" inertia="shell"/>')
        P = vm.placement
        geoms[vm.joint].append(f'<geom type="mesh" mesh="{seen[key]}" pos="{_r(P.translation)}" '
                               f'quat="{_r(_quat_wxyz(P.rotation))}" rgba="{_r(vm.rgba)}" group="1"/>')


def _capsule_geoms(model, i: int, kids: list[int]) -> list[str]:
    """Fallback visuals: a capsule from joint ``i``'s origin to each child joint, a sphere otherwise."""
    if i == 0:
        return []
    out = []
    for c in kids:
        p = model.jointPlacements[c].translation
        if np.linalg.norm(p) > 1e-6:
            out.append(f'<geom type="capsule" fromto="0 0 0 {_r(p)}" size="0.02" material="link" group="1"/>')
    if not out:
        c = model.inertias[i].lever
        out.append(f'<geom type="capsule" fromto="0 0 0 {_r(2 * c)}" size="0.02" material="link" group="1"/>'
                   if np.linalg.norm(c) > 1e-6 else '<geom type="sphere" size="0.03" material="link" group="1"/>')
    return out
