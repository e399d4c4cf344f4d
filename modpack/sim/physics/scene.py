"""One simulated world: the robot, its cameras, the floor and (optionally) a task's objects,
compiled into a MuJoCo model, with the index maps the follower and the renderer share.

The follower (physics) and the renderer (another process) each build the same scene from
the same config: building is deterministic, and a task's `reset(seed)` sets everything
that varies between episodes (object poses, colours), so the renderer needs only the
seed and the physics state to draw what the follower simulates.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from modpack.robots.model import RobotModel
from modpack.sim.physics.robot_spec import WORLD_CONAFFINITY, WORLD_CONTYPE, RobotLayout, RobotSpecBuilder

TIMESTEP = 0.002  # s, physics step (one or more per bridge tick)
STEREO_BASELINE = 0.06  # m between two head cameras on one mount (rby1m's head_left/head_right)
WRIST_CAMERA_BACK = 0.07  # m behind the gripper's fingertips, along the tool axis
WRIST_CAMERA_UP = 0.055  # m above the tool axis
HEAD_CAMERA_AHEAD = 0.045  # m ahead of the head's frame: clear of the link geometry
DEPTH_MAX_MM = 10000  # a depth pixel farther than this reads 0 (no return), as on an iPhone's LiDAR


@dataclass
class GroupIndex:
    qpos: np.ndarray  # qpos addresses of the group's joints, group order
    dof: np.ndarray  # dof addresses
    actuators: np.ndarray  # actuator ids of the position servos (ctrl: q_ref)
    velocity_actuators: np.ndarray  # and of their velocity terms (ctrl: v_ref)
    fingers_qpos: np.ndarray  # qpos addresses of the two finger slides (empty without a gripper)
    finger_actuators: np.ndarray
    root_body: int
    ft_site: int | None
    force_adr: int | None  # sensordata address of the F/T force (3) and torque (3)
    torque_adr: int | None
    gripper_body: int | None


def _camera_quat(forward: np.ndarray, up: np.ndarray) -> list[float]:
    """MuJoCo camera orientation (it looks along its -z with +y up) from a look and an up direction."""
    f = forward / np.linalg.norm(forward)
    u = up - f * (up @ f)
    u /= np.linalg.norm(u)
    right = np.cross(f, u)
    x, y, z, w = Rotation.from_matrix(np.column_stack([right, u, -f])).as_quat()
    return [w, x, y, z]


class SimScene:
    def __init__(self, robot_cfg, model: RobotModel, task=None):
        self.robot_cfg = robot_cfg
        self.robot_model = model
        self.task = task
        spec = mujoco.MjSpec()
        spec.modelname = f"modpack_{robot_cfg.name}" + (f"_{task.name}" if task is not None else "")
        spec.option.timestep = TIMESTEP
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = 10.0  # stiffer friction: grasped objects do not creep out of the fingers
        spec.visual.quality.shadowsize = 0  # no shadows, no multisampling: fast CPU rendering
        spec.visual.quality.offsamples = 0
        spec.visual.quality.numslices = 12  # coarser capsules and spheres: half the drawing time, same look at 320x240
        spec.visual.quality.numstacks = 6
        spec.visual.map.znear = 0.01
        spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
        spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
        spec.visual.rgba.haze = [0.75, 0.8, 0.85, 1]
        spec.visual.global_.offwidth = max([c.width for c in robot_cfg.cameras.values()] + [640])
        spec.visual.global_.offheight = max([c.height for c in robot_cfg.cameras.values()] + [480])
        spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[8, 8, 4],  # (grid spacing 4 m: few quads to draw)
                                rgba=[0.55, 0.52, 0.48, 1], contype=WORLD_CONTYPE, conaffinity=WORLD_CONAFFINITY)
        spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                         rgb1=[0.78, 0.84, 0.9], rgb2=[0.45, 0.5, 0.55], width=64, height=64)
        spec.worldbody.add_geom(name="back_wall", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 4, 1.5], pos=[3.5, 0, 1.5],
                                rgba=[0.82, 0.8, 0.74, 1], contype=0, conaffinity=0)
        spec.worldbody.add_light(name="sun", pos=[0, 0, 4], dir=[0, 0, -1], castshadow=False, diffuse=[0.7, 0.7, 0.7])
        spec.worldbody.add_light(name="fill", pos=[2, 2, 3], dir=[-0.5, -0.5, -1], castshadow=False,
                                 diffuse=[0.3, 0.3, 0.3])
        self.layout: RobotLayout = RobotSpecBuilder(robot_cfg, model).build(spec)
        self._add_cameras(spec)
        if task is not None:
            task.build(spec, self)
        self.spec = spec
        self.m = spec.compile()
        self.d = mujoco.MjData(self.m)
        self._index()
        if task is not None:
            task.bind(self)

    # -- building
    def _add_cameras(self, spec) -> None:
        by_mount: dict[str, list[str]] = {}
        for name, cam in self.robot_cfg.cameras.items():
            by_mount.setdefault(cam.mount, []).append(name)
        for mount, names in by_mount.items():
            body = spec.body(self.layout.mount_bodies[mount])
            layout = self.layout.groups.get(mount)
            if mount == "base":
                pos, forward, up = np.array([0.3, 0.0, 0.5]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
            elif layout is not None and layout.gripper_body is not None:
                axis = self.layout.tool_axes[mount]
                gripper = spec.body(layout.gripper_body)
                closing = np.asarray(spec.joint(layout.fingers[0]).axis, float)
                up = np.cross(axis, closing)
                if up[2] < 0:  # (in the gripper's frame: see the note on the wrist cameras)
                    up = -up
                body = gripper
                pos = -axis * WRIST_CAMERA_BACK + up * WRIST_CAMERA_UP
                forward = axis - 0.45 * up  # tilted down towards the fingertips
            else:
                site = spec.site(layout.ee_site)
                R = Rotation.from_quat(np.roll(np.asarray(site.quat, float), -1)).as_matrix()
                forward, up = R[:, 0], R[:, 2]
                pos = np.asarray(site.pos, float) + forward * HEAD_CAMERA_AHEAD
            lateral = np.cross(up, forward)
            lateral /= np.linalg.norm(lateral)
            offsets = [0.0] if len(names) == 1 else np.linspace(STEREO_BASELINE / 2, -STEREO_BASELINE / 2, len(names))
            for name, offset in zip(sorted(names), offsets):
                cfg = self.robot_cfg.cameras[name]
                body.add_camera(name=f"camera/{name}", pos=list(pos + lateral * offset), quat=_camera_quat(forward, up),
                                fovy=70.0 if layout is not None and layout.gripper_body is not None else 60.0,
                                resolution=[cfg.width, cfg.height])

    def _index(self) -> None:
        m = self.m
        self.groups: dict[str, GroupIndex] = {}
        for name, g in self.layout.groups.items():
            ft = m.site(f"{name}/ft").id if g.force_sensor else None
            self.groups[name] = GroupIndex(
                qpos=np.array([m.joint(j).qposadr[0] for j in g.joints]),
                dof=np.array([m.joint(j).dofadr[0] for j in g.joints]),
                actuators=np.array([m.actuator(a).id for a in g.actuators]),
                velocity_actuators=np.array([m.actuator(f"{a}/v").id for a in g.actuators]),
                fingers_qpos=np.array([m.joint(j).qposadr[0] for j in g.fingers], int),
                finger_actuators=np.array([m.actuator(a).id for a in g.finger_actuators], int),
                root_body=m.body(g.root_body).id,
                ft_site=ft,
                force_adr=m.sensor(g.force_sensor).adr[0] if g.force_sensor else None,
                torque_adr=m.sensor(g.torque_sensor).adr[0] if g.torque_sensor else None,
                gripper_body=m.body(g.gripper_body).id if g.gripper_body else None,
            )
        self.base_qpos = np.array([m.joint(j).qposadr[0] for j in self.layout.base_joints])
        self.base_dof = np.array([m.joint(j).dofadr[0] for j in self.layout.base_joints])
        self.base_actuators = np.array([m.actuator(a).id for a in self.layout.base_actuators])
        self.base_velocity_actuators = np.array([m.actuator(f"{a}/v").id for a in self.layout.base_actuators])
        self.base_body = m.body(self.layout.base_body).id
        self.cameras = {name: m.camera(f"camera/{name}").id for name in self.robot_cfg.cameras}

    # -- state
    def home(self) -> None:
        """Robot at its configured home pose, every servo holding it, the base at its home."""
        d = self.d
        mujoco.mj_resetData(self.m, d)
        for name, g in self.groups.items():
            group = self.robot_model.groups[name]
            d.qpos[g.qpos] = group.home
            d.ctrl[g.actuators] = group.home
            if g.fingers_qpos.size:
                d.qpos[g.fingers_qpos] = group.gripper_home / 2
                d.ctrl[g.finger_actuators] = group.gripper_home / 2
        if self.robot_cfg.base is not None:
            home = np.asarray(self.robot_cfg.base.home, float)
            d.qpos[self.base_qpos] = home
            d.ctrl[self.base_actuators] = home
        mujoco.mj_forward(self.m, d)

    def gripper_opening(self, name: str) -> float:
        g = self.groups[name]
        return float(self.d.qpos[g.fingers_qpos].sum())

    def body_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        return self.d.xpos[body].copy(), self.d.xmat[body].reshape(3, 3).copy()
