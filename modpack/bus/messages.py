"""The messages that travel on the bus. Units: rad, m, s, N, N m unless a field says otherwise."""

from __future__ import annotations

import numpy as np

from modpack.bus.codec import Message, message
from modpack.bus.reports import BRIDGE_REPORT, StreamCounters, TaskReport


@message
class JointCommand(Message):
    """Target positions for one joint group (rad, group order) and its gripper (m, 0 or 1 value)."""

    position: np.ndarray
    gripper: np.ndarray


@message
class JointState(Message):
    """Measured state of one joint group: position (rad), velocity (rad/s), effort (N m), gripper (m)."""

    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    gripper: np.ndarray


@message
class BaseCommand(Message):
    """Absolute base target in the odometry frame: x (m), y (m), yaw (rad)."""

    x: float
    y: float
    yaw: float


@message
class BaseState(Message):
    """Base pose (x m, y m, yaw rad) in the odometry frame and its velocity in the base frame (m/s, m/s, rad/s)."""

    pose: np.ndarray
    velocity: np.ndarray


@message
class PoseTarget(Message):
    """A pose the expert operator wants a device at: position (m) and orientation (unit
    quaternion w, x, y, z), in the frame its stream names (operator/head: the robot's base)."""

    position: np.ndarray
    quaternion: np.ndarray


@message
class Wrench(Message):
    """End-effector wrench measured by the follower, in the group's root frame: force (N), torque (N m)."""

    force: np.ndarray
    torque: np.ndarray


@message
class CameraFrame(Message):
    """One camera image, HxWx3 uint8 RGB; capture_stamp is the monotonic time of exposure (s)."""

    LARGE = True
    capture_stamp: float
    image: np.ndarray


@message
class DepthFrame(Message):
    """One depth image, HxW uint16 in millimetres (0: no reading), from an RGB-D camera; it
    shares capture_stamp with the RGB frame taken at the same exposure."""

    LARGE = True
    capture_stamp: float
    depth: np.ndarray


@message
class ProcessStats(Message):
    """Health of one process, published twice a second; `streams` is JSON (per-stream counters)."""

    JSON = {"streams": StreamCounters}

    process: str
    rate_hz: float
    target_hz: float
    period_err_p50_ms: float
    period_err_p99_ms: float
    gap_max_ms: float  # the longest interval between two ticks since the previous report
    stall_max_ms: float  # its longest part not spent waiting for a CPU, less one period (stopped, blocked)
    stall_budget_s: float  # how long the process may stall (LoopProcess.stall_budget)
    control: bool  # a control loop of real devices: its stall past the budget is a fault (LoopProcess.stall_is_fault)
    overruns: int
    ticks: int
    streams: str
    status: str


@message
class BridgeStatus(Message):
    """What the bridge's safety layer did: JSON of per-stream hold flags and rejection counters."""

    JSON = {"report": BRIDGE_REPORT}

    report: str


@message
class SimState(Message):
    """The physics state of a simulated world, for processes that draw or score it (the camera
    renderer, the expert operator): the episode's seed (the task's `reset(seed)` rebuilds
    everything else), MuJoCo's qpos, the mocap bodies' poses (n x 7: x, y, z, qw, qx, qy, qz)
    and the task's report as JSON (scenario, success, object poses; sent ten times a second,
    "" in the messages between). `sim_time` is the
    simulated time (s); `stamp` the monotonic time the state was read."""

    JSON = {"task": TaskReport}

    seed: int
    sim_time: float
    qpos: np.ndarray
    mocap: np.ndarray
    task: str
    split: str = "demo"  # the scenario table the seed is drawn from: demo (recording) or rollout (deploy's evaluation)


@message
class SimReset(Message):
    """Ask a simulated follower to start a new episode: the task is reset with this seed and
    the robot put back at home (only simulated followers accept it)."""

    seed: int
    split: str = "demo"  # which scenario table the seed picks from: demo or rollout (SimTask.reset)
