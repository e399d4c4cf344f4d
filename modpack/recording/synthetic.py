"""A load generator for the recorder: publishes camera, depth, joint and wrench streams at
fixed rates, with real messages on the real bus, so `modpack bench record` and the crash tests
measure the recorder alone (no follower, no modules).

options: {"cameras": n RGB 240x320 at 30 Hz, "depth": n depth cameras, "joints": n 7-DoF
streams at 500 Hz, "wrenches": n at 100 Hz, "width", "height", "camera_hz", "joint_hz", "wrench_hz"}
"""

from __future__ import annotations

import numpy as np

from modpack.bus import keys
from modpack.bus.messages import CameraFrame, DepthFrame, JointState, Wrench
from modpack.recording.plan import StreamSpec, stream_spec
from modpack.runtime.process import LoopProcess
from modpack.sim.camera import SyntheticCamera

DEFAULTS = {"cameras": 4, "depth": 1, "joints": 2, "wrenches": 2, "width": 320, "height": 240,
            "camera_hz": 30.0, "joint_hz": 500.0, "wrench_hz": 100.0}


def settings(options: dict) -> dict:
    return {**DEFAULTS, **(options or {})}


def streams(options: dict) -> list[StreamSpec]:
    """What the generator publishes, for the recorder's plan."""
    o = settings(options)
    out = [stream_spec(keys.camera_stream(f"cam{i}"), CameraFrame, image=True) for i in range(o["cameras"])]
    out += [stream_spec(keys.depth_stream(f"cam{i}"), DepthFrame, image=True) for i in range(o["depth"])]
    out += [stream_spec(keys.state_stream(f"arm{i}"), JointState) for i in range(o["joints"])]
    out += [stream_spec(keys.wrench_stream(f"arm{i}"), Wrench) for i in range(o["wrenches"])]
    return out


class SyntheticStreams(LoopProcess):
    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.o = settings(options)
        self.rate_hz = float(self.o["joint_hz"])  # one tick per joint sample; slower streams every k-th tick
        self.tick = 0

    def setup(self) -> None:
        o, bus = self.o, self.bus
        w, h = int(o["width"]), int(o["height"])
        self.cameras = [(bus.publisher(keys.camera_stream(f"cam{i}"), CameraFrame), SyntheticCamera(w, h, seed=i, depth=True))
                        for i in range(o["cameras"])]
        self.depths = [bus.publisher(keys.depth_stream(f"cam{i}"), DepthFrame) for i in range(o["depth"])]
        self.joints = [bus.publisher(keys.state_stream(f"arm{i}"), JointState) for i in range(o["joints"])]
        self.wrenches = [bus.publisher(keys.wrench_stream(f"arm{i}"), Wrench) for i in range(o["wrenches"])]
        self.camera_every = max(1, round(self.rate_hz / float(o["camera_hz"])))
        self.wrench_every = max(1, round(self.rate_hz / float(o["wrench_hz"])))

    def step(self, now: float) -> None:
        k = self.tick
        self.tick += 1
        phase = k / self.rate_hz
        q = np.sin(phase + np.arange(7))
        for pub in self.joints:
            pub.put(JointState(position=q, velocity=np.cos(phase + np.arange(7)), effort=0.1 * q, gripper=np.array([0.04])))
        if k % self.wrench_every == 0:
            for pub in self.wrenches:
                pub.put(Wrench(force=np.array([np.sin(phase), 0.0, -9.81]), torque=np.zeros(3)))
        yaw = 0.3 * np.sin(phase)
        spread = max(1, self.camera_every // max(1, len(self.cameras)))  # cameras take turns, not one tick
        for i, (pub, cam) in enumerate(self.cameras):
            if (k + i * spread) % self.camera_every == 0:
                pub.put(CameraFrame(capture_stamp=now, image=cam.render(yaw, 0.0)))
                if i < len(self.depths):
                    self.depths[i].put(DepthFrame(capture_stamp=now, depth=cam.render_depth(yaw, 0.0)))
