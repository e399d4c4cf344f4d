"""Episodes of a robot's every stream written through the recorder's own writers (no bus, no
processes), for `modpack bench data` / `bench train` and the policy's tests.

The motion is a seeded sweep of every joint, the gripper, the base and the head; the robot's
state follows the command 50 ms late, and the cameras look where the sweep points, so the
images carry the phase of the motion and a policy can learn the commands from them. The
streams, their columns and rates are the ones `modpack record` writes for the same config.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from modpack.config.schema import RecordConfig
from modpack.bus import keys
from scipy.spatial.transform import Rotation

from modpack.bus.messages import BaseCommand, BaseState, CameraFrame, DepthFrame, JointCommand, JointState
from modpack.modules.head.messages import HeadTarget
from modpack.datasets.interpolate import rot6d_from_matrices
from modpack.recording import layout
from modpack.recording.stream_writer import StreamWriter
from modpack.sim.camera import SyntheticCamera

SETTINGS = OmegaConf.structured(RecordConfig(image_codec="jpeg", image_quality=90))  # the `record` defaults
LAG = 0.05  # s, the state follows the command this late
DELIVERY = 0.002  # s, capture to the writer


def _sweep(t: np.ndarray | float, k: int, phase: float, period: float) -> np.ndarray:
    return np.sin(2 * np.pi * np.asarray(t) / period + phase + 0.7 * k)


def write_episode(dataset: Path, cfg, seconds: float, seed: int, outcome: str = "success",
                  width: int = 64, height: int = 48, state_hz: float = 100.0, camera_hz: float = 30.0,
                  period: float = 4.0, camera_gap: tuple[float, float] | None = None) -> Path:
    """One committed episode of every stream `cfg`'s robot records, `seconds` long.
    `camera_gap`: (from, to) s into the episode in which no camera captures (a stalled renderer)."""
    rng = np.random.default_rng(seed)
    phase = float(rng.uniform(0, 2 * np.pi))
    ep = layout.create_episode(dataset, layout.next_episode_name(dataset), {
        "outcome": outcome, "task": str(cfg.task.name), "task_description": str(cfg.task.description),
        "robot": str(cfg.robot.name), "config": OmegaConf.to_yaml(cfg, resolve=True)})
    writers: dict[str, StreamWriter] = {}

    def put(stream: str, msg, seq: int, t: float) -> None:
        if stream not in writers:
            writers[stream] = StreamWriter(ep, stream, SETTINGS, fsync=False)
        msg.seq, msg.stamp = seq, t
        writers[stream].add(msg, t + DELIVERY)

    t0 = 1000.0 + 100 * seed
    head_pose = any(str(s.source) == "head_pose" for s in cfg.robot.action)
    for i in range(int(seconds * state_hz) + 1):
        t = t0 + i / state_hz
        for k, (group, g) in enumerate(cfg.robot.groups.items()):
            home, n = np.asarray(g.home, float), len(g.joints)
            amp = 0.3 * np.ones(n)
            cmd = home + amp * _sweep(t, k + np.arange(n), phase, period)
            state = home + amp * _sweep(t - LAG, k + np.arange(n), phase, period)
            effort = 2.0 * _sweep(t, k + np.arange(n) + 3, phase, period)
            grip = np.zeros(0)
            grip_state = np.zeros(0)
            if g.get("gripper") is not None:
                mid = 0.5 * (g.gripper.lower + g.gripper.upper)
                half = 0.4 * (g.gripper.upper - g.gripper.lower)
                grip = np.array([mid + half * float(_sweep(t, k + 11, phase, period))])
                grip_state = np.array([mid + half * float(_sweep(t - LAG, k + 11, phase, period))])
            put(keys.command_stream(group), JointCommand(position=cmd, gripper=grip), i + 1, t)
            put(keys.state_stream(group), JointState(position=state, velocity=np.zeros(n), effort=effort,
                                                     gripper=grip_state), i + 1, t)
        heading = 0.6 * float(_sweep(t, 5, phase, period))
        base_cmd = (0.3 * float(_sweep(t, 1, phase, period)), 0.2 * float(_sweep(t, 2, phase, period)), heading)
        base_state = (0.3 * float(_sweep(t - LAG, 1, phase, period)), 0.2 * float(_sweep(t - LAG, 2, phase, period)),
                      0.6 * float(_sweep(t - LAG, 5, phase, period)))
        put(keys.BASE_COMMAND, BaseCommand(x=base_cmd[0], y=base_cmd[1], yaw=base_cmd[2]), i + 1, t)
        put(keys.BASE_STATE, BaseState(pose=np.array(base_state), velocity=np.zeros(3)), i + 1, t)
        if head_pose:
            yaw = 0.5 * float(_sweep(t, 7, phase, period))
            R = Rotation.from_euler("zy", [yaw, 0.3]).as_matrix()
            action = np.concatenate([[0.3, 0.0, 1.2 + 0.05 * yaw], rot6d_from_matrices(R)[0]])
            put("head/target", HeadTarget(action=action, representation="xyz_rot6d", segment="head",
                                          position=np.zeros(6), target=action.copy(), position_error=0.0,
                                          rotation_error=0.0, clamped=False, holding=False, pose_age=0.01), i + 1, t)
    for c, (name, cam) in enumerate(cfg.robot.cameras.items()):
        camera = SyntheticCamera(width, height, seed=c, depth=bool(cam.depth))
        for i in range(int(seconds * camera_hz) + 1):
            t = t0 + i / camera_hz + 0.003 * c
            if camera_gap is not None and camera_gap[0] < t - t0 < camera_gap[1]:
                continue
            look = 0.25 * float(_sweep(t, c, phase, period))
            put(keys.camera_stream(name), CameraFrame(capture_stamp=t, image=camera.render(look, 0.5 * look)), i + 1, t)
            if cam.depth:
                put(keys.depth_stream(name), DepthFrame(capture_stamp=t, depth=camera.render_depth(look, 0.5 * look)), i + 1, t)
    for w in writers.values():
        w.finish()
    layout.write_commit(ep, {"episode": ep.name})
    return ep


def write_dataset(path: Path, cfg, episodes: int, seconds: float, **kwargs) -> Path:
    """A dataset folder of `episodes` synthetic episodes (seeds 0, 1, ...)."""
    layout.open_dataset(path, str(cfg.task.name))
    for seed in range(episodes):
        write_episode(path, cfg, seconds, seed, **kwargs)
    return path
