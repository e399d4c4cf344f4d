"""An odometry jump: the measured base pose moving faster than any base drives between two of
its states (on the robot's own stamps). A simulated world's reset puts the robot home; a real
robot's odometry resets or relocalises. Whatever was referenced to the old odometry (the base
module's phone mapping, the head module's world-fixed camera target) must be referenced
again at the new pose, or the robot is driven back to where the old odometry had it.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from modpack.angles import wrap

# m, rad: the least step between two base states that can be a jump (a robot whose SDK reports
# at 100 Hz republished at 500 Hz moves a 10 ms step within one 2 ms tick)
LEAST_STEP = (0.05, 0.1)


def too_fast(moved: float, turned: float, dt: float, max_speed: float, max_turn_rate: float) -> bool:
    """A walk of `moved` m and a turn of `turned` rad in `dt` s, faster than max_speed (m/s) or
    max_turn_rate (rad/s). The phone's tracker uses it as it is: its poses are timed on the
    phone's own XR clock, so a burst of delayed poses keeps its spacing."""
    return moved / dt > max_speed or turned / dt > max_turn_rate


def is_jump(moved: float, turned: float, dt: float, max_speed: float, max_turn_rate: float) -> bool:
    """too_fast, for a step of more than LEAST_STEP: a stream timed on arrival (or republished
    faster than it is measured) bunches small steps up. Shared by the base's odometry and the
    headset's tracking (modpack/modules/head/head_jump.py)."""
    if moved < LEAST_STEP[0] and turned < LEAST_STEP[1]:
        return False
    return too_fast(moved, turned, dt, max_speed, max_turn_rate)


class OdometryJumps:
    def __init__(self, max_speed: float, max_turn_rate: float):
        self.max_speed = float(max_speed)  # m/s, faster than this between two states is a jump
        self.max_turn_rate = float(max_turn_rate)  # rad/s, as max_speed for the heading
        self.count = 0  # jumps seen
        self._before: Optional[tuple[float, np.ndarray]] = None  # (stamp s, pose) of the last state

    def jumped(self, pose, stamp: Optional[float]) -> bool:
        """Did the base jump since its previous state? A state seen again, or none with a
        stamp, is no evidence."""
        if stamp is None:
            return False
        pose = np.asarray(pose, float)
        before, self._before = self._before, (float(stamp), pose.copy())
        if before is None or not float(stamp) > before[0]:
            return False
        moved = float(np.hypot(*(pose[:2] - before[1][:2])))
        turned = abs(wrap(float(pose[2] - before[1][2])))
        if is_jump(moved, turned, float(stamp) - before[0], self.max_speed, self.max_turn_rate):
            self.count += 1
            return True
        return False
