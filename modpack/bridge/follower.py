"""The follower API: what the bridge needs from a robot backend (simulated or real SDK).

A backend is a class registered under `modpack.followers` (entry point) and chosen by
`robot.bridge.backend`. The bridge owns safety; a backend only moves what it is given.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from modpack.robots.model import RobotModel


@dataclass
class GroupState:
    position: np.ndarray  # rad
    velocity: np.ndarray  # rad/s
    effort: np.ndarray  # N m
    gripper: np.ndarray  # m, 0 or 1 value


@dataclass
class FollowerState:
    groups: dict[str, GroupState]
    base_pose: np.ndarray | None  # x m, y m, yaw rad (odometry frame)
    base_velocity: np.ndarray | None  # vx m/s, vy m/s, wz rad/s (base frame)
    wrenches: dict[str, np.ndarray] = field(default_factory=dict)  # group -> (fx, fy, fz, tx, ty, tz)


@dataclass
class CameraImage:
    camera: str
    capture_stamp: float  # s, monotonic time of exposure
    image: np.ndarray  # HxWx3 uint8
    depth: np.ndarray | None = None  # HxW uint16 mm, for a camera with `depth: true`


class Follower(ABC):
    """A robot the bridge drives. Called from the bridge's loop only.

    A simulated backend may publish streams of its own (`publishes`, filled by `messages`),
    take requests from the bus (`accepts`, handed to `handle` on the loop thread) and ask
    the supervisor for companion processes (`companions`, such as a camera renderer).
    """

    #: A simulation on this machine (not a robot): a stall of the bridge's loop is then the
    #: host's (the physics shares the CPUs with everything else), shown but no fault.
    simulated: bool = False
    #: key -> message type of the streams `messages()` returns
    publishes: dict = {}
    #: key -> message type of the requests `handle()` takes
    accepts: dict = {}

    def __init__(self, robot_cfg, model: RobotModel, task_cfg=None):
        self.robot_cfg = robot_cfg
        self.model = model
        self.task_cfg = task_cfg  # the composed `task` (a simulated world builds its scene); None without one

    @classmethod
    def companions(cls, cfg) -> list[tuple[str, str]]:
        """(process name, "module:Class") of processes that must run beside the bridge."""
        return []

    def messages(self, now: float) -> list[tuple[str, object]]:
        """(key, message) pairs to publish this tick."""
        return []

    def handle(self, key: str, msg) -> bool:
        """Act on a request from the bus; True when the robot's state jumped (a reset), so the
        bridge starts again from the measured state."""
        return False

    @abstractmethod
    def start(self) -> None:
        """Connect and get ready; the robot must not move."""

    @abstractmethod
    def read(self, now: float) -> FollowerState:
        """The robot's measured state."""

    def tick_time(self, elapsed: float) -> float:
        """The time (s) this tick's setpoints stand for, called after `read`: for a robot the
        wall time since the last tick (`elapsed`); a simulation that advances its own clock
        says how far it will step before the next tick, so its robot never moves faster, in
        its own time, than the bridge's limits."""
        return elapsed

    @abstractmethod
    def write(self, joint_setpoints: dict[str, np.ndarray], gripper_setpoints: dict[str, float],
              base_setpoint: np.ndarray | None, dt: float) -> None:
        """Move to this tick's setpoints (already checked and step-limited by the bridge)."""

    def camera_images(self, now: float) -> list[CameraImage]:
        """Images captured since the last call (none by default)."""
        return []

    @abstractmethod
    def stop(self) -> None:
        """Hold still and release the robot. Called on every exit path."""
