"""The base module's own bus message: what it does with the phone, for the dashboard,
recorders and tests (stream `base/teleop`)."""

from __future__ import annotations

import numpy as np

from modpack.bus.codec import Message, message

TELEOP_STREAM = "base/teleop"


@message
class BaseTeleop(Message):
    """State of the phone-to-base mapping, once per module tick.

    state: "driving", "released: holding", "stale: holding", "waiting for phone", ...
    target: x (m), y (m), yaw (rad) sent on cmd/base this tick, odometry frame; empty if none.
    operator: the operator's centre x (m), y (m), heading (rad) in the WebXR session frame
      (robot axes); empty if no fresh pose.
    pose_age: s since the latest phone pose arrived; -1 before the first.
    pose_rate_hz: phone poses received per second over the last second.
    phone_rtt_ms: round trip measured by the phone page; -1 if unknown.
    references: how many times the session was (re)referenced to the base pose.
    jumps: tracking jumps held (the tracked operator faster than modules.base.max_operator_speed
      or max_operator_turn_rate between two poses).
    """

    state: str
    drive: bool
    target: np.ndarray
    operator: np.ndarray
    pose_age: float
    pose_rate_hz: float
    phone_rtt_ms: float
    references: int
    jumps: int
