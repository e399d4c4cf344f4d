"""What travels between the phone page and the backpack over the websocket (JSON text frames),
and the thread-safe inbox where the server leaves the phone's poses for the module.

Phone -> backpack:
  {"type": "pose", "seq": 17, "t": 1234.5, "xr_t": 1230.1, "p": [x, y, z], "q": [x, y, z, w],
   "drive": true, "emulated": false, "rtt": 12.3}
  p, q: the viewer pose in the WebXR 'local' space (m; unit quaternion). t: the page's
  performance.now() (ms) when sent; xr_t: the XR frame time (ms); seq counts frames; drive:
  the deadman (thumb on the screen); emulated: the browser only guesses the position; rtt: the
  page's measured round trip (ms) or null.
Backpack -> phone:
  {"type": "paired", "session": "..."}      pairing accepted (keep the session for reconnects)
  {"type": "ack", "seq": 17, "t": 1234.5}   echo of a pose, for the page's latency display
  {"type": "robot", "state": "driving", "text": "..."}  what the base does with the poses
  {"type": "prompt", "text": "...", "progress": 0.4}   calibration instructions (progress 0..1 or null)
  {"type": "error", "reason": "..."}         why the connection is about to close
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from modpack.runtime.stats import ArrivalTimes

MAX_POSITION = 1000.0  # m, a WebXR position farther than this from the session origin is garbage


class ProtocolError(ValueError):
    """A message from the phone that cannot be used (str() is the reason, counted)."""


@dataclass(frozen=True)
class PoseSample:
    arrival: float  # s, monotonic time the backpack received it
    seq: int  # the page's frame counter
    phone_time: float  # ms, the page's performance.now() when sent
    xr_time: float  # ms, XR frame time
    position: np.ndarray  # m, viewer position in `xr`
    orientation: np.ndarray  # viewer orientation in `xr`, unit quaternion (x, y, z, w)
    drive: bool  # deadman held
    rtt_ms: Optional[float]  # round trip the page measured, if any
    connection: int  # which websocket connection brought it


def _number(obj: dict, key: str, default: Optional[float] = None) -> float:
    value = obj.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProtocolError(f"'{key}' is not a number")
    value = float(value)
    if not math.isfinite(value):
        raise ProtocolError(f"'{key}' is not finite")
    return value


def _floats(obj: dict, key: str, n: int) -> np.ndarray:
    value = obj.get(key)
    if not isinstance(value, list) or len(value) != n:
        raise ProtocolError(f"'{key}' is not a list of {n} numbers")
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
        raise ProtocolError(f"'{key}' is not a list of {n} numbers")
    arr = np.array(value, float)
    if not np.all(np.isfinite(arr)):
        raise ProtocolError(f"'{key}' has a non-finite value")
    return arr


def parse_pose(obj: dict, arrival: float, connection: int = 0) -> PoseSample:
    """A pose message as a PoseSample; raises ProtocolError for anything unusable."""
    if obj.get("emulated"):
        raise ProtocolError("untracked (the browser only estimates the position)")
    p = _floats(obj, "p", 3)
    if np.max(np.abs(p)) > MAX_POSITION:
        raise ProtocolError("position is implausibly far from the session origin")
    q = _floats(obj, "q", 4)
    norm = float(np.linalg.norm(q))
    if not 0.5 < norm < 1.5:
        raise ProtocolError(f"quaternion norm {norm:.3f} is not 1")
    seq = obj.get("seq")
    if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
        raise ProtocolError("'seq' is not a non-negative integer")
    drive = obj.get("drive", False)
    if not isinstance(drive, bool):
        raise ProtocolError("'drive' is not true or false")
    rtt = obj.get("rtt")
    rtt_ms = None if rtt is None else _number(obj, "rtt")
    return PoseSample(arrival, seq, _number(obj, "t", 0.0), _number(obj, "xr_t", 0.0), p, q / norm, drive,
                      rtt_ms, connection)


class PoseInbox:
    """The latest pose from the phone and counters, written by the server thread and read by
    the module's loop. Optionally calls `sink(sample)` for every accepted pose."""

    WINDOW = 600

    def __init__(self, sink: Optional[Callable[[PoseSample], None]] = None):
        self._lock = threading.Lock()
        self._latest: Optional[PoseSample] = None
        self.arrivals = ArrivalTimes(self.WINDOW)
        self._last_seq: dict[int, int] = {}
        self.sink = sink
        self.rejected = 0
        self.out_of_order = 0
        self.last_reject = ""

    def put(self, sample: PoseSample) -> bool:
        with self._lock:
            last = self._last_seq.get(sample.connection)
            if last is not None and sample.seq <= last:
                self.out_of_order += 1
                return False
            self._last_seq = {sample.connection: sample.seq}
            self._latest = sample
            self.arrivals.add(sample.arrival)
        if self.sink is not None:
            self.sink(sample)
        return True

    def reject(self, reason: str) -> None:
        with self._lock:
            self.rejected += 1
            self.last_reject = reason

    @property
    def latest(self) -> Optional[PoseSample]:
        return self._latest

    @property
    def count(self) -> int:
        """Poses accepted since the start."""
        return self.arrivals.count

    def rate(self, now: Optional[float] = None, window: float = 1.0) -> float:
        """Poses per second over the last `window` seconds."""
        return self.arrivals.rate(time.monotonic() if now is None else now, window)

    def rate_between(self, start: float, end: float) -> float:
        """Mean pose rate (Hz) over [start, end], from the arrival times kept."""
        return self.arrivals.rate_between(start, end)
