"""modpack's pub/sub bus over eclipse-zenoh. Nothing outside modpack.bus imports zenoh.

One `Bus` per process: it opens a zenoh peer session on loopback with multicast scouting
off and explicit endpoints, declares the process's liveliness token, and hands out typed
publishers and subscribers on `<namespace>/<robot>/<stream>`.
"""

from __future__ import annotations

import json
import re
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Generic, Iterable, Optional, TypeVar

import numpy as np
import zenoh

from modpack.bus import codec
from modpack.bus.codec import DecodeError, Message
from modpack.bus.keys import ALIVE_PREFIX
from modpack.runtime.stats import ArrivalTimes

M = TypeVar("M", bound=Message)


class BusError(RuntimeError):
    """The bus could not be opened or used (one line for the user)."""


@dataclass
class BusSettings:
    """What a process needs to join the bus (a plain copy of the `bus` config group)."""

    namespace: str = "modpack"
    robot: str = "robot"
    mode: str = "peer"
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    connect: list[str] = field(default_factory=list)
    shared_memory: bool = True
    shm_pool_mb: int = 64
    shm_threshold: int = 65536
    tls: Optional[dict] = None  # {"ca", "cert", "key"}: mutual TLS on every link (bus/security.py)
    commanders: list[str] = field(default_factory=list)  # certificate names allowed to put cmd/* here

    @classmethod
    def from_config(cls, bus_cfg, robot: str, listen: Optional[Iterable[str]] = None,
                    connect: Optional[Iterable[str]] = None) -> "BusSettings":
        return cls(
            namespace=bus_cfg.namespace,
            robot=robot,
            mode=bus_cfg.mode,
            listen=list(bus_cfg.listen if listen is None else listen),
            connect=list(bus_cfg.connect if connect is None else connect),
            shared_memory=bool(bus_cfg.shared_memory),
            shm_pool_mb=int(bus_cfg.shm_pool_mb),
            shm_threshold=int(bus_cfg.shm_threshold),
            tls=_tls_files(bus_cfg.get("tls")),
            commanders=list(bus_cfg.get("commanders") or []),
        )

    @property
    def local_endpoint(self) -> str:
        """Where a child process of this machine listens: loopback, a free port, TLS on a TLS bus
        (so that no link of the bus skips the certificates)."""
        return "tls/127.0.0.1:0" if self.tls else "tcp/127.0.0.1:0"


def _tls_files(tls) -> Optional[dict]:
    """{"ca", "cert", "key"} when the bus.tls files are set, else None (plain tcp)."""
    if tls is None or not tls.get("cert"):
        return None
    return {k: str(tls[k]) for k in ("ca", "cert", "key")}


def zenoh_config(settings: BusSettings) -> "zenoh.Config":
    """A zenoh config with explicit endpoints and no multicast (nothing leaves the machine unasked)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(settings.mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if settings.mode == "peer":
        conf.insert_json5("listen/endpoints", json.dumps(settings.listen))
    conf.insert_json5("connect/endpoints", json.dumps(settings.connect))
    conf.insert_json5("transport/shared_memory/enabled", json.dumps(settings.shared_memory))
    if settings.tls:
        from modpack.bus import security

        conf.insert_json5("transport/link/tls", json.dumps(security.tls_settings(**settings.tls)))
        if settings.commanders:
            # this machine's own processes forward commands to one another: its name is a commander too
            own = security.common_name(settings.tls["cert"])
            acl = security.access_control(settings.namespace, settings.robot, [*settings.commanders, own])
            conf.insert_json5("access_control", json.dumps(acl))
    return conf


def open_error_line(settings: BusSettings, zenoh_text: str) -> str:
    """The one line for a session zenoh would not open. A listen endpoint another process holds
    (a second bridge or teleop on this machine) names the endpoint and the setting to change;
    anything else keeps zenoh's first line, without its Rust source locations."""
    taken = re.search(r"listener bound to (\S+?):?\s*\[[^\]]*Address already in use", zenoh_text)
    if taken:
        endpoint = taken.group(1).rstrip(":")
        host, _, port = endpoint.rpartition(":")
        other = f"{host}:{int(port) + 1}" if port.isdigit() else f"{host}:7448"
        return (f"bus: {endpoint} is taken (another modpack teleop, record or bridge on this machine?): "
                f"stop it, or listen elsewhere with bus.listen=[{other}] (port 0 picks a free one)")
    first = re.sub(r" at /\S+\.rs:\d+\.?", "", zenoh_text.splitlines()[0])
    return f"bus: cannot open a zenoh session on {settings.listen} / {settings.connect}: {first}"


class StreamStats:
    """Counters of one subscription: messages, rate, latency, sequence gaps, bad messages.

    Sequence numbers are followed per sender (`Message.source`): a message whose number is not
    above its sender's last one (replayed, reordered) or jumps past MAX_GAP (no real loss is that
    large: a forged number) is counted as out of order, is not counted as loss, and is not
    followed."""

    WINDOW = 4096
    MAX_GAP = 100_000  # messages; more than 3 minutes of a 500 Hz stream
    MAX_SOURCES = 64  # senders followed at once (the oldest is forgotten)

    def __init__(self) -> None:
        self.dropped = 0
        self.decode_errors = 0
        self.out_of_order = 0
        self.last_decode_error = ""  # why the latest bad message was refused
        self.last_seq: Optional[int] = None  # of the latest message taken, whoever sent it
        self._seq_by_source: dict[str, int] = {}
        self.latencies: deque[float] = deque(maxlen=self.WINDOW)
        self.arrivals = ArrivalTimes(self.WINDOW)

    @property
    def count(self) -> int:
        return self.arrivals.count

    def in_order(self, msg: Message) -> bool:
        """Whether `msg` follows its sender's previous message (see the class docstring)."""
        last = self._seq_by_source.get(msg.source)
        return last is None or 0 < msg.seq - last <= self.MAX_GAP + 1

    def record(self, msg: Message, now: float) -> bool:
        """Count `msg`; False (and counted as out of order) when it is not in order."""
        if not self.in_order(msg):
            self.out_of_order += 1
            return False
        last = self._seq_by_source.pop(msg.source, None)
        if last is not None:
            self.dropped += msg.seq - last - 1
        elif len(self._seq_by_source) >= self.MAX_SOURCES:
            self._seq_by_source.pop(next(iter(self._seq_by_source)))
        self._seq_by_source[msg.source] = self.last_seq = msg.seq
        self.arrivals.add(now)
        if msg.stamp > 0:
            self.latencies.append(now - msg.stamp)
        return True

    def rate(self, now: float, window: float = 1.0) -> float:
        """Messages per second over the last `window` seconds."""
        return self.arrivals.rate(now, window)

    def age(self, now: float) -> Optional[float]:
        """Seconds since the last message arrived (0 if it arrived after `now` was read)."""
        return self.arrivals.age(now)

    def summary(self, now: float) -> dict:
        snapshot = tuple(self.latencies)
        lat = np.asarray(snapshot) * 1e3 if snapshot else None
        age = self.age(now)
        mean = self.arrivals.mean_rate()
        return {
            "count": self.count,
            "rate_hz": round(self.rate(now), 2),
            "age_ms": None if age is None else round(age * 1e3, 2),
            "latency_p50_ms": None if lat is None else round(float(np.percentile(lat, 50)), 4),
            "latency_p99_ms": None if lat is None else round(float(np.percentile(lat, 99)), 4),
            "mean_rate_hz": None if mean is None else round(mean, 2),
            "dropped": self.dropped,
            "decode_errors": self.decode_errors,
            "out_of_order": self.out_of_order,
        }


class Publisher(Generic[M]):
    """Publishes one message type on one stream; fills in `seq` and `stamp`."""

    def __init__(self, bus: "Bus", stream: str, msg_type: type[M]):
        self._bus = bus
        self.stream = stream
        self.msg_type = msg_type
        self.key = bus.key(stream)
        self._pub = bus._session.declare_publisher(self.key, congestion_control=zenoh.CongestionControl.DROP)
        self.seq = 0
        # Set up now what the first message would otherwise pay for (it would show as a
        # latency spike on the stream): the codec, and the shared-memory pool for frames.
        codec.prepare(msg_type)
        if msg_type.LARGE and bus.settings.shared_memory:
            bus._shm()

    def put(self, msg: M, stamp: Optional[float] = None) -> M:
        if type(msg) is not self.msg_type:
            raise TypeError(f"stream {self.stream} carries {self.msg_type.__name__}, not {type(msg).__name__}")
        self.seq += 1
        msg.seq = self.seq
        parts = codec.encode_parts(msg)
        # Stamped when handed to the bus, after the body is encoded, so a stream's latency is the
        # bus's (as a bare zenoh user stamps right before put), not the publisher's encoding.
        msg.stamp = time.monotonic() if stamp is None else stamp
        parts[0] = codec.header(msg)
        size = codec.encoded_size(parts)
        if self._bus.settings.shared_memory and size >= self._bus.settings.shm_threshold:
            self._pub.put(self._bus._shm_payload(parts, size), attachment=self._bus.source_id)
        else:
            self._pub.put(b"".join(parts), attachment=self._bus.source_id)
        return msg

    def close(self) -> None:
        self._pub.undeclare()


class Subscriber(Generic[M]):
    """Receives one message type on one stream; keeps the latest message and its stats.

    `callback`, if given, runs on zenoh's thread for each message: keep it short. A message out
    of order for its sender (StreamStats) is counted and dropped, unless `out_of_order=True`
    hands it on too (the bridge, which refuses it itself and counts it in its safety table).
    """

    def __init__(self, bus: "Bus", stream: str, msg_type: type[M], callback: Optional[Callable[[M], None]] = None,
                 out_of_order: bool = False):
        self.stream = stream
        self.msg_type = msg_type
        self.hand_on_out_of_order = out_of_order
        self.stats = StreamStats()
        self.latest: Optional[M] = None
        self._callback = callback
        self._lock = threading.Lock()
        codec.prepare(msg_type)
        self._sub = bus._session.declare_subscriber(bus.key(stream), self._on_sample)

    def _on_sample(self, sample) -> None:
        now = time.monotonic()
        try:
            msg = codec.decode(self.msg_type, sample.payload.to_bytes())
        except DecodeError as err:
            self.stats.decode_errors += 1
            self.stats.last_decode_error = str(err)
            return
        attachment = sample.attachment
        if attachment is not None:
            msg.source = attachment.to_bytes().decode(errors="replace")
        with self._lock:
            taken = self.stats.record(msg, now)
            if taken:
                previous, self.latest = self.latest, msg
        if not taken:
            if self.hand_on_out_of_order and self._callback is not None:
                self._callback(msg)
            return
        if self._callback is not None:
            self._callback(msg)
        # The previous message (a frame holds its 0.9 MB buffer) is released only now, after
        # the callback, so freeing it never delays the delivery of this one.
        del previous

    def age(self, now: Optional[float] = None) -> Optional[float]:
        """Seconds since the latest message was sent (by its stamp); None before the first."""
        msg = self.latest
        if msg is None:
            return None
        return (time.monotonic() if now is None else now) - msg.stamp

    def close(self) -> None:
        self._sub.undeclare()


class Bus:
    """One process's connection to the bus."""

    def __init__(self, settings: BusSettings, process: str):
        self.settings = settings
        self.process = process
        try:
            self._session = zenoh.open(zenoh_config(settings))
        except Exception as err:  # zenoh raises ZError with a long message
            raise BusError(open_error_line(settings, str(err).strip() or type(err).__name__)) from None
        self._shm_provider = None
        self._subscribers: list[Subscriber] = []
        self._publishers: list[Publisher] = []
        self._watchers: list = []
        self._token = self._session.liveliness().declare_token(self.key(f"{ALIVE_PREFIX}/{process}"))
        #: sent with every message (the zenoh attachment): a receiver tells one sender from another
        self.source_id = f"{process}@{self._session.info.zid()}".encode()

    # -- naming
    def key(self, stream: str) -> str:
        return f"{self.settings.namespace}/{self.settings.robot}/{stream}"

    # -- pub/sub
    def publisher(self, stream: str, msg_type: type[M]) -> Publisher[M]:
        pub = Publisher(self, stream, msg_type)
        self._publishers.append(pub)
        return pub

    def subscribe(self, stream: str, msg_type: type[M], callback: Optional[Callable[[M], None]] = None,
                  out_of_order: bool = False) -> Subscriber[M]:
        sub = Subscriber(self, stream, msg_type, callback, out_of_order)
        self._subscribers.append(sub)
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        """Stop receiving `sub`'s stream (a subscription needed only for a while)."""
        sub.close()
        if sub in self._subscribers:
            self._subscribers.remove(sub)

    def subscriptions(self) -> list[Subscriber]:
        return list(self._subscribers)

    def publications(self) -> list[Publisher]:
        return list(self._publishers)

    # -- liveliness
    def watch_processes(self, on_change: Callable[[str, bool], None]) -> None:
        """Call on_change(process, alive) when a process's liveliness token appears or vanishes."""
        prefix = self.key(ALIVE_PREFIX) + "/"

        def handler(sample) -> None:
            name = str(sample.key_expr)[len(prefix):]
            on_change(name, sample.kind == zenoh.SampleKind.PUT)

        self._watchers.append(
            self._session.liveliness().declare_subscriber(prefix + "*", handler, history=True)
        )

    def alive_processes(self, timeout: float = 1.0) -> set[str]:
        prefix = self.key(ALIVE_PREFIX) + "/"
        names = set()
        for reply in self._session.liveliness().get(prefix + "*", timeout=timeout):
            if reply.ok is not None:
                names.add(str(reply.ok.key_expr)[len(prefix):])
        return names

    # -- shared memory
    def _shm(self):
        """This process's shared-memory pool, created on first need."""
        if self._shm_provider is None:
            from zenoh import shm

            self._shm_provider = shm.ShmProvider.default_backend(self.settings.shm_pool_mb * 1024 * 1024)
        return self._shm_provider

    def _shm_payload(self, parts: list, size: int):
        from zenoh import shm

        buf = self._shm().alloc(size, shm.BlockOn(shm.GarbageCollect()))
        buf[0:size] = b"".join(parts)  # the SHM buffer takes bytes only, so one join, one copy in
        return zenoh.ZBytes(buf)

    def close(self) -> None:
        for item in self._watchers + self._subscribers + self._publishers:
            try:
                (item.undeclare if hasattr(item, "undeclare") else item.close)()
            except Exception:
                pass
        try:
            self._token.undeclare()
        finally:
            self._session.close()

    def __enter__(self) -> "Bus":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
