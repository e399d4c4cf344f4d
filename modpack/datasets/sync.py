"""Streams onto one clock: for each tick of a common grid, the latest sample at or before it.

Every stream keeps its native rate on disk; a policy sees them together. Sampling holds the
last value (zero-order hold) by each row's `recv` time (the recorder's clock, one for all
streams). Ticks before a stream's first sample take its first sample.
"""

from __future__ import annotations

import numpy as np


def grid(start: float, stop: float, rate_hz: float) -> np.ndarray:
    """Ticks from `start` to `stop` (s) at `rate_hz`."""
    n = int(np.floor((stop - start) * rate_hz)) + 1
    return start + np.arange(max(0, n)) / rate_hz


def hold_indices(times: np.ndarray, ticks: np.ndarray) -> np.ndarray:
    """Row index of the latest sample at or before each tick (0 before the first)."""
    idx = np.searchsorted(times, ticks, side="right") - 1
    return np.clip(idx, 0, max(0, len(times) - 1))
