"""One frame of every camera of a task scene (for the README and for checking a scene)."""

from __future__ import annotations

import numpy as np

from modpack.robots.model import RobotModel
from modpack.sim.physics.follower import build_task
from modpack.sim.physics.offscreen import OffscreenRenderer
from modpack.sim.physics.scene import SimScene


def snapshot(cfg, seed: int = 0, look_down: float = 0.0) -> dict[str, np.ndarray]:
    """camera name -> RGB image, the robot at home (its head pitched down `look_down` rad)."""
    import mujoco

    task = build_task(cfg.get("task"))
    scene = SimScene(cfg.robot, RobotModel(cfg.robot), task)
    if task is not None:
        task.reset(scene, seed)
    else:
        scene.home()
    head = cfg.robot.head_group
    if look_down and head in scene.groups:
        g = scene.groups[head]
        mujoco.mj_forward(scene.m, scene.d)
        camera = next(c for c, v in cfg.robot.cameras.items() if v.mount == head)
        forward = -scene.d.cam_xmat[scene.cameras[camera]].reshape(3, 3)[:, 2]
        pitch = _last_pitch_joint(scene, head, forward)
        axis = scene.d.xaxis[_joint_id(scene, g.qpos[pitch])]
        sign = -1.0 if np.cross(axis, forward)[2] > 0 else 1.0  # the sense that turns the view down
        scene.d.qpos[g.qpos[pitch]] += sign * look_down
        scene.d.ctrl[g.actuators[pitch]] = scene.d.qpos[g.qpos[pitch]]  # and the servo holds it there
    for _ in range(200):  # let objects settle on their supports
        mujoco.mj_step(scene.m, scene.d)
    frames = {}
    for name, cam in cfg.robot.cameras.items():
        r = OffscreenRenderer(scene.m, int(cam.height), int(cam.width))
        frames[name], _ = r.render(scene.d, scene.cameras[name])
        r.close()
    return frames


def _joint_id(scene: SimScene, qpos_adr: int) -> int:
    return int(np.flatnonzero(scene.m.jnt_qposadr == qpos_adr)[0])


def _last_pitch_joint(scene: SimScene, group: str, forward: np.ndarray) -> int:
    """Index (in the group) of its last joint whose axis is horizontal and across the camera's
    view direction `forward` (turning it tilts the view up or down)."""
    g = scene.groups[group]
    for i in reversed(range(len(g.qpos))):
        axis = scene.d.xaxis[_joint_id(scene, g.qpos[i])]
        if abs(axis[2]) < 0.5 and abs(axis @ forward) < 0.5:
            return i
    return len(g.qpos) - 1
