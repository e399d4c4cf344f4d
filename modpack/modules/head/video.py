"""The head camera, streamed back to the headset through avp-stream's video path.

avp-stream's `VisionProStreamer` owns the path: `configure_video` + `start_webrtc` start a
TCP signalling server (default port 9999), tell the app where it is (a gRPC request with
marker 999 to the headset), send an SDP offer to the app when it connects, and feed an
aiortc video track that asks for a frame at the configured rate (its own media clock) and
passes it through `register_frame_callback`'s function before encoding.

Here the callback returns the newest `camera/<name>` frame from the bus (two cameras:
side-by-side stereo, avp-stream's stereo layout), converted RGB -> BGR, and measures its
latency: capture stamp (the follower's) to the moment the frame is handed to the WebRTC
encoder. The track is paced by avp-stream's clock at the camera's rate, so a frame can
wait up to one frame period for its turn; a frame sent twice (no newer one yet) is
counted as a repeat.

`_VideoStreamer` subclasses VisionProStreamer only to leave out what the head module does
itself: the pose stream (`_start_hand_tracking`, whose constructor blocks until a first
pose and never reconnects; `headset.py` streams poses instead) and printing (`_log` goes
to a log kept for the status).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from modpack.bus import keys
from modpack.bus.messages import CameraFrame
from modpack.modules.head import avp, webrtc_compat
from modpack.runtime.ports import free_tcp_port
from modpack.runtime.stats import ArrivalTimes, p50_p99_max_ms


class VideoError(RuntimeError):
    """The video path cannot start (one line)."""


def head_cameras(robot_cfg, head_cfg) -> list[str]:
    """`head.video_cameras`, or the robot's cameras mounted on its head group (config order)."""
    chosen = head_cfg.get("video_cameras")
    if chosen:
        missing = [c for c in chosen if c not in robot_cfg.cameras]
        if missing:
            raise VideoError(f"modules.head.video_cameras: {', '.join(missing)} not among the robot's cameras "
                             f"({', '.join(robot_cfg.cameras)})")
        names = list(chosen)
    else:
        names = [n for n, c in robot_cfg.cameras.items() if c.mount == robot_cfg.head_group]
    if len(names) > 2:
        raise VideoError(f"the headset shows one or two cameras (stereo), not {len(names)}: set modules.head.video_cameras")
    sizes = {(robot_cfg.cameras[n].width, robot_cfg.cameras[n].height) for n in names}
    if len(sizes) > 1:
        raise VideoError(f"stereo cameras {', '.join(names)} differ in size")
    return names


def _streamer_class():
    api = avp.load()

    class _VideoStreamer(api.streamer.VisionProStreamer):
        def __init__(self, *args, log: deque, **kwargs):
            self._modpack_log = log
            super().__init__(*args, **kwargs)

        def _start_hand_tracking(self):  # the head module's HeadsetClient streams the poses
            return None

        def _log(self, message, force=False):
            self._modpack_log.append((time.monotonic(), str(message)))

    return _VideoStreamer


@dataclass
class _Latest:
    capture_stamp: float
    image: np.ndarray


class HeadVideo:
    """Bus camera frames -> avp-stream WebRTC -> headset; latency and rate measured."""

    WINDOW = 1024

    def __init__(self, bus, robot_cfg, head_cfg, headset_ip: str, port: int):
        self.bus = bus
        self.cameras = head_cameras(robot_cfg, head_cfg)
        if not self.cameras:
            raise VideoError(f"robot {robot_cfg.name} has no camera on its head group {robot_cfg.head_group}")
        cams = [robot_cfg.cameras[n] for n in self.cameras]
        self.width, self.height = int(cams[0].width), int(cams[0].height)
        self.stereo = len(self.cameras) == 2
        self.fps = int(round(min(float(c.rate_hz) for c in cams)))
        self.headset_ip = headset_ip
        self.port = free_tcp_port("0.0.0.0") if int(port) == 0 else int(port)
        self.log: deque = deque(maxlen=200)
        self._lock = threading.Lock()
        self._latest: dict[str, _Latest] = {}
        self._latencies: deque[float] = deque(maxlen=self.WINDOW)
        self.sends = ArrivalTimes(self.WINDOW)  # when each frame went to the encoder
        self._last_sent_stamp: float | None = None
        self.repeats = 0
        self.no_frame = 0
        self.started = False
        self.error = ""
        self.streamer = None
        self._starter: threading.Thread | None = None

    # -- life cycle
    def start(self) -> "HeadVideo":
        webrtc_compat.apply()
        for name in self.cameras:
            self.bus.subscribe(keys.camera_stream(name), CameraFrame, self._camera_callback(name))
        self.streamer = _streamer_class()(ip=self.headset_ip, record=False, log=self.log)
        size = f"{self.width * (2 if self.stereo else 1)}x{self.height}"
        self.streamer.configure_video(device=None, size=size, fps=self.fps, stereo=self.stereo)
        self.streamer.register_frame_callback(self._frame_for_headset)
        # start_webrtc announces the server to the headset over gRPC (up to 3 s when it is
        # not there) and then starts listening: off the control loop.
        self._starter = threading.Thread(target=self._start_webrtc, name="head-video-start", daemon=True)
        self._starter.start()
        return self

    def _start_webrtc(self) -> None:
        try:
            self.streamer.start_webrtc(port=self.port)
            self.started = True
        except Exception as err:  # shown on the dashboard; poses and the neck go on without video
            self.error = f"{type(err).__name__}: {err}"

    def announce(self) -> None:
        """Tell the headset again where the video server is (after it reconnected)."""
        if not self.started or self.streamer is None or self.streamer.webrtc_info is None:
            return
        info = self.streamer.webrtc_info
        threading.Thread(target=self.streamer._send_webrtc_info_via_grpc, args=(info["host"], info["port"]),
                         kwargs={"stereo_video": self.stereo, "video_enabled": True},
                         name="head-video-announce", daemon=True).start()

    def metadata(self) -> list[tuple[str, str]]:
        """`webrtc-info` metadata for a pose stream, in avp-stream's format (host octets | port)."""
        if not self.started or self.streamer is None or self.streamer.webrtc_info is None:
            return []
        info = self.streamer.webrtc_info
        parts = info["host"].split(".")
        if len(parts) != 4:
            return []
        return [("webrtc-info", "|".join(str(float(p)) for p in parts) + f"|{float(info['port'])}")]

    def stop(self) -> None:
        if self.streamer is not None:
            try:
                self.streamer.cleanup()
            except Exception as err:
                self.error = f"cleanup: {err}"

    # -- frames
    def _camera_callback(self, name: str):
        def on_frame(msg: CameraFrame) -> None:
            with self._lock:
                self._latest[name] = _Latest(float(msg.capture_stamp), msg.image)

        return on_frame

    def _frame_for_headset(self, blank: np.ndarray) -> np.ndarray:
        """avp-stream's frame callback (WebRTC thread): the newest frame, BGR, latency noted."""
        with self._lock:
            frames = [self._latest.get(name) for name in self.cameras]
        if any(f is None for f in frames):
            self.no_frame += 1
            return blank
        images = [f.image for f in frames]
        image = np.concatenate(images, axis=1) if self.stereo else images[0]
        if image.shape[:2] != blank.shape[:2]:
            self.no_frame += 1
            return blank
        stamp = min(f.capture_stamp for f in frames)
        bgr = np.ascontiguousarray(image[..., ::-1])
        now = time.monotonic()
        with self._lock:
            if stamp == self._last_sent_stamp:
                self.repeats += 1
            self._last_sent_stamp = stamp
            self.sends.add(now)
            self._latencies.append(now - stamp)
        return bgr

    # -- figures
    @property
    def frames_sent(self) -> int:
        return self.sends.count

    def rate(self, now: float, window: float = 2.0) -> float:
        """Frames per second handed to the encoder over the last `window` seconds."""
        return self.sends.rate(now, window)

    def latency_ms(self) -> tuple[float, float, float] | None:
        """p50, p99, max of capture -> handed to the encoder (ms) over the kept window."""
        with self._lock:
            latencies = tuple(self._latencies)
        return p50_p99_max_ms(latencies)

    def summary(self, now: float) -> dict:
        lat = self.latency_ms()
        rate = self.rate(now)
        if self.error:
            state = "failed"
        elif not self.started:
            state = "starting"
        elif rate > 0:
            state = "streaming"
        else:
            state = "waiting for headset"
        return {"state": state, "port": self.port, "cameras": self.cameras, "stereo": self.stereo,
                "fps": self.fps, "frames_sent": self.frames_sent, "rate_hz": round(rate, 1),
                "latency_p50_ms": None if lat is None else round(lat[0], 1),
                "latency_p99_ms": None if lat is None else round(lat[1], 1),
                "latency_max_ms": None if lat is None else round(lat[2], 1),
                "repeats": self.repeats, "no_frame": self.no_frame, "error": self.error}
