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
        pitch = _last_pitch_joint(scene, head, next(c for c, v in cfg.robot.cameras.items() if v.mount == head))
        axis = scene.d.xaxis[int(np.flatnonzero(scene.m.jnt_qposadr == g.qpos[pitch])[0])]
        forward = -scene.d.cam_xmat[scene.cameras[next(c for c, v in cfg.robot.cameras.items() if v.mount == head)]].reshape(3, 3)[:, 2]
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


def _last_pitch_joint(scene: SimScene, group: str, camera: str) -> int:
    """Index (in the group) of its last joint whose axis is horizontal and across the camera's
    view (turning it tilts the view up or down)."""
    m, g = scene.m, scene.groups[group]
    forward = -scene.d.cam_xmat[scene.cameras[camera]].reshape(3, 3)[:, 2]
    for i in reversed(range(len(g.qpos))):
        jid = int(np.flatnonzero(m.jnt_qposadr == g.qpos[i])[0])
        axis = scene.d.xaxis[jid]
        if abs(axis[2]) < 0.5 and abs(axis @ forward) < 0.5:
            return i
    return len(g.qpos) - 1
