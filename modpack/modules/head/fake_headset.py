"""A stand-in for the Vision Pro's Tracking Streamer app, for operator=scripted and the tests.

`FakeHeadset` is a gRPC server built from avp-stream's own protocol modules
(`avp_stream/grpc_msg/handtracking_pb2*.py`), serving `HandTrackingService` as the app does:
- a request with marker 888 (discovery) opens a pose stream: one HandUpdate per tick at
  `rate_hz`, its Head matrix in the app's raw frames (Y-up ARKit; see avp.py), hands at rest;
- a request with marker 999 carries the address of avp-stream's WebRTC server; with
  `receive_video` the fake then does what the app does: connects to it over TCP, takes the
  SDP offer, answers, and receives the video track (frames counted, rate measured).

The head pose comes from a *source*: a callable `now -> 4x4` in avp-stream's frames, e.g.
`ScriptedHead` (a scripted operator whose body follows the robot's base command) or
`RecordedHead` (a Tracking Streamer `tracking.jsonl` replayed) or `FollowedHead` (the expert
operator's head targets, from the bus). The real client
(`headset.py`, or avp-stream's own VisionProStreamer) connects to it over real gRPC.

`run_scripted_headset` is the entry point of the child process the head module starts
with operator=scripted.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import random
import signal
import socket
import threading
import time
from concurrent import futures
from pathlib import Path
from typing import Callable, Optional

import grpc
import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from modpack.modules.head import avp
from modpack.modules.head.mapping import base_pose, headset_pose_for
from modpack.runtime.stats import ArrivalTimes

HeadSource = Callable[[float], Optional[np.ndarray]]

#: Where the scripted operator's head turns about, in the camera frame (m): 8 cm behind
#: and 10 cm below the eyes, roughly the top of the spine.
NECK_PIVOT = np.array([-0.08, 0.0, -0.10])


class FakeHeadsetError(RuntimeError):
    """The fake headset cannot serve (one line)."""


def pick_loopback_address(port: int = avp.TRACKING_PORT) -> str:
    """A loopback address whose `port` is free: a random 127.x.y.z on Linux (the whole /8 is
    loopback there), so parallel runs each get their own; 127.0.0.1 elsewhere."""
    rng = random.Random()
    candidates = [f"127.{rng.randint(1, 254)}.{rng.randint(1, 254)}.{rng.randint(2, 254)}" for _ in range(20)]
    for address in candidates + ["127.0.0.1"]:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((address, port))
                return address
            except OSError:
                continue
    raise FakeHeadsetError(f"no loopback address has TCP port {port} free for the scripted headset")


def _resting_hand(api):
    """A hand at rest: wrist and 27 joints at the identity, as a tracked but idle hand."""
    hand = api.pb2.Hand()
    avp.fill_matrix(hand.wristMatrix, np.eye(4))
    for _ in range(27):
        avp.fill_matrix(hand.skeleton.jointMatrices.add(), np.eye(4))
    return hand


class VideoReceiver:
    """The app's side of avp-stream's video path: TCP signalling, SDP answer, video track."""

    def __init__(self, host: str, port: int, connect_timeout: float = 10.0):
        self.host, self.port = host, port
        self.connect_timeout = connect_timeout
        self.arrivals = ArrivalTimes(512)  # when each video frame was decoded
        self.last_image: np.ndarray | None = None  # BGR, as decoded
        self.state = "connecting"
        self.error = ""
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread = threading.Thread(target=self._run, name="fake-headset-video", daemon=True)
        self._done: asyncio.Event | None = None

    def start(self) -> "VideoReceiver":
        self._thread.start()
        return self

    @property
    def frames(self) -> int:
        return self.arrivals.count

    def rate(self, now: float, window: float = 2.0) -> float:
        return self.arrivals.rate(now, window)

    def stop(self, timeout: float = 1.0) -> None:
        loop, done = self._loop, self._done
        if loop is not None and done is not None and loop.is_running():
            loop.call_soon_threadsafe(done.set)
        self._thread.join(timeout)

    def _run(self) -> None:
        from modpack.modules.head import webrtc_compat

        webrtc_compat.apply()
        try:
            asyncio.run(self._session())
        except Exception as err:  # reported through `state`/`error`, the fake keeps serving poses
            self.state, self.error = "failed", f"{type(err).__name__}: {err}"

    async def _session(self) -> None:
        from aiortc import RTCPeerConnection, RTCSessionDescription

        self._loop = asyncio.get_running_loop()
        self._done = asyncio.Event()
        deadline = time.monotonic() + self.connect_timeout
        while True:  # avp-stream announces the server before it listens: retry, as the app must
            try:
                reader, writer = await asyncio.open_connection(self.host, self.port)
                break
            except OSError:
                if time.monotonic() > deadline or self._done.is_set():
                    raise
                await asyncio.sleep(0.1)
        offer = json.loads(await reader.readline())
        pc = RTCPeerConnection()
        consumers = []

        @pc.on("track")
        def on_track(track) -> None:
            if track.kind == "video":
                consumers.append(asyncio.ensure_future(self._consume(track)))

        await pc.setRemoteDescription(RTCSessionDescription(sdp=offer["sdp"], type=offer["type"]))
        await pc.setLocalDescription(await pc.createAnswer())
        writer.write((json.dumps({"sdp": pc.localDescription.sdp, "type": pc.localDescription.type}) + "\n").encode())
        await writer.drain()
        self.state = "answered"
        try:
            await self._done.wait()
        finally:
            for task in consumers:
                task.cancel()
            await pc.close()
            writer.close()

    async def _consume(self, track) -> None:
        while True:
            frame = await track.recv()
            image = frame.to_ndarray(format="bgr24")
            self.arrivals.add(time.monotonic())
            self.last_image = image
            self.state = "receiving"


class FakeHeadset:
    """A Tracking Streamer stand-in serving head poses from `source` on host:port."""

    def __init__(self, host: str, source: HeadSource, port: int = avp.TRACKING_PORT, rate_hz: float = 90.0,
                 receive_video: bool = False):
        self.host, self.port = host, int(port)
        self.source = source
        self.period = 1.0 / float(rate_hz)
        self.receive_video = receive_video
        self.api = avp.load()
        self._hand = _resting_hand(self.api)
        self._paused = threading.Event()
        self._generation = 0  # bumped by drop_streams(): streams of an older generation end
        self._stopped = threading.Event()
        self.sent = 0
        self.streams_opened = 0
        self.discovery_requests: list[str] = []
        self.metadata_seen: list[tuple] = []
        self.webrtc_info: tuple[str, int] | None = None
        self.video: VideoReceiver | None = None
        self._server: grpc.Server | None = None

    # -- control
    def start(self) -> "FakeHeadset":
        server = grpc.server(futures.ThreadPoolExecutor(max_workers=8, thread_name_prefix="fake-headset"),
                             options=[("grpc.so_reuseport", 0)])
        self.api.pb2_grpc.add_HandTrackingServiceServicer_to_server(_Servicer(self), server)
        try:
            bound = server.add_insecure_port(f"{self.host}:{self.port}")
        except RuntimeError as err:
            raise FakeHeadsetError(f"fake headset: cannot listen on {self.host}:{self.port}: {err}") from None
        if bound == 0:
            raise FakeHeadsetError(f"fake headset: cannot listen on {self.host}:{self.port}")
        self.port = bound
        server.start()
        self._server = server
        return self

    def pause(self) -> None:
        """Keep the streams open but send no pose (the headset lost tracking)."""
        self._paused.set()

    def resume(self) -> None:
        self._paused.clear()

    def drop_streams(self) -> None:
        """End every open stream (the app was closed); clients may reconnect."""
        self._generation += 1

    def stop(self) -> None:
        self._stopped.set()
        if self.video is not None:
            self.video.stop()
        if self._server is not None:
            self._server.stop(grace=0.1).wait(1.0)

    def summary(self, now: float) -> dict:
        video = self.video
        return {"sent": self.sent, "streams": self.streams_opened,
                "video_state": None if video is None else video.state,
                "video_frames": 0 if video is None else video.frames,
                "video_rate_hz": 0.0 if video is None else round(video.rate(now), 1),
                "video_error": "" if video is None else video.error}

    # -- what the servicer calls
    def _update(self, matrix: np.ndarray):
        update = self.api.pb2.HandUpdate()
        avp.fill_matrix(update.Head, avp.raw_from_head(matrix))
        update.left_hand.CopyFrom(self._hand)
        update.right_hand.CopyFrom(self._hand)
        return update

    def _stream(self, context):
        generation = self._generation
        self.streams_opened += 1
        next_tick = time.monotonic()
        while context.is_active() and not self._stopped.is_set() and generation == self._generation:
            now = time.monotonic()
            if now < next_tick:
                time.sleep(next_tick - now)
                continue
            next_tick = max(next_tick + self.period, now - self.period)
            if self._paused.is_set():
                continue
            matrix = self.source(now)
            if matrix is None:
                continue
            self.sent += 1
            yield self._update(matrix)

    def _on_webrtc_info(self, head) -> None:
        host = ".".join(str(int(v)) for v in (head.m01, head.m02, head.m03, head.m10))
        port = int(head.m11)
        self.webrtc_info = (host, port)
        if self.receive_video and head.m21 > 0.5 and (self.video is None or self.video.state == "failed"):
            self.video = VideoReceiver(host, port).start()


class _Servicer:
    """HandTrackingService.StreamHandUpdates, registered through avp-stream's generated code."""

    def __init__(self, headset: FakeHeadset):
        self.headset = headset

    def StreamHandUpdates(self, request, context):  # noqa: N802 (the protocol's name)
        h = self.headset
        h.metadata_seen.append(tuple(context.invocation_metadata()))
        marker = request.Head.m00
        if marker == avp.WEBRTC_INFO_MARKER:
            h._on_webrtc_info(request.Head)
            yield h._update(np.eye(4))  # avp-stream reads one answer, then closes
            return
        if marker == avp.DISCOVERY_MARKER:
            h.discovery_requests.append(".".join(str(int(v)) for v in (request.Head.m01, request.Head.m02,
                                                                        request.Head.m03, request.Head.m10)))
        yield from h._stream(context)


# -- head sources ---------------------------------------------------------------------
class ScriptedHead:
    """The scripted operator's head, in avp-stream's frames.

    The body stands where the robot's base is (`body()` -> x, y, yaw in the odometry frame,
    or None before the first state): an operator the base follows perfectly, so the neck
    shows the head's own motion (a body pose from cmd/base would turn 90 degrees at once at
    each corner of the scripted square walk, before the base has). The head sits on the body as the camera sits on the base at home (T_b_c0) and
    turns about a neck pivot: yaw = A sin(2 pi t / P), pitch = A/2 sin(4 pi t / P), both zero at
    t = 0. The headset's world is the robot's, turned and shifted by T_H_W (it cancels).
    """

    def __init__(self, basis: np.ndarray, T_b_c0: np.ndarray, amplitude: float, period: float,
                 body: Callable[[], Optional[tuple[float, float, float]]] | None = None,
                 T_H_W: np.ndarray | None = None):
        self.B = np.asarray(basis, float)
        self.T_b_c0 = pin.SE3(np.asarray(T_b_c0, float))
        self.amplitude, self.period = float(amplitude), float(period)
        self.body = body
        self.T_H_W = pin.SE3(Rotation.from_euler("z", 0.7).as_matrix(), np.array([1.0, -2.0, 0.2])) \
            if T_H_W is None else pin.SE3(np.asarray(T_H_W, float))
        self.t0: float | None = None

    def head_motion(self, t: float) -> pin.SE3:
        """The head's turn about the neck pivot at time t, in the camera frame at rest."""
        a, p = self.amplitude, self.period
        yaw = a * math.sin(2 * math.pi * t / p)
        pitch = 0.5 * a * math.sin(4 * math.pi * t / p)
        turn = pin.SE3(Rotation.from_euler("ZY", [yaw, pitch]).as_matrix(), np.zeros(3))
        pivot = pin.SE3(np.eye(3), NECK_PIVOT)
        return pivot * turn * pivot.inverse()

    def __call__(self, now: float) -> np.ndarray:
        if self.t0 is None:
            self.t0 = now
        body = self.body() if self.body is not None else None
        T_W_b = base_pose(*body) if body is not None else pin.SE3.Identity()
        T_W_c = T_W_b * self.T_b_c0 * self.head_motion(now - self.t0)
        return headset_pose_for(T_W_c, self.B, self.T_H_W).homogeneous


class FollowedHead:
    """The expert operator's head, in avp-stream's frames: the body stands where the robot's
    base is (as for ScriptedHead) and the head is where the expert wants the head camera,
    `target()` -> 4x4 camera pose in the robot's base frame (None before the expert's first:
    the camera at home, T_b_c0). The head mapping then asks the neck for that camera pose."""

    def __init__(self, basis: np.ndarray, T_b_c0: np.ndarray, body: Callable[[], Optional[tuple[float, float, float]]],
                 target: Callable[[], Optional[np.ndarray]], T_H_W: np.ndarray | None = None):
        self.B = np.asarray(basis, float)
        self.T_b_c0 = pin.SE3(np.asarray(T_b_c0, float))
        self.body, self.target = body, target
        self.T_H_W = pin.SE3(Rotation.from_euler("z", -0.4).as_matrix(), np.array([-0.5, 1.5, 0.1])) \
            if T_H_W is None else pin.SE3(np.asarray(T_H_W, float))

    def __call__(self, now: float) -> np.ndarray:
        body = self.body()
        T_W_b = base_pose(*body) if body is not None else pin.SE3.Identity()
        target = self.target()
        T_b_c = self.T_b_c0 if target is None else pin.SE3(np.asarray(target, float))
        return headset_pose_for(T_W_b * T_b_c, self.B, self.T_H_W).homogeneous


def followed_target(follow, stream: str) -> Callable[[], Optional[np.ndarray]]:
    """The latest PoseTarget on `stream` as a 4x4 matrix (None before the first)."""

    def target() -> Optional[np.ndarray]:
        msg = follow.latest(stream)
        if msg is None:
            return None
        w, x, y, z = (float(v) for v in msg.quaternion)
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
        T[:3, 3] = np.asarray(msg.position, float)
        return T

    return target


class RecordedHead:
    """A Tracking Streamer recording (`tracking.jsonl`: one JSON object per frame with
    `headMatrix`, 16 numbers column-major in the app's raw frames, and `timestamp` in s),
    replayed at its own pace and looped."""

    def __init__(self, path: str | Path):
        path = Path(path).expanduser()
        times, poses = [], []
        try:
            lines = path.read_text().splitlines()
        except OSError as err:
            raise FakeHeadsetError(f"head recording {path}: {err.strerror or err}") from None
        api = avp.load()
        for line in lines:
            line = line.strip()
            if not line:
                continue
            try:
                frame = json.loads(line)
                flat = frame["headMatrix"]
                raw = np.asarray(flat, float).reshape(4, 4).T
                stamp = float(frame.get("timestamp", len(times) / 90.0))
            except (ValueError, KeyError, TypeError):
                continue
            head = np.asarray(api.grpc_utils.rotate_head(api.YUP2ZUP[None] @ raw[None]), float)[0]
            if np.all(np.isfinite(head)):
                times.append(stamp)
                poses.append(head)
        if len(poses) < 2:
            raise FakeHeadsetError(f"head recording {path}: fewer than two frames with a headMatrix")
        self.times = np.asarray(times) - times[0]
        self.poses = poses
        self.duration = float(self.times[-1]) + float(np.median(np.diff(self.times)))
        self.t0: float | None = None

    def __call__(self, now: float) -> np.ndarray:
        if self.t0 is None:
            self.t0 = now
        t = (now - self.t0) % self.duration
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        return self.poses[max(i, 0)]


# -- child process for operator=scripted --------------------------------------------------
# the shared body array: valid flag, base pose (x m, y m, yaw rad, odometry frame), its
# velocity (vx m/s, vy m/s, wz rad/s, base frame) and when it was written (monotonic s)
BODY_FIELDS = ("valid", "x", "y", "yaw", "vx", "vy", "wz", "written")
BODY_EXTRAPOLATION = 0.5  # s, the longest the body is carried on from its last state


def body_now(values, now: float) -> Optional[tuple[float, float, float]]:
    """The scripted body's pose at `now`: the last base state carried on with its velocity. A
    person's head does not wait for the bus: held at the last state, a module whose bus
    thread a loaded host starved sent a head that stood still, then jumped with the base (a
    tracking jump, re-referenced)."""
    valid, x, y, yaw, vx, vy, wz, written = values
    if not valid:
        return None
    dt = min(max(now - written, 0.0), BODY_EXTRAPOLATION)
    c, s = np.cos(yaw), np.sin(yaw)
    return (x + (c * vx - s * vy) * dt, y + (s * vx + c * vy) * dt, yaw + wz * dt)


def run_scripted_headset(spec: dict, body, stats, ready, stop) -> None:
    """Serve a scripted head on spec["host"]:12345 until `stop` (a pipe's reading end) has a
    message or an end, or the parent dies.

    `body` is a shared array (BODY_FIELDS) the head module fills from state/base; `stats`
    a shared array [poses sent, streams, video frames received, video rate Hz].
    """
    # Ctrl-C, or a SIGTERM to the whole group (`timeout`, a service manager), reaches us too:
    # the module stops us, in its teardown
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    parent = os.getppid()

    def body_pose():
        with body.get_lock():
            values = body[:]
        return body_now(values, time.monotonic())

    follow = None
    try:
        if spec.get("recording"):
            source: HeadSource = RecordedHead(spec["recording"])
        elif spec.get("follow"):
            from modpack.bus.follow import Follow
            from modpack.bus.messages import PoseTarget

            stream = spec["follow"]["stream"]
            follow = Follow(spec["follow"]["bus"], "scripted-headset", {stream: PoseTarget})
            source = FollowedHead(spec["basis"], spec["T_b_c0"], body_pose, followed_target(follow, stream))
        else:
            source = ScriptedHead(spec["basis"], spec["T_b_c0"], spec["amplitude"], spec["period"], body_pose)
        headset = FakeHeadset(spec["host"], source, rate_hz=spec["rate_hz"],
                              receive_video=spec["receive_video"]).start()
    except FakeHeadsetError as err:
        ready.put(str(err))
        return
    except Exception as err:  # one line to the module (it reports it), not a traceback on the terminal
        ready.put(f"the scripted headset could not start: {type(err).__name__}: {err}")
        return
    ready.put("")
    try:
        while os.getppid() == parent:
            now = time.monotonic()
            s = headset.summary(now)
            stats[0], stats[1] = float(s["sent"]), float(s["streams"])
            stats[2], stats[3] = float(s["video_frames"]), float(s["video_rate_hz"])
            if stop.poll(0.2):  # told to stop, or the module's end closed
                break
    finally:
        headset.stop()
        if follow is not None:
            follow.close()
