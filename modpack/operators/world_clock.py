"""The clock a simulated operator lives by: the world's, not the host's.

A person walking a robot reacts to the world they see move. Where the follower is a MuJoCo
simulation on a loaded host, that world runs slower than the wall clock (real-time factor
0.23 to 0.6 measured beside three CPU-bound processes), and an operator stepping on the wall
clock then reacts 1/factor times faster than the world moves. Their walk's feedback on the
base's velocity (`expert_plan.LOOK_AHEAD` times the walk gain, 0.4, which must stay below 1)
then had a gain of 0.4/0.42 = 0.95 and above in the simulation's own time: the base swung
±0.2 rad/s in yaw at about 1 Hz and never came to rest, and the cloth expert's back-off took
31 s (and gave up after 40 s) for what takes 3 s on a quiet host.

`WorldClock` advances at the simulation's measured rate (from `sim/state`'s simulated time
against its stamps) and at the wall clock's where there is no simulation (a real robot).
"""

from __future__ import annotations

from typing import Optional

RATE_WINDOW = 0.5  # s of wall time the real-time factor is measured over
RATE_RANGE = (0.0, 2.0)  # the factor's bounds (above 1: the simulation catching up after a freeze)


class WorldClock:
    def __init__(self) -> None:
        self.rate = 1.0  # world seconds per wall second: 1 until a simulation's clock is seen
        self.time = 0.0  # s, the world's time as the operator counts it (monotonic)
        self._mark: Optional[tuple[float, float]] = None  # (simulated time, wall stamp) the rate is measured from
        self._wall: Optional[float] = None

    def observe(self, sim_time: float, stamp: float) -> None:
        """A simulation's clock reading: its simulated time (s) at the wall stamp (s, monotonic)."""
        mark = self._mark
        if mark is None or sim_time < mark[0] or stamp < mark[1]:  # the first, or a reset world's clock
            self._mark = (sim_time, stamp)
            return
        wall = stamp - mark[1]
        if wall >= RATE_WINDOW:
            self.rate = min(max((sim_time - mark[0]) / wall, RATE_RANGE[0]), RATE_RANGE[1])
            self._mark = (sim_time, stamp)

    def advance(self, now: float) -> float:
        """The world's time at wall time `now` (s, monotonic)."""
        if self._wall is not None and now > self._wall:
            self.time += (now - self._wall) * self.rate
        self._wall = now
        return self.time
