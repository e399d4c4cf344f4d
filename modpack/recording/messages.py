"""The recorder's own bus messages: episode control in, episode events to the writers, status out.

`record/control` takes commands from anyone on the bus (the terminal's keys, a foot pedal, a
button on another device): start, stop (with outcome success or failure), discard, quit.
"""

from __future__ import annotations

from modpack.bus.codec import Message, message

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

    report: str


@message
class RecorderStatus(Message):
    """Main recorder -> live view: JSON report (state, episode, count, duration, disk, streams)."""

    report: str
