"""The Vision Pro client: head poses from the Tracking Streamer app over gRPC.

Built on avp-stream's own protocol modules (`avp_stream.grpc_msg`) and frame conversion
(see `avp.py`), speaking to the app exactly as `VisionProStreamer.stream()` does: one
`StreamHandUpdates` call opened with a discovery request (marker 888, this machine's IPv4
and the library version), then one HandUpdate per tracking frame. Unlike
`VisionProStreamer`, it reconnects for as long as it runs, never blocks its caller, can be
stopped, and stamps every pose on arrival so rate and age are known.

A pose that is not finite or not a rotation is dropped and counted. A tracking jump (the head
faster than `jumps` allows) is counted; the poses after a jump or a reconnect carry a new
`epoch` (the headset's world origin may have moved), and the head module references afresh.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Callable, Optional

import grpc
import numpy as np

from modpack.modules.head import avp
from modpack.modules.head.head_jump import HeadJumps
from modpack.runtime.stats import ArrivalTimes


@dataclass
class HeadPose:
    matrix: np.ndarray  # 4x4 head pose T_H_h in avp-stream's frames (Z-up world; x right, y forward, z up)
    arrival: float  # s, monotonic time the pose arrived
    seq: int  # 1, 2, ... counted by this client
    epoch: int = 0  # streams opened plus tracking jumps (head_jump.py) before this pose: a new one asks for a new reference


def valid_pose(matrix: np.ndarray) -> bool:
    """Finite, and its rotation block a proper rotation (to 1e-3)."""
    if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
        return False
    R = matrix[:3, :3]
    return bool(np.allclose(R @ R.T, np.eye(3), atol=1e-3) and abs(np.linalg.det(R) - 1.0) < 1e-3)


def discovery_request(ip: str):
    """The first request of a pose stream, as avp-stream sends it."""
    api = avp.load()
    request = api.pb2.HandUpdate()
    request.Head.m00 = avp.DISCOVERY_MARKER
    parts = avp.local_ip_towards(ip).split(".")
    if len(parts) == 4 and all(p.isdigit() for p in parts):
        request.Head.m01, request.Head.m02, request.Head.m03, request.Head.m10 = (float(p) for p in parts)
    request.Head.m30 = float(api.version_code)
    return request


class HeadsetClient:
    """Streams head poses from `ip:port` in a background thread; `latest()` never blocks."""

    WINDOW = 2048  # arrivals kept for the rate and gap figures

    def __init__(self, ip: str, port: int = avp.TRACKING_PORT, reconnect_interval: float = 0.5,
                 metadata: Optional[Callable[[], list[tuple[str, str]]]] = None, jumps: Optional[HeadJumps] = None):
        self.ip = ip
        self.port = int(port)
        self.reconnect_interval = float(reconnect_interval)
        self.metadata = metadata
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._latest: HeadPose | None = None
        self.arrivals = ArrivalTimes(self.WINDOW)
        self._thread: threading.Thread | None = None
        self._channel: grpc.Channel | None = None
        self._call = None
        self.rejected = 0
        self.jumps = jumps
        self.connects = 0
        self.state = "connecting"
        self.last_error = ""

    # -- life cycle
    def start(self) -> "HeadsetClient":
        avp.load()  # import here (signals kept), not on the stream thread
        self._thread = threading.Thread(target=self._run, name="headset-client", daemon=True)
        self._thread.start()
        return self

    def close(self, timeout: float = 2.0) -> None:
        self._stop.set()
        call, channel = self._call, self._channel
        if call is not None:
            call.cancel()
        if channel is not None:
            channel.close()
        if self._thread is not None:
            self._thread.join(timeout)

    # -- data
    def latest(self) -> HeadPose | None:
        with self._lock:
            return self._latest

    @property
    def count(self) -> int:
        """Poses accepted since the start."""
        return self.arrivals.count

    def rate(self, now: float, window: float = 1.0) -> float:
        """Poses per second over the last `window` seconds."""
        return self.arrivals.rate(now, window)

    def age(self, now: float) -> float | None:
        return self.arrivals.age(now)

    def summary(self, now: float) -> dict:
        age = self.age(now)
        gaps = self.arrivals.gaps_ms()
        mean = self.arrivals.mean_rate()
        return {"state": self.state, "address": f"{self.ip}:{self.port}", "poses": self.count,
                "rate_hz": round(self.rate(now), 1), "mean_rate_hz": None if mean is None else round(mean, 1),
                "age_ms": None if age is None else round(age * 1e3, 1),
                "gap_p50_ms": None if gaps is None else round(gaps[0], 2),
                "gap_max_ms": None if gaps is None else round(gaps[1], 1),
                "rejected": self.rejected, "jumps": 0 if self.jumps is None else self.jumps.count,
                "connects": self.connects, "last_error": self.last_error}

    # -- the stream thread
    def _run(self) -> None:
        api = avp.load()
        while not self._stop.is_set():
            channel = grpc.insecure_channel(f"{self.ip}:{self.port}")
            self._channel = channel
            try:
                grpc.channel_ready_future(channel).result(timeout=max(1.0, self.reconnect_interval))
                if self._stop.is_set():
                    break
                stub = api.pb2_grpc.HandTrackingServiceStub(channel)
                metadata = self.metadata() if self.metadata is not None else None
                self._call = stub.StreamHandUpdates(discovery_request(self.ip), metadata=metadata or None)
                self.connects += 1
                if self.jumps is not None:
                    self.jumps.forget()
                self.state = "streaming"
                for update in self._call:
                    self._on_update(update)
                self.last_error = "the headset ended the stream"
            except grpc.FutureTimeoutError:
                self.last_error = f"no answer from {self.ip}:{self.port}"
            except grpc.RpcError as err:
                if self._stop.is_set():
                    break
                self.last_error = f"{err.code().name}: {err.details() or ''}".strip(": ")
            except Exception as err:  # closed under us by close(), or anything else: never let the thread die
                if self._stop.is_set():
                    break
                self.last_error = f"{type(err).__name__}: {err}"
            finally:
                self._call = None
                channel.close()
            self.state = "connecting"
            self._stop.wait(self.reconnect_interval)
        self.state = "closed"

    def _on_update(self, update) -> None:
        now = time.monotonic()
        if update.Head.m00 == avp.BENCHMARK_MARKER:
            return
        matrix = avp.head_from_raw(update.Head)
        if not valid_pose(matrix):
            self.rejected += 1
            return
        epoch = self.connects
        if self.jumps is not None:
            self.jumps.jumped(matrix, now)
            epoch += self.jumps.count
        with self._lock:
            self._latest = HeadPose(matrix, now, self.count + 1, epoch)
            self.arrivals.add(now)
