"""A writer process: subscribes to its streams and writes them into the open episode.

Messages are timed by their arrival here (the recorder's own clock), so an episode is the
same window for every stream even when the robot's computer keeps another monotonic clock.
While no episode is open the last PREBUFFER seconds are kept, so the rows that arrive between
the main recorder's `open` and this writer hearing of it are not lost.
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from pathlib import Path
from typing import Optional

from modpack.recording.messages import EPISODE_STREAM, WRITER_PREFIX, EpisodeEvent, WriterStatus
from modpack.recording.stream_writer import StreamWriteError, StreamWriter
from modpack.runtime.process import LoopProcess, import_target
from modpack.runtime.thread_activity import work_threads
from modpack.bus.reports import to_json

PREBUFFER = 1.0  # s of arrivals kept while no episode is open
CLOSE_GRACE = 0.25  # s after an episode's end before its last rows are taken as in
STATUS_PERIOD = 0.5  # s between status reports


class Writer(LoopProcess):
    kind = "recorder"
    background = True  # bulk writing: never ahead of a control loop (runtime/process.py)

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.rcfg = cfg.record
        self.rate_hz = 50.0
        self.stream_types = {stream: import_target(target) for stream, target in self.options["streams"]}
        self.inbox: dict[str, deque] = {s: deque() for s in self.stream_types}
        self.events: deque = deque()
        self.episode: Optional[str] = None
        self.state = "idle"
        self.writers: dict[str, StreamWriter] = {}
        self.since = 0.0
        self.until: Optional[float] = None
        self.error: Optional[str] = None
        self.closed: list[str] = []  # episodes this writer closed (the recorder waits for its own)
        self.last_health: dict = {}
        self._last_flush = 0.0
        self.writes = 0  # zarr writes finished, over the whole run (progress the recorder can see)
        self._lock = threading.RLock()

    # ------------------------------------------------------------------ setup
    def setup(self) -> None:
        for stream, cls in self.stream_types.items():
            self.bus.subscribe(stream, cls, self._receiver(stream))
        self.bus.subscribe(EPISODE_STREAM, EpisodeEvent, self.events.append)
        self.status_pub = self.bus.publisher(f"{WRITER_PREFIX}/{self.name}", WriterStatus)
        # Reports also come from a thread of their own, so a long flush on a loaded machine
        # does not look like silence: the recorder waits for a writer that makes progress.
        self._stop_reports = threading.Event()
        self._reporter = threading.Thread(target=self._report_loop, name="writer-status", daemon=True)
        self._reporter.start()

    def _report_loop(self) -> None:
        while not self._stop_reports.wait(STATUS_PERIOD):
            self._publish_status()

    def _receiver(self, stream: str):
        box = self.inbox[stream]

        def receive(msg) -> None:
            box.append((msg, time.monotonic()))

        return receive

    # ------------------------------------------------------------------ loop
    def step(self, now: float) -> None:
        while self.events:
            self._handle(self.events.popleft(), now)
        self._drain(now)
        if self.state == "open" and now - self._last_flush >= float(self.rcfg.flush_interval):
            self._flush_all()
            self._last_flush = now
        if self.state == "closing" and now >= self.until + CLOSE_GRACE:
            self._close()

    def _handle(self, ev: EpisodeEvent, now: float) -> None:
        if ev.action == "open":
            if ev.episode == self.episode or ev.episode in self.closed:
                return  # the recorder repeats its events until every writer has answered
            if self.episode is not None:
                self._close()
            self.episode, self.since, self.until, self.error = ev.episode, ev.since, None, None
            path = Path(ev.path)
            self.writers = {s: StreamWriter(path, s, self.rcfg, fsync=bool(self.rcfg.fsync), on_write=self._wrote)
                            for s in self.stream_types}
            self.state = "open"
            self._last_flush = now
        elif ev.action == "close" and ev.episode == self.episode and self.state in ("open", "error"):
            self.until = ev.until
            if self.state == "open":
                self.state = "closing"
            else:
                self._close()
        self._publish_status()

    def _wrote(self) -> None:
        self.writes += 1
        self.teardown_progress()  # stopping with a backlog: the supervisor waits while it gets written

    def _drain(self, now: float) -> None:
        for stream, box in self.inbox.items():
            if self.state in ("open", "closing"):
                writer = self.writers[stream]
                while box:
                    msg, recv = box[0]
                    if self.until is not None and recv > self.until:
                        break
                    box.popleft()
                    if recv >= self.since:
                        writer.add(msg, recv)
            else:
                while box and box[0][1] < now - PREBUFFER:
                    box.popleft()

    def _flush_all(self) -> None:
        for writer in self.writers.values():
            try:
                writer.flush()
            except StreamWriteError as err:
                self._fail(str(err))
                return

    def _fail(self, reason: str) -> None:
        """A write error: keep what is written, stop writing this episode, tell the recorder."""
        self.error = reason
        self.state = "error"
        for writer in self.writers.values():
            writer.pending.clear()
        self._publish_status()

    def _close(self) -> None:
        health = {}
        for stream, writer in self.writers.items():
            try:
                health[stream] = writer.finish()
            except StreamWriteError as err:
                self.error = self.error or str(err)
                health[stream] = writer.health.summary()
        self.last_health = health
        self.closed.append(self.episode)
        self.closed = self.closed[-8:]
        self.state = "closed"
        self._publish_status()
        self.episode, self.writers, self.until = None, {}, None
        self.state = "idle"

    # ------------------------------------------------------------------ status
    def _stream_report(self, now: float) -> dict:
        out = {}
        for stream, writer in self.writers.items():
            h = writer.health
            rate = h.rate_hz()
            out[stream] = {"rows": h.rows + len(writer.pending), "written": h.rows, "gaps": h.gaps,
                           "stalled": writer.stalled(now), "stalls": h.stalls,
                           "rate_hz": None if rate is None else round(rate, 2)}
        return out

    def _publish_status(self) -> None:
        with self._lock:  # the loop and the report thread both publish
            now = time.monotonic()
            report = {"writer": self.name, "episode": self.episode, "state": self.state, "error": self.error,
                      "closed": list(self.closed), "writes": self.writes, "streams": self._stream_report(now),
                      # whose threads the recorder may watch for work getting on (runtime/thread_activity.py)
                      "pid": os.getpid(), "work_threads": work_threads()}
            if self.state == "closed":
                report["health"] = self.last_health
            self.status_pub.put(WriterStatus(report=to_json(report)))

    def status(self) -> str:
        if self.state == "idle":
            return f"idle; {len(self.stream_types)} streams"
        rows = sum(w.health.rows for w in self.writers.values())
        return f"{self.state} {self.episode}: {rows} rows" + (f"; error: {self.error}" if self.error else "")

    def teardown(self) -> None:
        """Stopped mid-episode (Ctrl-C, another process failed): everything received is written.
        The status reports go on meanwhile: the recorder waits for a writer it hears progress from."""
        if self.episode is not None:
            if self.state in ("open", "closing"):
                self._drain(time.monotonic())
            self._close()
            time.sleep(0.1)  # let the closing report leave
        if hasattr(self, "_stop_reports"):
            self._stop_reports.set()
