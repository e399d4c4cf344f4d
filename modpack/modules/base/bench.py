"""Figures for `modpack bench`: the cost of the pose mapping, and the phone link (TLS
websocket on loopback) at the display rate."""

from __future__ import annotations

import json
import ssl
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np


def bench_mapping(n: int = 20000) -> dict:
    """Microseconds per phone pose through the whole chain (WebXR pose -> base target)."""
    from modpack.modules.base.frames import PhoneGeometry, phone_pose, upright
    from modpack.modules.base.protocol import PoseSample
    from modpack.modules.base.tracker import OperatorTracker

    geometry = PhoneGeometry.make([-0.004, 0.019, -0.055], [90, 0, 180], [0.3, 0.0, 0.0])
    tracker = OperatorTracker(geometry, timeout=1e9)
    samples = []
    for i in range(200):
        p, q = phone_pose(upright(0.01 * i, 0.0, 0.01 * i), geometry)
        samples.append(PoseSample(0.0, i, 0.0, 0.0, p, q, True, None, 1))
    base = np.zeros(3)
    t0 = time.perf_counter()
    for i in range(n):
        tracker.update(0.0, samples[i % 200], base)
    elapsed = time.perf_counter() - t0
    return {"mapping_us_per_pose": round(elapsed / n * 1e6, 2)}


def bench_link(seconds: float = 5.0, rate_hz: float = 60.0) -> dict:
    """Poses at `rate_hz` over a real TLS websocket to the real server on 127.0.0.1: the rate
    the server receives and the round trip of each pose's acknowledgement."""
    from modpack.modules.base.certs import ensure_certificate
    from modpack.modules.base.pairing import Pairing
    from modpack.modules.base.phone_link import PhoneLink
    from modpack.modules.base.protocol import PoseInbox
    from modpack.modules.base.server import PhoneServer
    from modpack.runtime.ports import free_tcp_port

    port = free_tcp_port()
    with tempfile.TemporaryDirectory() as tmp:
        cert = ensure_certificate(Path(tmp), ["127.0.0.1"])
        inbox = PoseInbox()
        server = PhoneServer("127.0.0.1", port, cert, Pairing(None, "benchcode1"), inbox)
        server.start()
        rtts: list[float] = []
        sent: dict[int, float] = {}
        try:
            ctx = ssl.create_default_context(cafile=str(cert.certfile))
            with PhoneLink(f"wss://127.0.0.1:{port}/ws?token=benchcode1", ctx) as ws:
                ws.recv(timeout=5)

                def receive() -> None:
                    try:
                        for text in ws:
                            msg = json.loads(text)
                            if msg.get("type") == "ack" and msg["seq"] in sent:
                                rtts.append(time.perf_counter() - sent.pop(msg["seq"]))
                    except Exception:
                        return

                threading.Thread(target=receive, daemon=True).start()
                period, seq = 1.0 / rate_hz, 0
                start = next_tick = time.perf_counter()
                t_start = time.monotonic()
                while time.perf_counter() - start < seconds:
                    seq += 1
                    sent[seq] = time.perf_counter()
                    ws.send(json.dumps({"type": "pose", "seq": seq, "t": 0.0, "xr_t": 0.0, "p": [0.0, 0.0, 0.0],
                                        "q": [0.0, 0.0, 0.0, 1.0], "drive": True}))
                    next_tick += period
                    time.sleep(max(0.0, next_tick - time.perf_counter()))
                t_end = time.monotonic()
                time.sleep(0.2)
        finally:
            server.stop()
    ms = np.asarray(rtts) * 1e3
    return {"link_rate_hz": round(inbox.rate_between(t_start, t_end), 1), "link_poses": seq,
            "link_rtt_p50_ms": round(float(np.percentile(ms, 50)), 3) if len(ms) else None,
            "link_rtt_p99_ms": round(float(np.percentile(ms, 99)), 3) if len(ms) else None}


def run(progress: Callable[[str], None] = lambda what: None) -> dict:
    """Both figures; `progress(what)` is called as each part starts (the CLI's progress line)."""
    progress("pose mapping, 20000 phone poses")
    mapping = bench_mapping()
    progress("phone link, 5 s of poses at 60 Hz over a TLS websocket")
    return {**mapping, **bench_link()}


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
