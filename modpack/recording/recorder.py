"""The main recorder: it owns the episodes and writes no stream itself.

It starts and stops episodes (on `record/control` commands, or by itself for `episodes=N`),
writes each episode's metadata, tells the writers to open and close it, waits for every
writer's report, and writes the commit marker last. It watches the free disk space and closes
an episode cleanly below `record.min_free_gb`; a writer's write error closes it the same way.
An episode whose writer vanished is left without its marker: the next `modpack record` or
`modpack data check` recovers it.
"""

from __future__ import annotations

import json
import shutil
import time
from collections import deque
from pathlib import Path
from typing import Optional

from modpack.recording import layout
from modpack.recording.messages import (CONTROL_STREAM, EPISODE_STREAM, STATUS_STREAM, WRITER_PREFIX,
                                        EpisodeEvent, RecordControl, RecorderStatus, WriterStatus)
from modpack.recording.metadata import episode_metadata
from modpack.recording.reset_settle import ResetSettle
from modpack.recording.sim_episodes import SimEpisodes
from modpack.runtime.process import FatalError, LoopProcess
from modpack.runtime.thread_activity import ActivityWatch
from modpack.bus.reports import to_json

STATUS_PERIOD = 0.25  # s between status reports
RESEND_PERIOD = 0.5  # s between repeats of an episode event no writer has answered yet
DISK_CHECK_PERIOD = 1.0  # s between free-space checks while recording


def free_gb(path: Path) -> float:
    return shutil.disk_usage(path).free / 1e9


class Recorder(LoopProcess):
    kind = "recorder"
    background = True  # bulk writing: never ahead of a control loop (runtime/process.py)

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.rcfg = cfg.record
        self.rate_hz = 20.0
        self.writer_names: list[str] = list(self.options["writers"])
        self.stream_names: list[str] = list(self.options["streams"])
        self.dataset = layout.dataset_dir(self.rcfg.root, str(self.options.get("dataset") or cfg.task.name))
        self.unattended: Optional[int] = cfg.get("episodes")
        self.episode_length = float(cfg.duration) if cfg.duration else float(cfg.task.max_episode_s)
        self.max_episode_s = float(cfg.task.max_episode_s)
        self.controls: deque = deque()
        self.writer_reports: dict[str, dict] = {}
        self.writer_heard: dict[str, float] = {}  # monotonic time each writer last reported progress
        self.writer_progress: dict[str, tuple] = {}
        self.writer_alive: dict[str, bool] = {}
        self.activity = ActivityWatch()  # the writers' working threads, seen from here
        self.state = "idle"  # idle | recording | closing | done
        self.episode: Optional[str] = None
        self.path: Optional[Path] = None
        self.started = 0.0
        self.until = 0.0
        self.outcome: Optional[str] = None
        self.stop_reason = ""
        self.sim_verdict: dict = {}  # the simulated world's attrs (seed, success) when the episode stopped
        self.done: list[dict] = []  # episodes closed in this run: name, outcome, committed, duration
        self.message = ""  # the last thing the operator must know (disk low, write error)
        self.disk_free = float("inf")
        self._quit = False
        self._start_when_ready = False  # a start pressed before every writer had reported
        self.done_reason = ""  # why the recorder is done: episodes recorded, quit, write error, disk space low
        self._close_deadline = 0.0
        self._next_status = 0.0
        self._next_send = 0.0
        self._next_disk = 0.0
        self._ready_at = 0.0
        self.sim: Optional[SimEpisodes] = None  # a simulated task's seeded resets and check (setup)

    # ------------------------------------------------------------------ setup
    def setup(self) -> None:
        try:
            layout.open_dataset(self.dataset, self.cfg.task.name)
        except (OSError, layout.LayoutError) as err:
            raise FatalError(f"recorder: cannot open the dataset {self.dataset}: {err}") from None
        self.disk_free = free_gb(self.dataset)
        if self.disk_free < float(self.rcfg.min_free_gb):
            raise FatalError(f"recorder: only {self.disk_free:.1f} GB free on {self.dataset}'s disk "
                             f"(record.min_free_gb={self.rcfg.min_free_gb}): nothing would be recorded")
        bus = self.bus
        bus.subscribe(CONTROL_STREAM, RecordControl, self.controls.append)
        for name in self.writer_names:
            bus.subscribe(f"{WRITER_PREFIX}/{name}", WriterStatus, self._on_writer)
        bus.watch_processes(self._on_alive)
        self.event_pub = bus.publisher(EPISODE_STREAM, EpisodeEvent)
        self.status_pub = bus.publisher(STATUS_STREAM, RecorderStatus)
        # a simulated task: seeded resets, success as outcome (the plan says whether the world has one)
        settle = self.options.get("settle")  # None | "agree" (a person) | "rest" (the expert: at rest too)
        settle = ResetSettle.from_config(bus, self.cfg, settle) if settle else None
        self.sim = (SimEpisodes(bus, str(self.options.get("sim_split") or "demo"), self.options.get("success_hold"), settle)
                    if self.options.get("sim_resets") else None)
        self._ready_at = time.monotonic() + float(self.rcfg.settle_time)

    def _on_writer(self, msg: WriterStatus) -> None:
        try:
            report = json.loads(msg.report)
            name = report["writer"]
        except (ValueError, KeyError, TypeError):
            return
        if name in self.writer_names:
            self.writer_reports[name] = report
            # rows written only ever change after array writes, so the write count covers them
            progress = (report.get("state"), report.get("episode"), tuple(report.get("closed") or ()),
                        report.get("writes"))
            if progress != self.writer_progress.get(name):  # heard: it is getting on with the work
                self.writer_progress[name] = progress
                self.writer_heard[name] = time.monotonic()

    def _on_alive(self, name: str, alive: bool) -> None:
        if name in self.writer_names:
            self.writer_alive[name] = alive

    # ------------------------------------------------------------------ loop
    def step(self, now: float) -> None:
        while self.controls:
            self._command(self.controls.popleft(), now)
        if self.state == "recording":
            if now >= self._next_disk:
                self._check_disk(now)
            errors = self._writer_errors()
            if errors:
                self.message = "write error: " + "; ".join(errors) + "; no new episode starts"
                self._quit, self.done_reason = True, "write error"
                self._stop(now, self.outcome, "write error")
            elif self.unattended and self.sim is not None and self.sim.succeeded(now):
                self._stop(now, "success", "task succeeded")
            elif self.unattended and now - self.started >= self.episode_length:
                judged = self.sim.outcome() if self.sim is not None else None
                self._stop(now, judged or str(self.rcfg.unattended_outcome), "duration reached")
            elif now - self.started >= self.max_episode_s:
                self._stop(now, None, "task.max_episode_s reached")
        if self.state in ("recording", "closing") and now >= self._next_send:
            self._send_event()
            self._next_send = now + RESEND_PERIOD
        if self.state == "closing":  # (the first look is the baseline: close_timeout's grace covers it)
            self._watch_writers(now)
        if self.state == "closing" and (self._writers_closed() or self._writers_silent(now)):
            self._finalize()
        if self.state == "idle":
            if self._quit or (self.unattended and len(self.done) >= self.unattended):
                self.state = "done"
                self.done_reason = self.done_reason or ("quit" if self._quit else "episodes recorded")
            elif (self._start_when_ready or (self.unattended and now >= self._ready_at)) and self._writers_ready():
                self._start_when_ready = False
                self._start(now)
        if now >= self._next_status:
            self._publish_status(now)
            self._next_status = now + STATUS_PERIOD

    def _command(self, msg: RecordControl, now: float) -> None:
        cmd = msg.command
        if cmd == "start" and self.state == "idle":
            if not self._writers_ready():
                self.message = "starting as soon as every writer is ready"
                self._start_when_ready = True
            else:
                self._start(now)
        elif cmd == "stop" and self.state == "recording":
            self._stop(now, msg.outcome if msg.outcome in ("success", "failure") else None, "operator")
        elif cmd == "discard" and self.state == "recording":
            self._stop(now, "discard", "operator")
        elif cmd == "quit":
            self._quit = True
            self.done_reason = "quit"
            if self.state == "recording":
                self._stop(now, None, "quit")

    # ------------------------------------------------------------------ episodes
    def _writers_ready(self) -> bool:
        return all(n in self.writer_reports and self.writer_alive.get(n, True) for n in self.writer_names)

    def _start(self, now: float) -> None:
        self.disk_free = free_gb(self.dataset)
        if self.disk_free < float(self.rcfg.min_free_gb):
            self.message = f"disk low: {self.disk_free:.1f} GB free (record.min_free_gb={self.rcfg.min_free_gb}); not starting"
            self._quit, self.done_reason = True, "disk space low"
            return
        self.episode = layout.next_episode_name(self.dataset)
        if self.sim is not None and not self.sim.ready(self._sim_seed()):
            self.message = self.sim.waiting_for(self.episode)
            self._start_when_ready = True  # tried again each tick until sim/state shows the new seed
            return
        try:
            self.path = layout.create_episode(self.dataset, self.episode,
                                              episode_metadata(self.cfg, self.stream_names, self.writer_names))
        except (OSError, layout.LayoutError) as err:
            self.message = f"cannot create {self.episode}: {err}"
            self._quit, self.done_reason = True, "write error"
            return
        layout.reserve_space(self.path)
        self.started = time.monotonic()
        self.state, self.outcome, self.stop_reason, self.message = "recording", None, "", ""
        if self.sim is not None and self.sim.settle is not None and self.sim.settle.timed_out:
            self.message = self.sim.settle.status()  # it opened anyway: say why it waited so long
        self._next_send = 0.0
        self._send_event()

    def _sim_seed(self) -> int:
        """The seed of the episode about to open: the run's list in turn (a replay of recorded
        episodes), else the episode's number."""
        seeds = self.options.get("sim_seeds") or []
        if len(self.done) < len(seeds):
            return int(seeds[len(self.done)])
        return layout.episode_number(self.episode)

    def _stop(self, now: float, outcome: Optional[str], reason: str) -> None:
        self.until = time.monotonic()
        self.outcome, self.stop_reason = outcome, reason
        # the task's check as the episode ends, with the outcome: the world goes on while the
        # writers close (seconds on a loaded host), and a check read then judged later rows
        self.sim_verdict = self.sim.attrs() if self.sim is not None else {}
        self.state = "closing"
        self._close_deadline = self.until + float(self.rcfg.close_timeout)
        self._send_event()

    def _send_event(self) -> None:
        action = "open" if self.state == "recording" else "close"
        self.event_pub.put(EpisodeEvent(action=action, episode=self.episode, path=str(self.path),
                                        since=self.started, until=self.until if action == "close" else 0.0))

    def _writer_errors(self) -> list[str]:
        return [r["error"] for r in self.writer_reports.values()
                if r.get("episode") == self.episode and r.get("state") == "error" and r.get("error")]

    def _closed_by(self, name: str) -> bool:
        """The writer has reported this episode closed."""
        return self.episode in self.writer_reports.get(name, {}).get("closed", [])

    def _writers_closed(self) -> bool:
        return all(self._closed_by(n) or not self.writer_alive.get(n, True) for n in self.writer_names)

    def _watch_writers(self, now: float) -> None:
        """A closing writer whose working threads ran or waited for a CPU since the last look is
        getting on, whether or not it finished a write or got the CPU to say so."""
        for name in self.writer_names:
            report = self.writer_reports.get(name, {})
            if not self._closed_by(name) and self.activity.active(name, report.get("pid"), report.get("work_threads")):
                self.writer_heard[name] = now

    def _writers_silent(self, now: float) -> bool:
        """Every writer that has not closed the episode has made no progress (a zarr write
        finished, its state, its working threads running or waiting for a CPU) for
        record.close_timeout: one that still writes is waited for (on a loaded host one
        stream's flush can take seconds; it gets done later), up to record.stop_limit after the
        episode's end. One that hangs is not."""
        waiting = [n for n in self.writer_names if not self._closed_by(n) and self.writer_alive.get(n, True)]
        timeout = float(self.rcfg.close_timeout)
        if now - self.until > float(self.rcfg.stop_limit):
            return True  # the longest any close may take, however busy a writer looks (one spinning in a bug)
        return now >= self._close_deadline and all(now - self.writer_heard.get(n, 0.0) > timeout for n in waiting)

    def _check_disk(self, now: float) -> None:
        self._next_disk = now + DISK_CHECK_PERIOD
        try:
            self.disk_free = free_gb(self.dataset)
        except OSError:
            return
        if self.disk_free < float(self.rcfg.min_free_gb):
            self.message = (f"disk low: {self.disk_free:.2f} GB free (record.min_free_gb={self.rcfg.min_free_gb}): "
                            f"{self.episode} closed; no new episode starts")
            self._quit, self.done_reason = True, "disk space low"
            self._stop(now, self.outcome, "disk space low")

    def _finalize(self) -> None:
        closed = [n for n in self.writer_names if self._closed_by(n)]
        missing = [n for n in self.writer_names if n not in closed]
        health: dict = {}
        errors = []
        for name in closed:
            report = self.writer_reports[name]
            health.update(report.get("health", {}))
            if report.get("error"):
                errors.append(report["error"])
        duration = self.until - self.started
        attrs = {"state": "closed" if not missing else "incomplete", "outcome": self.outcome,
                 "stopped_by": self.stop_reason, "duration_s": round(duration, 4),
                 "ended_wall": time.time(), "health": health, "write_errors": errors,
                 "missing_writers": missing, **self.sim_verdict}
        committed = False
        try:
            layout.release_space(self.path)  # room for the metadata and the marker, even on a full disk
            layout.update_episode_attrs(self.path, attrs)
            if not missing:
                layout.write_commit(self.path, {"episode": self.episode, "outcome": self.outcome,
                                                "duration_s": round(duration, 4),
                                                "rows": {s: h.get("rows") for s, h in health.items()},
                                                "write_errors": errors, "recovered": False})
                committed = True
        except OSError as err:
            errors.append(f"episode metadata: {err}")
        if missing:
            self.message = (f"{self.episode}: writer {', '.join(missing)} did not close it; it stays uncommitted "
                            "(modpack data check --recover keeps what was flushed)")
        self.done.append({"episode": self.episode, "outcome": self.outcome, "committed": committed,
                          "duration_s": round(duration, 2), "stopped_by": self.stop_reason, "errors": errors})
        self.state, self.episode, self.path = "idle", None, None

    # ------------------------------------------------------------------ status
    def _publish_status(self, now: float) -> None:
        streams: dict = {}
        for report in self.writer_reports.values():
            if report.get("episode") == self.episode and self.episode is not None:
                streams.update(report.get("streams", {}))
        report = {"state": self.state, "episode": self.episode, "dataset": str(self.dataset),
                  "elapsed_s": round(now - self.started, 2) if self.state in ("recording", "closing") else None,
                  "done": self.done, "disk_free_gb": round(self.disk_free, 2), "message": self.message,
                  "writers": {n: {"state": self.writer_reports.get(n, {}).get("state", "starting"),
                                  "alive": self.writer_alive.get(n, True)} for n in self.writer_names},
                  "streams": streams, "unattended": self.unattended, "done_reason": self.done_reason}
        self.status_pub.put(RecorderStatus(report=to_json(report)))

    def status(self) -> str:
        if self.state == "recording":
            return f"recording {self.episode} ({time.monotonic() - self.started:.0f} s)"
        return f"{self.state}; {len(self.done)} episodes" + (f"; {self.message}" if self.message else "")

    def teardown(self) -> None:
        """Stopped while an episode is open: close it, wait for the writers, commit."""
        if self.state not in ("recording", "closing"):
            return
        if self.state == "recording":
            self._stop(time.monotonic(), None, "stopped")
        heard = dict(self.writer_heard)
        while not (self._writers_closed() or self._writers_silent(time.monotonic())):
            self._send_event()
            self._watch_writers(time.monotonic())
            if self.writer_heard != heard:  # a writer got on with it: the supervisor waits for us too
                heard = dict(self.writer_heard)
                self.teardown_progress()
            time.sleep(0.05)
        self._finalize()
        self._publish_status(time.monotonic())
