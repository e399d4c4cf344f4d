"""Reads the CPU wake-up latency in force (PM QoS), for tests/test_realtime.py."""

from __future__ import annotations

import os
import struct

from modpack.runtime.realtime import PM_QOS_DEVICE


def effective_latency_us():
    """The smallest request any process holds (us); the kernel's default when none; None when
    the device cannot be read here (no PM QoS, or not root)."""
    try:
        with open(PM_QOS_DEVICE, "rb") as f:
            return struct.unpack("=i", f.read(4))[0]
    except OSError:
        return None


def readable() -> bool:
    return os.access(PM_QOS_DEVICE, os.R_OK | os.W_OK) and effective_latency_us() is not None
