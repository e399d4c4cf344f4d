"""Streams onto one clock: for each tick of a common grid, the latest sample at or before it.

Every stream keeps its native rate on disk; a policy sees them together. A row's time on the
common clock is its capture stamp `t` (the sender's clock: exact spacing) moved onto the
recorder's clock by the stream's median `recv - t` (the typical delivery delay; the median
ignores rows a busy writer received late, and it also bridges a robot computer whose
monotonic clock is another machine's). Sampling holds the last value (zero-order hold);
ticks before a stream's first sample take its first sample.
"""

from __future__ import annotations

import numpy as np


def grid(start: float, stop: float, rate_hz: float) -> np.ndarray:
    """Ticks from `start` to `stop` (s) at `rate_hz`."""
    n = int(np.floor((stop - start) * rate_hz)) + 1
    return start + np.arange(max(0, n)) / rate_hz


def increasing_mask(times: np.ndarray) -> np.ndarray:
    """The rows whose stamps rise past every stamp before them: a repeated stamp keeps its
    first row; a stamp that went back (a sender's clock stepped), and those after it up to
    where the stream was, are dropped; a NaN stamp after the first too."""
    times = np.asarray(times, float)
    if not len(times):
        return np.zeros(0, bool)
    return np.r_[True, times[1:] > np.fmax.accumulate(times)[:-1]]  # (fmax: past a NaN)


def hold_indices(times: np.ndarray, ticks: np.ndarray) -> np.ndarray:
    """Row index of the latest sample at or before each tick (0 before the first), among the
    rows whose stamps increase (increasing_mask): a binary search over stamps that went back
    would pick rows from anywhere."""
    times = np.asarray(times, float)
    keep = increasing_mask(times)
    if keep.all():  # (an empty stream too)
        idx = np.searchsorted(times, ticks, side="right") - 1
        return np.clip(idx, 0, max(0, len(times) - 1))
    rows = np.flatnonzero(keep)
    idx = np.searchsorted(times[rows], ticks, side="right") - 1
    return rows[np.clip(idx, 0, len(rows) - 1)]


def stream_times(t: np.ndarray, recv: np.ndarray) -> np.ndarray:
    """Capture stamps on the recorder's clock (s): t + median(recv - t)."""
    t = np.asarray(t, float)
    if not len(t):
        return t
    return t + float(np.median(np.asarray(recv, float) - t))


def read_times(ep, stream: str) -> np.ndarray:
    """A stream's rows on the common clock (see stream_times)."""
    n = ep.rows(stream)
    return stream_times(ep.array(stream, "t")[:n], ep.array(stream, "recv")[:n])
