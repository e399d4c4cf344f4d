"""Summary figures of measured durations and of event streams' arrival times, as the dashboard
and the benches print them."""

from __future__ import annotations

from collections import deque
from typing import Iterable, Optional

import numpy as np


def p50_p99_max_ms(seconds: Iterable[float]) -> Optional[tuple[float, float, float]]:
    """p50, p99 and max of durations given in seconds, in ms; None when there are none."""
    t = np.fromiter(seconds, float) * 1e3
    if t.size == 0:
        return None
    p50, p99 = np.percentile(t, [50, 99])
    return float(p50), float(p99), float(t.max())


class ArrivalTimes:
    """When the events of one stream happened (monotonic s): the last `window` of them for
    rates and gaps, and the count, first and last since the start.

    One thread adds while others read. Every read takes a tuple snapshot of the deque, which
    CPython copies without releasing the GIL; iterating the deque itself races with the
    writer ("deque mutated during iteration")."""

    def __init__(self, window: int = 2048):
        self._times: deque[float] = deque(maxlen=window)
        self.count = 0
        self.first: Optional[float] = None
        self.last: Optional[float] = None

    def add(self, t: float) -> None:
        self.count += 1
        if self.first is None:
            self.first = t
        self.last = t
        self._times.append(t)

    def between(self, start: float, end: float) -> int:
        """Events kept with start <= t <= end."""
        return sum(1 for t in tuple(self._times) if start <= t <= end)

    def rate_between(self, start: float, end: float) -> float:
        """Mean rate (Hz) over [start, end]."""
        return self.between(start, end) / max(end - start, 1e-9)

    def rate(self, now: float, window: float = 1.0) -> float:
        """Events per second over the last `window` seconds; while the stream is younger than
        that, over its age (a stream 0.2 s old at 60 Hz reads 60, not 12)."""
        if self.first is not None and now - self.first < window:
            return self.between(self.first, now) / max(now - self.first, 1e-3)
        return self.between(now - window, now) / window

    def mean_rate(self) -> Optional[float]:
        """Events per second from the first to the last; None before two distinct times."""
        if self.count < 2 or self.last <= self.first:
            return None
        return (self.count - 1) / (self.last - self.first)

    def age(self, now: float) -> Optional[float]:
        """Seconds since the last event (0 if it came after `now` was read); None before one."""
        return None if self.last is None else max(0.0, now - self.last)

    def gaps_ms(self) -> Optional[tuple[float, float]]:
        """p50 and max time between consecutive events kept (ms); None below three events."""
        times = np.asarray(tuple(self._times))
        if times.size < 3:
            return None
        gaps = np.diff(times) * 1e3
        return float(np.percentile(gaps, 50)), float(gaps.max())
