"""What the base module does with the phone's poses, tick by tick: hold, reference, drive.

- No pose for `timeout` (stale: Wi-Fi drop, tracking lost, page closed): the target is the
  base's current pose, so the base stops where it is.
- Deadman released: the same.
- A tracking jump (the tracked operator moving faster than a person walks or turns, measured
  between two consecutive poses on the phone's own XR clock: ARKit relocalising, a glitch):
  the same, for that pose, and the next pose takes a new reference. The base never follows a
  jump; `jumps` counts them.
- An odometry jump (the measured base pose moving faster than `max_speed` or `max_turn_rate`
  between two of its states, on the robot's own stamps: a simulated world reset that puts
  the robot home, a real robot's odometry reset or relocalisation): the reference goes, and
  the next one is taken at the new pose, so the base is never driven back to where the old
  odometry had it (it was: into the next episode's objects). `odometry.count` counts them
  (modpack/robots/odometry_jump.py).
- The first fresh, held pose after any of these takes a new reference (session pose <->
  current base pose), so the base never jumps when driving resumes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from modpack.modules.base.frames import PhoneGeometry, Pose, Reference, heading, operator_pose, wrap
from modpack.modules.base.protocol import PoseSample
from modpack.robots.odometry_jump import OdometryJumps, too_fast

WAITING = "waiting for phone"
STALE = "stale: holding"
RELEASED = "released: holding"
DRIVING = "driving"
JUMP = "tracking jump: holding"
NO_BASE = "waiting for robot state"


@dataclass
class TrackerOutput:
    target: Optional[np.ndarray]  # x m, y m, yaw rad in `odom`; None: publish nothing
    state: str  # one of the constants above
    operator: Optional[Pose]  # the operator's pose in `session`, when a fresh pose arrived
    age: Optional[float]  # s since the latest pose arrived


class OperatorTracker:
    def __init__(self, geometry: PhoneGeometry, timeout: float, max_speed: float = 2.0, max_turn_rate: float = 3.0):
        self.geometry = geometry
        self.timeout = float(timeout)
        self.max_speed = float(max_speed)  # m/s, faster than this between two poses is a jump
        self.max_turn_rate = float(max_turn_rate)  # rad/s, as max_speed for the heading
        self.reference: Optional[Reference] = None
        self.state = WAITING
        self.references = 0  # how many times a reference was taken
        self.jumps = 0  # tracking jumps held
        self.ever_fresh = False
        self._previous: Optional[tuple[PoseSample, Pose]] = None  # the last fresh pose looked at
        # base poses that moved faster than the base can (the operator's limits: a base is slower)
        self.odometry = OdometryJumps(max_speed, max_turn_rate)

    def _is_jump(self, sample: PoseSample, operator: Pose) -> bool:
        """Did the operator move faster than a person can since the previous pose? Timed on the
        phone's XR clock (network jitter does not bunch it up); a new connection or a pose
        already seen is no evidence."""
        previous, self._previous = self._previous, (sample, operator)
        if previous is None:
            return False
        before, pose_before = previous
        if before.connection != sample.connection or before.seq == sample.seq:
            return False
        dt = (sample.xr_time - before.xr_time) / 1e3
        if not dt > 0:
            dt = sample.arrival - before.arrival
        dt = max(dt, 1e-3)
        return too_fast(float(np.linalg.norm((operator.p - pose_before.p)[:2])),
                        abs(wrap(heading(operator.R) - heading(pose_before.R))), dt,
                        self.max_speed, self.max_turn_rate)

    def update(self, now: float, sample: Optional[PoseSample], base_pose: Optional[np.ndarray],
               base_stamp: Optional[float] = None) -> TrackerOutput:
        """`base_stamp`: the base state's capture stamp (s, the robot's monotonic clock)."""
        age = None if sample is None else now - sample.arrival
        if base_pose is None:
            self.reference = None
            self.state = NO_BASE
            return TrackerOutput(None, self.state, None, age)
        base_pose = np.asarray(base_pose, float)
        if self.odometry.jumped(base_pose, base_stamp):
            self.reference = None  # the next reference is taken at the pose the base now has
        if sample is None or age > self.timeout:
            self.reference = None
            self.state = STALE if self.ever_fresh else WAITING
            return TrackerOutput(base_pose.copy(), self.state, None, age)
        self.ever_fresh = True
        operator = operator_pose(sample.position, sample.orientation, self.geometry)
        if self._is_jump(sample, operator):
            self.jumps += 1
            self.reference = None
            self.state = JUMP
            return TrackerOutput(base_pose.copy(), self.state, operator, age)
        if not sample.drive:
            self.reference = None
            self.state = RELEASED
            return TrackerOutput(base_pose.copy(), self.state, operator, age)
        if self.reference is None:
            self.reference = Reference.take(operator, base_pose)
            self.references += 1
        target = self.reference.target(operator)
        if not np.all(np.isfinite(target)):
            self.reference = None
            self.state = STALE
            return TrackerOutput(base_pose.copy(), self.state, operator, age)
        self.state = DRIVING
        return TrackerOutput(target, self.state, operator, age)
