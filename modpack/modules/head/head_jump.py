"""A headset tracking jump: the head pose moving faster than a person's head can between two
consecutive poses. A Vision Pro recentred (the Digital Crown held), relocalised, or a
simulated operator whose head is put back at an episode's reset: the reference taken at
engage pairs the old head pose with the neck, and the neck would be driven by the jump (a
make test-loaded run: the expert's head went from looking at the basket to home as the world
reset, and the neck was commanded 0.5 m behind the robot into its joint limits). The head
module takes a new reference at the pose after the jump instead.

Timed by arrival (the protocol carries no capture time): a burst of poses delayed together
arrives with ~0 s between them, so a step under the shared LEAST_STEP (5 cm, 0.1 rad:
modpack/robots/odometry_jump.py; a frame's motion of a fast head
turn at 90 Hz, 6 rad/s: 0.07 rad) is never a jump, whatever its dt. Across a gap in the
stream the step is judged as if at most `longest_dt` had passed (the head module's timeout):
a recentre of pi rad after a 0.25 s stall is 12.6 rad/s over the stall, under the limit, and
the head module keeps its reference through such a gap. What this costs: a head turning
faster than max_turn_rate x longest_dt (1.5 rad) through a gap, or frames the app dropped
arriving bunched with the next, can read as a jump; a jump re-references where the neck is,
which is what every gap did before gaps kept the reference.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from modpack.modules.head.mapping import angle_between
from modpack.robots.odometry_jump import is_jump


class HeadJumps:
    def __init__(self, max_speed: float, max_turn_rate: float, longest_dt: float = 0.1):
        self.max_speed = float(max_speed)  # m/s, the head moving faster than this is a jump
        self.max_turn_rate = float(max_turn_rate)  # rad/s, as max_speed for turning
        self.longest_dt = float(longest_dt)  # s, the most time a step is judged over (a gap counts as this)
        self.count = 0  # jumps seen
        self._before: Optional[tuple[float, np.ndarray]] = None  # (arrival s, 4x4) of the last pose

    def forget(self) -> None:
        """A new stream (a reconnect): its first pose is no evidence."""
        self._before = None

    def jumped(self, matrix: np.ndarray, arrival: float) -> bool:
        before, self._before = self._before, (float(arrival), np.asarray(matrix, float).copy())
        if before is None:
            return False
        moved = float(np.linalg.norm(matrix[:3, 3] - before[1][:3, 3]))
        turned = angle_between(before[1][:3, :3], matrix[:3, :3])
        dt = min(max(float(arrival) - before[0], 1e-3), self.longest_dt)
        if is_jump(moved, turned, dt, self.max_speed, self.max_turn_rate):
            self.count += 1
            return True
        return False
