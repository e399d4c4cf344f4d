"""The headset's tracking-jump detector (modpack/modules/head/head_jump.py)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from modpack.modules.head.head_jump import HeadJumps

PERIOD = 1.0 / 90.0  # s, the Tracking Streamer app's pose rate


def pose(x: float = 0.0, yaw: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("ZY", [yaw, pitch]).as_matrix()
    T[:3, 3] = [x, 0.0, 1.6]
    return T


def test_a_fast_head_turn_is_not_a_jump_and_a_recentre_is():
    jumps = HeadJumps(max_speed=2.0, max_turn_rate=15.0)
    t = 0.0
    for i in range(90):  # a 6 rad/s head turn for 1 s, with a stride of 0.3 m/s
        t = i * PERIOD
        assert not jumps.jumped(pose(0.3 * t, 6.0 * t), t)
    # the same frames delivered as a burst (a stall): no time between them, no jump either
    for i in range(90, 100):
        assert not jumps.jumped(pose(0.3 * i * PERIOD, 6.0 * i * PERIOD), t + 1e-4 * (i - 89))
    t += 0.01
    assert jumps.jumped(pose(0.3 * t, 6.0 * t + 1.0), t + PERIOD)  # recentred: 1 rad in one frame
    assert jumps.count == 1
    assert jumps.jumped(pose(0.8, 0.0), t + 2 * PERIOD)  # relocalised: 0.5 m in one frame
    assert jumps.count == 2


def test_a_new_stream_is_no_evidence():
    jumps = HeadJumps(2.0, 15.0)
    assert not jumps.jumped(pose(0.0), 0.0)
    jumps.forget()
    assert not jumps.jumped(pose(3.0, 2.0), PERIOD)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.8), st.floats(0.0, 12.0), st.floats(0.0, 2 * math.pi),
       st.lists(st.floats(1.0, 30.0), min_size=5, max_size=60))
def test_no_head_moving_within_the_limits_ever_jumps(speed, turn_rate, heading, gaps):
    """Any head moving at most at 0.9 of the limits, sampled at the app's rate or slower (a
    lossy link drops frames), is never taken for a jump."""
    jumps = HeadJumps(2.0, 15.0)
    t = 0.0
    direction = np.array([math.cos(heading), math.sin(heading), 0.0])
    for k in gaps:
        t += k * PERIOD
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("Z", turn_rate * t).as_matrix()
        T[:3, 3] = speed * t * direction
        assert not jumps.jumped(T, t)
    assert jumps.count == 0
