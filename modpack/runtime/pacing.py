"""Fixed-rate loop pacing on the monotonic clock, with sleep (never a busy spin, which
would starve zenoh's callback threads of the GIL), and period-error statistics."""

from __future__ import annotations

import time
from collections import deque

import numpy as np


class RatePacer:
    def __init__(self, rate_hz: float, window: int = 2000):
        if not rate_hz > 0:
            raise ValueError(f"rate must be positive, got {rate_hz}")
        self.period = 1.0 / rate_hz
        self.rate_hz = rate_hz
        self.ticks = 0
        self.overruns = 0
        self._next = time.monotonic() + self.period
        self._last_wake: float | None = None
        self._errors: deque[float] = deque(maxlen=window)
        self._wakes: deque[float] = deque(maxlen=window)
        self._late: deque[float] = deque(maxlen=window)  # s each wake came after its scheduled time

    def wait(self) -> float:
        """Sleep until the next tick; returns the wake-up time. A late tick is an overrun and
        the schedule restarts from now instead of bursting to catch up."""
        now = time.monotonic()
        delay = self._next - now
        if delay > 0:
            time.sleep(delay)
            now = time.monotonic()
        self._late.append(max(0.0, now - self._next))
        if now - self._next > self.period:
            self.overruns += 1
            self._next = now + self.period
        else:
            self._next += self.period
        if self._last_wake is not None:
            self._errors.append(abs((now - self._last_wake) - self.period))
        self._last_wake = now
        self._wakes.append(now)
        self.ticks += 1
        return now

    def measured_rate(self) -> float:
        if len(self._wakes) < 2:
            return 0.0
        return (len(self._wakes) - 1) / (self._wakes[-1] - self._wakes[0])

    def lateness_ms(self) -> np.ndarray:
        """How late each wake-up in the window came after its scheduled time (ms, one per tick,
        oldest first): unlike the period error, a single late wake counts once."""
        return np.asarray(self._late) * 1e3

    def period_error_ms(self, q: float) -> float:
        if not self._errors:
            return 0.0
        return float(np.percentile(np.asarray(self._errors), q) * 1e3)
