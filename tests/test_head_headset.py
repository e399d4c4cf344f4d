"""The headset path over real gRPC: the fake Tracking Streamer (avp-stream's own protocol
modules) and the head module's client, plus avp-stream's own VisionProStreamer as a witness
that the fake speaks the app's protocol. No mock of either side."""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from modpack.modules.head import avp
from modpack.modules.head.fake_headset import (BODY_EXTRAPOLATION, FakeHeadset, FakeHeadsetError, RecordedHead, body_now,
                                               pick_loopback_address)
from modpack.modules.head.head_jump import HeadJumps
from modpack.modules.head.headset import HeadsetClient
from modpack.modules.head.module import no_pose_reason


def wait_for(predicate, timeout: float = 10.0, period: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return False


def pose(yaw: float = 0.3, xyz=(0.5, -0.2, 1.6)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("ZYX", [yaw, 0.1, -0.05]).as_matrix()
    T[:3, 3] = xyz
    return T


@pytest.fixture
def running():
    """Start fakes and clients through this; everything is stopped at the end."""
    things = []

    def start(obj):
        things.append(obj)
        return obj.start()

    yield start
    for obj in reversed(things):
        (obj.close if isinstance(obj, HeadsetClient) else obj.stop)()


def test_conversion_round_trips_through_the_apps_message():
    api = avp.load()
    for yaw in np.linspace(-3, 3, 7):
        message = api.pb2.Matrix4x4()
        avp.fill_matrix(message, avp.raw_from_head(pose(yaw)))
        np.testing.assert_allclose(avp.head_from_raw(message), pose(yaw), atol=1e-6)  # float32 on the wire
    # the app's frames: Y up. A head level and looking along the app's -z is avp-stream's +y.
    message = api.pb2.Matrix4x4()
    avp.fill_matrix(message, np.eye(4))
    head = avp.head_from_raw(message)
    np.testing.assert_allclose(head[:3, 1], [0, 1, 0], atol=1e-12)  # forward
    np.testing.assert_allclose(head[:3, 2], [0, 0, 1], atol=1e-12)  # up


def test_client_streams_poses_from_the_fake_headset(running):
    host = pick_loopback_address()
    target = pose()
    fake = running(FakeHeadset(host, lambda now: target, rate_hz=90.0))
    client = running(HeadsetClient(host, reconnect_interval=0.1))
    assert wait_for(lambda: client.count >= 90)
    time.sleep(1.0)
    now = time.monotonic()
    s = client.summary(now)
    assert s["state"] == "streaming" and s["connects"] == 1 and s["rejected"] == 0
    # 90 Hz sent: the stream flows and is not starved (an order of magnitude; the figure a
    # loaded machine reaches is no property of the client)
    assert s["rate_hz"] > 9.0, s
    assert s["age_ms"] < 1000.0, s
    np.testing.assert_allclose(client.latest().matrix, target, atol=1e-5)
    assert fake.discovery_requests[0] == "127.0.0.1"  # the client told the "app" its address
    assert fake.sent >= client.count


def test_avp_streams_own_client_agrees_with_ours(running):
    """avp-stream's VisionProStreamer, against the same fake: the same head pose."""
    host = pick_loopback_address()
    target = pose(-0.8, (1.0, 2.0, 1.5))
    running(FakeHeadset(host, lambda now: target, rate_hz=90.0))
    client = running(HeadsetClient(host, reconnect_interval=0.1))
    api = avp.load()
    box = {}

    def construct():  # its constructor blocks until the first pose arrives
        box["streamer"] = api.streamer.VisionProStreamer(ip=host, record=False)

    thread = threading.Thread(target=construct, daemon=True)
    thread.start()
    thread.join(15.0)
    streamer = box.get("streamer")
    assert streamer is not None, "VisionProStreamer got no pose from the fake headset"
    try:
        assert wait_for(lambda: client.latest() is not None)
        np.testing.assert_allclose(streamer.get_latest().head, client.latest().matrix, atol=1e-9)
        np.testing.assert_allclose(streamer.get_latest().head, target, atol=1e-5)
    finally:
        streamer.cleanup()


def test_stale_stream_then_dropped_stream_then_restarted_headset(running):
    host = pick_loopback_address()
    fake = running(FakeHeadset(host, lambda now: pose(), rate_hz=90.0))
    client = running(HeadsetClient(host, reconnect_interval=0.1))
    assert wait_for(lambda: client.count > 10)
    fake.pause()  # tracking lost: the stream stays open, no poses
    time.sleep(0.4)
    assert client.age(time.monotonic()) > 0.3 and client.state == "streaming"
    fake.resume()
    assert wait_for(lambda: client.age(time.monotonic()) < 0.1)
    fake.drop_streams()  # the app closed the stream: the client reconnects
    assert wait_for(lambda: client.connects == 2)
    n = client.count
    assert wait_for(lambda: client.count > n + 10)
    fake.stop()  # the headset is gone
    assert wait_for(lambda: client.state == "connecting")
    again = running(FakeHeadset(host, lambda now: pose(1.0), rate_hz=90.0))
    assert wait_for(lambda: client.connects == 3)
    assert wait_for(lambda: np.allclose(client.latest().matrix, pose(1.0), atol=1e-5))
    assert again.streams_opened == 1


def test_a_reconnect_and_a_tracking_jump_each_begin_a_new_epoch(running):
    """The poses after a new stream, and after a jump of the head, carry a new epoch (the head
    module references afresh on it); the summary counts the jump."""
    host = pick_loopback_address()
    head = {"yaw": 0.3}
    fake = running(FakeHeadset(host, lambda now: pose(head["yaw"]), rate_hz=90.0))
    client = running(HeadsetClient(host, reconnect_interval=0.1, jumps=HeadJumps(2.0, 15.0, longest_dt=0.1)))
    assert wait_for(lambda: client.count > 10)
    first = client.latest().epoch
    assert first == 1  # the first stream
    fake.drop_streams()
    assert wait_for(lambda: client.connects == 2 and client.latest().epoch == 2)
    head["yaw"] = 0.3 + math.pi / 2  # recentred: a quarter turn from one frame to the next
    assert wait_for(lambda: client.latest().epoch == 3)
    assert client.summary(time.monotonic())["jumps"] == 1
    n = client.count
    assert wait_for(lambda: client.count > n + 10)
    assert client.latest().epoch == 3  # steady again: no more jumps


@pytest.mark.parametrize("bad", ["nan", "scaled", "zero"])
def test_bad_poses_are_dropped_and_counted(running, bad):
    host = pick_loopback_address()
    matrix = pose()
    if bad == "nan":
        matrix[0, 3] = np.nan
    elif bad == "scaled":
        matrix[:3, :3] *= 1.5
    else:
        matrix[:] = 0.0
    running(FakeHeadset(host, lambda now: matrix, rate_hz=90.0))
    client = running(HeadsetClient(host, reconnect_interval=0.1))
    assert wait_for(lambda: client.rejected >= 20)
    assert client.latest() is None and client.count == 0
    # the dashboard says the poses are refused, and how many (it said "no headset")
    summary = client.summary(time.monotonic())
    reason = no_pose_reason(summary)
    assert reason.startswith("holding: every headset pose rejected (") and "no headset" not in reason
    assert int(reason.split("(")[1].split()[0]) == summary["rejected"] >= 20


def test_no_headset_keeps_trying_and_closes_promptly():
    host = pick_loopback_address()  # nothing listens there
    client = HeadsetClient(host, reconnect_interval=0.1).start()
    try:
        assert wait_for(lambda: "no answer" in client.last_error or "UNAVAILABLE" in client.last_error, timeout=8.0)
        assert client.latest() is None and client.state == "connecting"
    finally:
        started = time.monotonic()
        client.close()
        assert time.monotonic() - started < 3.0


def test_a_second_fake_cannot_take_the_same_address(running):
    host = pick_loopback_address()
    running(FakeHeadset(host, lambda now: pose()))
    with pytest.raises(FakeHeadsetError):
        FakeHeadset(host, lambda now: pose()).start()


def test_recorded_head_trajectory_is_replayed(tmp_path, running):
    """A Tracking Streamer recording: `headMatrix` column-major in the app's raw frames."""
    raw = []
    lines = []
    for i in range(30):
        head = pose(0.02 * i, (0.0, 0.01 * i, 1.6))
        r = avp.raw_from_head(head)
        raw.append(head)
        lines.append(json.dumps({"timestamp": 100.0 + i / 30.0, "headMatrix": r.T.reshape(-1).tolist()}))
    path = tmp_path / "tracking.jsonl"
    path.write_text("\n".join(lines + ["not json", json.dumps({"timestamp": 0})]) + "\n")
    recorded = RecordedHead(path)
    assert len(recorded.poses) == 30 and math.isclose(recorded.duration, 1.0, rel_tol=1e-6)
    np.testing.assert_allclose(recorded(0.0), raw[0], atol=1e-9)
    np.testing.assert_allclose(recorded(0.5), raw[15], atol=1e-9)
    np.testing.assert_allclose(recorded(1.0 + 0.1), raw[3], atol=1e-9)  # looped
    host = pick_loopback_address()
    running(FakeHeadset(host, RecordedHead(path), rate_hz=60.0))
    client = running(HeadsetClient(host, reconnect_interval=0.1))
    seen = []
    assert wait_for(lambda: seen.append(client.latest().matrix.copy()) or len(seen) > 60 if client.latest() else False)
    for m in seen:  # every pose received is one of the recording's
        assert min(np.abs(m - r).max() for r in raw) < 1e-5
    with pytest.raises(FakeHeadsetError, match="fewer than two frames"):
        bad = tmp_path / "empty.jsonl"
        bad.write_text("{}\n")
        RecordedHead(bad)


def test_the_scripted_body_is_carried_on_with_the_base_velocity():
    """The scripted headset's body between base states: the last one moved on with its
    velocity (base frame), for at most BODY_EXTRAPOLATION; nothing before the first."""
    assert body_now([0.0] * 8, 1.0) is None
    facing_left = [1.0, 1.0, 2.0, math.pi / 2, 0.5, 0.0, 0.2, 10.0]  # walking forward at 0.5 m/s, turning
    np.testing.assert_allclose(body_now(facing_left, 10.2), [1.0, 2.1, math.pi / 2 + 0.04], atol=1e-12)
    far = body_now(facing_left, 10.0 + 5.0)
    np.testing.assert_allclose(far, [1.0, 2.0 + 0.5 * BODY_EXTRAPOLATION, math.pi / 2 + 0.2 * BODY_EXTRAPOLATION], atol=1e-12)
    np.testing.assert_allclose(body_now(facing_left, 9.0), facing_left[1:4])  # a state newer than `now`
