"""The last few seconds of each observed stream, as the recorder would have stored them.

Each row keeps what a recorded row keeps for the observation: `t` (the sender's capture
stamp: a frame's `capture_stamp`, else the message stamp, as `recording.columns.capture_time`
takes it), `recv` (when it arrived here) and the observed columns. `clock()` puts the rows on
the common clock with `sync.stream_times`, exactly as training reads a recorded episode, so
`datasets.samples.observe` gets the same inputs live as from disk.
"""

from __future__ import annotations

import threading
import time
from collections import deque

import numpy as np

from modpack.datasets import sync
from modpack.recording.columns import capture_time


def stale_reason(arrivals: dict, now: float, max_age: float) -> str:
    """Why an observation is stale: the first stream (name -> its newest arrival, None: never)
    older than `max_age`, or "" when every one is fresh. The player and the policy process both
    stop an episode on it."""
    for stream, arrived in arrivals.items():
        if arrived is None or now - arrived > max_age:
            age = "never received" if arrived is None else f"{now - arrived:.2f} s old"
            return f"stale observation: {stream} {age} (deploy.max_observation_age={max_age:g})"
    return ""


class StreamBuffer:
    def __init__(self, columns: tuple[str, ...], keep_s: float):
        self.columns = columns
        self.keep_s = float(keep_s)
        self._rows: deque = deque()  # (t, recv, {column: array})
        self._lock = threading.Lock()  # rows arrive on the bus's thread, are read on the loop's

    def add(self, msg) -> None:
        recv = time.monotonic()
        row = (capture_time(msg), recv, {c: np.array(getattr(msg, c)) for c in self.columns})  # copies: the bus reuses buffers
        with self._lock:
            self._rows.append(row)
            while self._rows and recv - self._rows[0][1] > self.keep_s:
                self._rows.popleft()

    def clear(self) -> None:
        with self._lock:
            self._rows.clear()

    def snapshot(self) -> "Snapshot":
        with self._lock:
            rows = list(self._rows)
        return Snapshot(rows)

    def newest_arrival(self) -> float | None:
        with self._lock:
            return self._rows[-1][1] if self._rows else None

    def __len__(self) -> int:
        return len(self._rows)


class Snapshot:
    """A buffer's rows at one moment (they do not change while an observation is built)."""

    def __init__(self, rows: list):
        self.rows = rows

    def clock(self) -> np.ndarray:
        t = np.array([r[0] for r in self.rows], float)
        recv = np.array([r[1] for r in self.rows], float)
        times = sync.stream_times(t, recv)
        return np.maximum.accumulate(times) if len(times) else times  # a reordered row never runs the clock back

    def column(self, name: str) -> np.ndarray:
        return np.stack([np.asarray(r[2][name], float) for r in self.rows])

    def item(self, i: int, name: str) -> np.ndarray:
        return self.rows[int(i)][2][name]
