"""The head camera to the headset over avp-stream's own video path (its VisionProStreamer
WebRTC server and track), received by the fake headset the way the app receives it (TCP
signalling, SDP answer, aiortc), headless on this machine: frames arrive, with the right
layout and colours, at the camera's rate, and their latency is measured."""

from __future__ import annotations

import time

import numpy as np
import pytest

from modpack.config import compose
from modpack.modules.head.bench import camera_to_headset, wait_for_frames
from modpack.modules.head.video import VideoError, head_cameras

COLOURS = [(200, 40, 10), (10, 60, 220)]  # RGB of the first and second head camera


def has_non_loopback_ipv4() -> bool:
    """aioice gathers no loopback candidates: WebRTC needs one other interface (any, offline)."""
    try:
        import ifaddr  # aioice's own dependency

        return any(ip.is_IPv4 and not ip.ip.startswith("127.") for a in ifaddr.get_adapters() for ip in a.ips)
    except Exception:
        return True


def test_head_cameras_come_from_the_robot_config():
    arx5 = compose(["robot=arx5", "modules=[head]"])
    rby1m = compose(["robot=rby1m", "modules=[head]"])
    assert head_cameras(arx5.robot, arx5.modules.head) == ["head"]
    assert head_cameras(rby1m.robot, rby1m.modules.head) == ["head_left", "head_right"]
    bad = compose(["robot=arx5", "modules=[head]", "modules.head.video_cameras=[head,nose]"])
    with pytest.raises(VideoError, match="nose not among"):
        head_cameras(bad.robot, bad.modules.head)
    three = compose(["robot=rby1m", "modules=[head]", "modules.head.video_cameras=[head_left,head_right,left_wrist]"])
    with pytest.raises(VideoError, match="one or two cameras"):
        head_cameras(three.robot, three.modules.head)


@pytest.mark.slow
@pytest.mark.skipif(not has_non_loopback_ipv4(), reason="WebRTC (aioice) needs a non-loopback interface")
@pytest.mark.parametrize("robot", ["arx5", "rby1m"])
def test_head_camera_reaches_the_headset_over_webrtc(robot, port):
    cfg = compose([f"robot={robot}", "modules=[head]"])
    cameras = head_cameras(cfg.robot, cfg.modules.head)
    width, height = cfg.robot.cameras[cameras[0]].width, cfg.robot.cameras[cameras[0]].height
    images = [np.full((height, width, 3), colour, np.uint8) for colour in COLOURS[: len(cameras)]]
    with camera_to_headset(cfg, port, images) as (video, fake):  # the follower's cameras at 30 Hz
        wait_for_frames(fake, 60, 40.0)
        assert fake.video is not None, f"the headset was never told where the video is ({video.summary(time.monotonic())})"
        assert fake.video.frames >= 60, (fake.video.state, fake.video.error, video.summary(time.monotonic()))
        assert fake.webrtc_info[1] == video.port
        received_frames = fake.video.frames  # before the sender's count: frames go on arriving
        now = time.monotonic()
        sent = video.summary(now)
        received = fake.video.last_image
        assert received.shape == (height, width * len(cameras), 3)  # rby1m: side by side, left first
        for i, colour in enumerate(COLOURS[: len(cameras)]):
            half = received[:, i * width:(i + 1) * width].reshape(-1, 3).mean(axis=0)
            np.testing.assert_allclose(half, colour[::-1], atol=25)  # BGR on the wire; lossy codec
        # every frame received was handed over: a camera frame, or a blank while a camera had none
        assert sent["frames_sent"] + sent["no_frame"] >= received_frames, sent
        # avp-stream paces at the camera's 30 Hz: the video flows and is not starved (an order
        # of magnitude; `modpack bench` has the figures, which a loaded machine misses)
        assert sent["rate_hz"] > 3, sent
        assert fake.video.rate(now) > 3, sent
        assert sent["latency_p50_ms"] is not None and 0 < sent["latency_p50_ms"] < 2000, sent  # measured, and live
        assert sent["stereo"] == (len(cameras) == 2)
