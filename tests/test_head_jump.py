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
    arrival = t
    for i in range(90, 100):
        arrival += 1e-4
        assert not jumps.jumped(pose(0.3 * i * PERIOD, 6.0 * i * PERIOD), arrival)
    t = 100 * PERIOD
    arrival += PERIOD
    assert jumps.jumped(pose(0.3 * t, 6.0 * t + 1.0), arrival)  # recentred: 1 rad more than a frame's turn
    assert jumps.count == 1
    arrival += PERIOD
    assert jumps.jumped(pose(0.3 * t + 0.5, 6.0 * t + 1.0), arrival)  # relocalised: 0.5 m in one frame
    assert jumps.count == 2


def test_a_recentre_across_a_gap_is_still_a_jump():
    """pi rad after a 0.25 s stall is 12.6 rad/s over the stall, under the limit; judged over at
    most longest_dt (the head module's timeout) it is a jump."""
    jumps = HeadJumps(max_speed=2.0, max_turn_rate=15.0, longest_dt=0.1)
    assert not jumps.jumped(pose(yaw=0.0), 0.0)
    assert jumps.jumped(pose(yaw=math.pi), 0.25)
    assert jumps.jumped(pose(x=1.0, yaw=math.pi), 0.75)  # 1 m after 0.5 s: 2 m/s over the gap
    # a head turning at 3 rad/s through a 0.4 s gap (1.2 rad) is no jump
    assert not jumps.jumped(pose(x=1.0, yaw=math.pi + 1.2), 1.15)


def test_a_new_stream_is_no_evidence():
    jumps = HeadJumps(2.0, 15.0)
    assert not jumps.jumped(pose(0.0), 0.0)
    jumps.forget()
    assert not jumps.jumped(pose(3.0, 2.0), PERIOD)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.8), st.floats(0.0, 12.0), st.floats(0.0, 2 * math.pi),
       st.lists(st.floats(1.0, 9.0), min_size=5, max_size=60))
def test_no_head_moving_within_the_limits_ever_jumps(speed, turn_rate, heading, gaps):
    """Any head moving at most at 0.9 of the speed limit and 0.8 of the turn limit, sampled at
    the app's rate or slower (frames dropped: a turn of up to 12 rad/s x 0.1 s judged),
    is never taken for a jump."""
    jumps = HeadJumps(2.0, 15.0, longest_dt=0.1)
    t = 0.0
    direction = np.array([math.cos(heading), math.sin(heading), 0.0])
    for k in gaps:
        t += k * PERIOD
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("Z", turn_rate * t).as_matrix()
        T[:3, 3] = speed * t * direction
        assert not jumps.jumped(T, t)
    assert jumps.count == 0


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.8), st.floats(0.0, 8.0), st.floats(0.0, 2 * math.pi),
       st.lists(st.floats(0.0, 0.15), min_size=5, max_size=90))
def test_delayed_and_bunched_arrivals_of_a_moving_head_never_jump(speed, turn_rate, heading, delays):
    """Every frame of a head at up to 1.8 m/s and 8 rad/s (a fast head turn peaks near 6),
    each delayed in transit by 0-150 ms and arriving in order (so delayed frames bunch up
    behind one another): never a jump."""
    jumps = HeadJumps(2.0, 15.0, longest_dt=0.1)
    direction = np.array([math.cos(heading), math.sin(heading), 0.0])
    arrival = 0.0
    for i, delay in enumerate(delays):
        t = i * PERIOD
        arrival = max(arrival, t + delay)
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("Z", turn_rate * t).as_matrix()
        T[:3, 3] = speed * t * direction
        assert not jumps.jumped(T, arrival)
    assert jumps.count == 0
