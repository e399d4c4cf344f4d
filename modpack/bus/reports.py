"""Schemas of the JSON that bus messages carry in string fields (`Message.JSON`): what a
process's stream counters, the bridge's safety table and a simulated task's report must look
like. A message that does not match is refused when it is decoded and counted as bad."""

from __future__ import annotations

from typing import Any, Optional

from pydantic import BaseModel, ConfigDict, NonNegativeInt


class Report(BaseModel):
    """Strict types (no "5" for 5); keys a newer sender adds are let through."""

    model_config = ConfigDict(strict=True, extra="allow")


class ReceivedStream(Report):
    """One subscription's figures (modpack.bus.session.StreamStats.summary)."""

    count: NonNegativeInt
    rate_hz: float
    age_ms: Optional[float]
    latency_p50_ms: Optional[float]
    latency_p99_ms: Optional[float]
    mean_rate_hz: Optional[float]
    dropped: NonNegativeInt
    decode_errors: NonNegativeInt


class StreamCounters(Report):
    """ProcessStats.streams: what a process received (per stream) and sent (messages per stream)."""

    received: dict[str, ReceivedStream]
    sent: dict[str, NonNegativeInt]


class CommandStreamReport(Report):
    """One command stream's row of the bridge safety table."""

    state: str
    accepted: NonNegativeInt
    rejected: NonNegativeInt
    clamped: NonNegativeInt
    last_reject: Optional[str]


#: BridgeStatus.report: command stream -> its row
BRIDGE_REPORT = dict[str, CommandStreamReport]


class TaskReport(Report):
    """SimState.task: a simulated task's scenario, success and object poses."""

    task: str
    seed: int
    scenario: dict[str, str]
    success: bool
    objects: dict[str, list[float]]


#: any JSON object (a report whose readers look its keys up one by one)
JSON_OBJECT = dict[str, Any]
