"""An odometry jump is a base pose faster than any base drives, on the robot's own stamps."""

from __future__ import annotations

import numpy as np
from hypothesis import given, strategies as st

from modpack.robots.odometry_jump import OdometryJumps


def test_a_reset_is_a_jump_and_a_drive_is_not():
    jumps = OdometryJumps(max_speed=1.0, max_turn_rate=3.0)
    assert not jumps.jumped([0.408, 0.09, 0.0], 10.0)
    assert not jumps.jumped([0.410, 0.09, 0.0], 10.01)  # 0.2 m/s
    assert jumps.jumped([-0.024, 0.006, 0.023], 10.02)  # a reset: 0.43 m in 10 ms
    assert not jumps.jumped([-0.024, 0.006, 0.023], 10.02)  # the same state again: no evidence
    assert not jumps.jumped([0.5, 0.0, 0.0], None)  # no stamp: no evidence
    assert jumps.count == 1


@given(st.lists(st.tuples(st.floats(0.002, 0.5), st.floats(-0.9, 0.9), st.floats(-0.9, 0.9), st.floats(-2.9, 2.9)),
                min_size=1, max_size=40))
def test_a_base_within_its_limits_never_jumps(steps):
    """(dt s, vx, vy m/s with |v| < 1.0 by the norm's bound, wz rad/s), any batching of states."""
    jumps = OdometryJumps(max_speed=1.3, max_turn_rate=3.0)
    pose, t = np.zeros(3), 0.0
    jumps.jumped(pose, t)
    for dt, vx, vy, wz in steps:
        t += dt
        pose = pose + np.array([vx, vy, wz]) * dt
        assert not jumps.jumped(pose, t)
