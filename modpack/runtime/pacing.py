"""Fixed-rate loop pacing on the monotonic clock, with sleep (never a busy spin, which
would starve zenoh's callback threads of the GIL), and period-error statistics."""

from __future__ import annotations

import os
import time
from collections import deque
from typing import Optional

import numpy as np


class RunQueueClock:
    """How long the calling thread has waited for a CPU while runnable (s, Linux schedstat of
    the thread that made it). It tells a pause the host's load explains (the thread was ready,
    other work had the CPUs) from a stall (it was stopped, or blocked in a call). None where
    the kernel does not say."""

    def __init__(self) -> None:
        try:
            self._fd: Optional[int] = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
        except OSError:
            self._fd = None

    def waited(self) -> Optional[float]:
        if self._fd is None:
            return None
        try:
            return int(os.pread(self._fd, 128, 0).split()[1]) / 1e9
        except (OSError, IndexError, ValueError):
            return None

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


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
        self._gap_max = 0.0  # s, the longest wake-to-wake interval since take_pauses()
        self._stall_max = 0.0  # s, the longest part of one not spent waiting for a CPU, less a period
        self._run_queue = RunQueueClock()
        self._waited = self._run_queue.waited()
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
        waited, self._waited = self._waited, self._run_queue.waited()
        if self._last_wake is not None:
            gap = now - self._last_wake
            self._errors.append(abs(gap - self.period))
            self._gap_max = max(self._gap_max, gap)
            ready = 0.0 if waited is None or self._waited is None else self._waited - waited
            self._stall_max = max(self._stall_max, gap - ready - self.period)
        self._last_wake = now
        self._wakes.append(now)
        self.ticks += 1
        return now

    def take_pauses(self) -> tuple[float, float]:
        """(pause, stall) since the last call, s: the longest interval between two wake-ups, and
        the longest one's part that the thread did not spend waiting for a CPU, less one period
        (a stall: it was stopped, SIGSTOP, or blocked in a call, or its step ran that long). A
        process shows them here once it runs again."""
        pauses = (self._gap_max, max(0.0, self._stall_max))
        self._gap_max = self._stall_max = 0.0
        return pauses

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
