"""The base module's per-tick logic (stale hold, deadman, re-reference) and the wire format."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from modpack.modules.base import tracker as tracking
from modpack.modules.base.frames import PhoneGeometry, phone_pose, upright
from modpack.modules.base.protocol import PoseInbox, PoseSample, ProtocolError, parse_pose

GEOMETRY = PhoneGeometry.make([-0.004, 0.019, -0.055], [90, 0, 180], [0.3, 0.0, 0.0])


def sample(t: float, x: float, yaw: float = 0.0, drive: bool = True, seq: int = 0) -> PoseSample:
    p, q = phone_pose(upright(x, 0.0, yaw), GEOMETRY)
    return PoseSample(t, seq, t * 1e3, t * 1e3, p, q, drive, None, 1)


def test_stale_input_holds_at_the_current_base_pose_then_re_references():
    tr = tracking.OperatorTracker(GEOMETRY, timeout=0.1)
    base = np.array([1.0, 2.0, 0.5])
    out = tr.update(0.0, None, base)
    assert out.state == tracking.WAITING and np.array_equal(out.target, base)
    out = tr.update(0.01, sample(0.0, 0.0), base)
    assert out.state == tracking.DRIVING and np.allclose(out.target, base)
    out = tr.update(0.5, sample(0.49, 0.2), base)
    assert np.allclose(out.target[:2], base[:2] + 0.2 * np.array([math.cos(0.5), math.sin(0.5)]))
    # No pose for longer than the timeout: the target is wherever the base is now.
    moved = np.array([1.1, 2.05, 0.5])
    out = tr.update(0.6, sample(0.49, 0.2), moved)
    assert out.state == tracking.STALE and np.array_equal(out.target, moved)
    assert out.age == pytest.approx(0.11)
    # Poses again, the operator having walked on: new reference, no jump.
    out = tr.update(0.7, sample(0.69, 0.6), moved)
    assert out.state == tracking.DRIVING and np.allclose(out.target, moved)
    assert tr.references == 2


def test_deadman_release_holds_and_resume_does_not_jump():
    tr = tracking.OperatorTracker(GEOMETRY, timeout=0.1)
    base = np.zeros(3)
    targets = []
    for i in range(120):  # walk forward at 0.3 m/s; thumb off between 0.5 s and 1.0 s
        t = i / 60
        drive = not (0.5 <= t < 1.0)
        out = tr.update(t + 0.001, sample(t, 0.3 * t, drive=drive, seq=i), base)
        targets.append(out.target.copy())
        base = out.target.copy()  # a perfect follower
        assert out.state == (tracking.DRIVING if drive else tracking.RELEASED)
    steps = np.linalg.norm(np.diff(np.array(targets)[:, :2], axis=0), axis=1)
    assert steps.max() < 0.3 / 60 + 1e-9  # never more than the operator's own step
    # Released for 0.5 s: the base stayed put, so it ends 0.15 m short of the operator.
    assert targets[-1][0] == pytest.approx(0.3 * 119 / 60 - 0.15, abs=0.006)
    assert tr.references == 2


def test_no_base_state_publishes_nothing():
    tr = tracking.OperatorTracker(GEOMETRY, timeout=0.1)
    out = tr.update(0.0, sample(0.0, 0.0), None)
    assert out.target is None and out.state == tracking.NO_BASE


def test_turn_in_place_is_a_pure_rotation_of_the_target():
    tr = tracking.OperatorTracker(GEOMETRY, timeout=0.1)
    base = np.array([0.5, -0.5, 1.0])
    for i, yaw in enumerate(np.linspace(0, 2.5, 50)):  # 2.55 rad/s: under the 3 rad/s jump limit
        out = tr.update(i * 0.02 + 0.001, sample(i * 0.02, 0.0, yaw, seq=i), base)
        assert np.allclose(out.target[:2], base[:2], atol=1e-9)
        assert math.remainder(out.target[2] - 1.0 - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_a_tracking_jump_holds_the_base_and_re_references():
    """Issue 16: with the thumb held, a 50 m jump of the tracked phone drove the base 0.39 m at
    up to 0.44 m/s before it re-referenced. Now the jump's pose holds and the next one
    re-references: the base never follows it."""
    tr = tracking.OperatorTracker(GEOMETRY, timeout=0.1)
    base = np.zeros(3)
    targets, states = [], []
    for i in range(120):  # walk at 0.3 m/s; at 1 s the tracking jumps 50 m ahead (and stays there)
        t = i / 60
        x = 0.3 * t + (50.0 if t >= 1.0 else 0.0)
        out = tr.update(t + 0.001, sample(t, x, seq=i), base)
        targets.append(out.target.copy())
        states.append(out.state)
        base = out.target.copy()  # a perfect follower
    assert states.count(tracking.JUMP) == 1 and tr.jumps == 1 and tr.references == 2
    steps = np.linalg.norm(np.diff(np.array(targets)[:, :2], axis=0), axis=1)
    assert steps.max() < 0.3 / 60 + 1e-9  # never more than the operator's own walking step
    assert targets[-1][0] == pytest.approx(0.3 * 119 / 60 - 1 / 60 * 0.3, abs=0.006)  # one step lost, 50 m not taken


@pytest.mark.parametrize("speed,turn_rate,jump", [
    (1.9, 0.0, False), (2.2, 0.0, True), (0.0, 2.9, False), (0.0, 3.2, True), (1.0, 1.0, False)])
def test_a_jump_is_faster_than_a_person_walks_or_turns(speed, turn_rate, jump):
    tr = tracking.OperatorTracker(GEOMETRY, timeout=0.1, max_speed=2.0, max_turn_rate=3.0)
    base = np.zeros(3)
    for i in range(30):  # steady at 60 Hz, timed on the phone's XR clock
        t = i / 60
        out = tr.update(t + 0.001, sample(t, speed * t, turn_rate * t, seq=i), base)
    assert (tr.jumps > 0) == jump


@settings(max_examples=200, deadline=None)
@given(dt=st.floats(0.005, 0.2), dx=st.floats(-5.0, 5.0), dyaw=st.floats(-1.0, 1.0))
def test_the_base_target_never_moves_faster_than_the_limits_allow(dt, dx, dyaw):
    """Between two poses the target moves by at most what max_speed and max_turn_rate allow in
    their XR time apart: a faster change holds instead."""
    assume(abs(abs(dx) / dt - 2.0) > 1e-6 and abs(abs(dyaw) / dt - 3.0) > 1e-6)  # not on the limit itself
    tr = tracking.OperatorTracker(GEOMETRY, timeout=1.0, max_speed=2.0, max_turn_rate=3.0)
    base = np.zeros(3)
    first = tr.update(0.001, sample(0.0, 0.0, seq=1), base)
    second = tr.update(dt + 0.001, sample(dt, dx, dyaw, seq=2), first.target)
    moved = np.linalg.norm(second.target[:2] - first.target[:2])
    turned = abs(math.remainder(second.target[2] - first.target[2], 2 * math.pi))
    assert moved <= 2.0 * dt + 1e-9 and turned <= 3.0 * dt + 1e-9
    assert (second.state == tracking.JUMP) == (abs(dx) / dt > 2.0 or abs(dyaw) / dt > 3.0)


def _msg(**kw):
    msg = {"type": "pose", "seq": 3, "t": 10.0, "xr_t": 9.0, "p": [0.1, 1.2, -0.3], "q": [0, 0, 0, 1], "drive": True}
    msg.update(kw)
    return msg


def test_parse_pose_accepts_a_page_message_and_normalises_the_quaternion():
    s = parse_pose(_msg(q=[0, 0, 0, 1.2], rtt=14.5), arrival=5.0, connection=2)
    assert s.seq == 3 and s.drive and s.rtt_ms == 14.5 and s.connection == 2
    assert np.allclose(s.orientation, [0, 0, 0, 1])


@pytest.mark.parametrize("bad, reason", [
    ({"p": [0, float("nan"), 0]}, "non-finite"),
    ({"p": [0, 0]}, "list of 3 numbers"),
    ({"p": [0, "1", 0]}, "list of 3 numbers"),
    ({"p": [0, 5000, 0]}, "implausibly far"),
    ({"q": [0, 0, 0, 0]}, "quaternion norm"),
    ({"q": [0, 0, float("inf"), 1]}, "non-finite"),
    ({"seq": -1}, "seq"),
    ({"seq": 1.5}, "seq"),
    ({"drive": "yes"}, "drive"),
    ({"emulated": True}, "untracked"),
    ({"t": float("nan")}, "not finite"),
])
def test_parse_pose_rejects_what_cannot_drive_a_robot(bad, reason):
    with pytest.raises(ProtocolError, match=reason):
        parse_pose(_msg(**bad), arrival=0.0)


def test_inbox_keeps_the_latest_in_order_and_measures_rate():
    seen = []
    inbox = PoseInbox(sink=seen.append)
    for i in range(120):
        inbox.put(parse_pose(_msg(seq=i), arrival=i / 60))
    assert not inbox.put(parse_pose(_msg(seq=50), arrival=2.0))  # out of order on the same connection
    assert inbox.out_of_order == 1
    assert inbox.latest.seq == 119 and len(seen) == 120
    assert inbox.rate(now=119 / 60) == pytest.approx(60, abs=1.5)
    # A new connection (page reloaded) may start its count again.
    assert inbox.put(parse_pose(_msg(seq=0), arrival=2.1, connection=7))


def test_an_odometry_jump_re_references_so_the_base_is_not_driven_back():
    """A simulated world's reset put the robot home while the base module still mapped the
    phone to the old odometry: the base drove 0.6 m back to where the last episode ended,
    into the next episode's basket. A base pose that moves faster than a base can now drops
    the reference; the next is taken at the new pose."""
    tr = tracking.OperatorTracker(GEOMETRY, timeout=0.1)
    base, stamp = np.array([-0.03, 0.59, 1.3]), 10.0
    for i in range(30):  # the operator stands; the base is where the last episode left it
        out = tr.update(i / 60, sample(i / 60, 0.0, seq=i), base, stamp + i / 60)
    np.testing.assert_allclose(out.target, base)
    home = np.zeros(3)
    for i in range(30, 60):  # the reset: the odometry shows home from one state to the next
        out = tr.update(i / 60, sample(i / 60, 0.0, seq=i), home, stamp + i / 60)
        np.testing.assert_allclose(out.target, home, atol=1e-9)
    assert tr.odometry.count == 1 and tr.references == 2


@given(step=st.floats(0.0, 0.049), dt=st.floats(1e-4, 0.1), turn=st.floats(0.0, 0.099))
@settings(max_examples=60, deadline=None)
def test_a_base_that_drives_or_reports_in_batches_is_no_odometry_jump(step, dt, turn):
    tr = tracking.OperatorTracker(GEOMETRY, timeout=0.1)
    tr.update(0.0, sample(0.0, 0.0), np.zeros(3), 1.0)
    tr.update(0.01, sample(0.01, 0.0, seq=1), np.array([step, 0.0, turn]), 1.0 + dt)
    assert tr.odometry.count == 0 and tr.references == 1
