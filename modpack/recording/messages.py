"""The recorder's own bus messages: episode control in, episode events to the writers, status out.

`record/control` takes commands from anyone on the bus (the terminal's keys, a foot pedal, a
button on another device): start, stop (with outcome success or failure), discard, quit.
"""

from __future__ import annotations

from typing import Any, Optional

from modpack.bus.codec import Message, message
from modpack.bus.reports import Count, Report


class WrittenStream(Report):
    """One stream's figures in a writer's report."""

    rows: Count  # rows received this episode (written + buffered)
    written: Count
    gaps: Count
    stalled: bool
    stalls: Count
    rate_hz: Optional[float]


class WriterReport(Report):
    """WriterStatus.report."""

    writer: str
    episode: Optional[str]
    state: str
    error: Optional[str]
    closed: list[str]
    streams: dict[str, WrittenStream]
    health: Optional[dict[str, Any]] = None  # the closed episode's per-stream health, once closed


class RecorderReport(Report):
    """RecorderStatus.report."""

    state: str
    episode: Optional[str]
    dataset: str
    elapsed_s: Optional[float]
    done: list[dict[str, Any]]
    disk_free_gb: Optional[float]  # null until measured
    message: str
    writers: dict[str, dict[str, Any]]
    streams: dict[str, WrittenStream]
    unattended: Optional[Count]  # episodes=N of an unattended run; null: the operator starts and stops them
    done_reason: str


CONTROL_STREAM = "record/control"
EPISODE_STREAM = "record/episode"
STATUS_STREAM = "record/status"
WRITER_PREFIX = "record/writer"

COMMANDS = ("start", "stop", "discard", "quit")


@message
class RecordControl(Message):
    """An episode command: start | stop | discard | quit; `outcome` (success | failure) with stop."""

    command: str
    outcome: str


@message
class EpisodeEvent(Message):
    """Main recorder -> writers. action: open | close.

    open: write every message that arrives from `since` (recorder's monotonic clock, s) into
    `path` (the episode folder). close: write those that arrived until `until`, then close.
    """

    action: str
    episode: str
    path: str
    since: float
    until: float


@message
class WriterStatus(Message):
    """Writer -> main recorder, twice a second and on every change: JSON report
    {"writer", "episode", "state": idle|open|closing|closed|error, "error", "streams": {...}}."""

    JSON = {"report": WriterReport}
    report: str


@message
class RecorderStatus(Message):
    """Main recorder -> live view: JSON report (state, episode, count, duration, disk, streams)."""

    JSON = {"report": RecorderReport}
    report: str
