"""Schemas of the JSON that bus messages carry in string fields (`Message.JSON`): what a
process's stream counters, the bridge's safety table and a simulated task's report must look
like, and `to_json`, which every sender of such a field uses. A message that does not match
its schema is refused when it is decoded and counted as bad.

msgspec does both ends: strict types (no "5" for 5, no NaN: a non-finite float is sent as
null), and its Structs cost nothing to define, so every process that imports the bus messages
starts as fast as before (a pydantic model costs ~0.1 s to build)."""

from __future__ import annotations

from typing import Annotated, Any, Optional

import msgspec
import numpy as np

Count = Annotated[int, msgspec.Meta(ge=0)]


def _plain(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise NotImplementedError(f"{type(obj).__name__} cannot go into a JSON report")


_ENCODER = msgspec.json.Encoder(enc_hook=_plain)


def to_json(obj) -> str:
    """Strict JSON of a report: numpy values as plain numbers, a non-finite float as null."""
    return _ENCODER.encode(obj).decode()


class Report(msgspec.Struct):
    """Keys a newer sender adds are let through (msgspec ignores unknown fields)."""


class ReceivedStream(Report):
    """One subscription's figures (modpack.bus.session.StreamStats.summary)."""

    count: Count
    rate_hz: Optional[float]
    age_ms: Optional[float]
    latency_p50_ms: Optional[float]
    latency_p99_ms: Optional[float]
    mean_rate_hz: Optional[float]
    dropped: Count
    decode_errors: Count
    out_of_order: Count = 0  # replayed, reordered or forged sequence numbers (not delivered)


class StreamCounters(Report):
    """ProcessStats.streams: what a process received (per stream) and sent (messages per stream)."""

    received: dict[str, ReceivedStream]
    sent: dict[str, Count]


class CommandStreamReport(Report):
    """One command stream's row of the bridge safety table."""

    state: str
    accepted: Count
    rejected: Count
    clamped: Count
    last_reject: Optional[str]


#: BridgeStatus.report: command stream -> its row
BRIDGE_REPORT = dict[str, CommandStreamReport]


class TaskReport(Report):
    """SimState.task: a simulated task's scenario, success and object poses."""

    task: str
    seed: int
    scenario: dict[str, str]
    success: bool
    objects: dict[str, list[Optional[float]]]


#: any JSON object (a report whose readers look its keys up one by one)
JSON_OBJECT = dict[str, Any]
