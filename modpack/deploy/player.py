"""The chunk player: policy chunks in, commands at the command rate out (no torch here).

Per episode (the recorder's `record/episode` events open and close them):

- starting: it asks for a chunk at once and sends nothing (the bridge holds the robot);
- ramping (safe start): from the measured pose to the first chunk's first row, at most
  `deploy.ramp_speed` and no shorter than `deploy.min_ramp_s`, on a smooth (cosine) profile;
- playing: row k of a chunk is due at `t_obs + k dt`; the rows up to `execute` are
  interpolated to the command rate with the training data's own interpolation (linear, SE(2)
  SLERP for the base heading). A chunk whose first rows are already past (inference took that
  long) starts where the clock is. A new chunk takes over by a linear blend of `deploy.blend_s`;
- holding: the playing chunk ran out before the next arrived: its last row is held (a steady
  command, never a jump), and the hold is counted;
- halted: a non-finite row, a stale state stream (older than `deploy.max_observation_age`) or
  the policy's own stop: nothing more is sent (the bridge holds where the robot is), the
  episode is stopped as a failure and the reason shown.

The player asks for the next chunk as soon as one starts playing (`deploy/player`: request,
need_by), so the policy process can compute it while this one plays.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Optional

import numpy as np

from modpack.bus import keys
from modpack.bus.messages import BaseCommand, BaseState, JointCommand, JointState
from modpack.datasets import interpolate
from modpack.deploy.buffers import stale_reason
from modpack.deploy.commands import CommandLayout
from modpack.deploy.messages import CHUNK_STREAM, PLAYER_STREAM, ActionChunk, PlayerState
from modpack.recording.messages import CONTROL_STREAM, EPISODE_STREAM, EpisodeEvent, RecordControl
from modpack.runtime.process import LoopProcess

STATE_PERIOD = 0.2  # s between PlayerState messages when nothing changes


class Timeline:
    """One chunk's executed rows on the clock: the command at any time between them."""

    def __init__(self, layout: CommandLayout, chunk: ActionChunk):
        rows = np.asarray(chunk.commands, float)
        n = max(1, min(int(chunk.execute), len(rows)))
        self.layout = layout
        self.rows = rows[:n]
        self.times = float(chunk.t_obs) + np.arange(n) * float(chunk.dt)
        self.end = float(self.times[-1])

    def at(self, t: float) -> np.ndarray:
        query = np.array([t])
        out = np.empty(self.layout.dim)
        for s in self.layout.slots:
            how = interpolate.se2 if s.kind == "base" else interpolate.linear
            out[s.at] = how(self.times, self.rows[:, s.at], query)[0]
        return out


class Hold:
    """A steady row (what the ramp ended on): a timeline that never runs out."""

    end = math.inf

    def __init__(self, row: np.ndarray):
        self.row = row

    def at(self, t: float) -> np.ndarray:
        return self.row


def blend(layout: CommandLayout, old: np.ndarray, new: np.ndarray, w: float) -> np.ndarray:
    """(1 - w) old + w new; a base heading the short way round."""
    out = old + w * (new - old)
    base = layout.slot("base", "base")
    if base is not None:
        yaw = base.at.start + 2
        out[yaw] = float(interpolate.wrap(old[yaw] + w * interpolate.wrap(new[yaw] - old[yaw])))
    return out


def ramp_duration(layout: CommandLayout, start: np.ndarray, target: np.ndarray, speed: float, shortest: float) -> float:
    """The safe start's length: the farthest joint (or the base) at `speed` (rad/s, m/s)."""
    longest = 0.0
    for s in layout.slots:
        d = target[s.at] - start[s.at]
        if s.kind == "base":
            d = np.array([math.hypot(d[0], d[1]), float(interpolate.wrap(d[2]))])
        longest = max(longest, float(np.max(np.abs(d))) if d.size else 0.0)
    return max(shortest, longest / speed)


class ChunkPlayer(LoopProcess):
    kind = "player"

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        d = cfg.deploy
        self.rate_hz = float(d.command_rate_hz)
        self.layout = CommandLayout(cfg.robot)
        self.blend_s = float(d.blend_s)
        self.ramp_speed, self.min_ramp = float(d.ramp_speed), float(d.min_ramp_s)
        self.max_age = float(d.max_observation_age)
        self.chunks: deque = deque()
        self.events: deque = deque()
        self.arrivals: dict[str, float] = {}
        self.episode = ""
        self.phase = "idle"
        self.reason = ""
        self.request = -1
        self.need_by = 0.0
        self.holds = 0
        self.played = 0
        self.timeline: Optional[Timeline] = None
        self.previous = None  # the Timeline (or Hold) a new chunk blends away from
        self.switched = 0.0
        self.output: Optional[np.ndarray] = None  # the last row sent
        self.ramp: Optional[tuple[np.ndarray, np.ndarray, float, float]] = None  # start, target, t0, duration
        self._next_state = 0.0
        self.episodes_halted = 0

    # ------------------------------------------------------------------ bus
    def setup(self) -> None:
        bus = self.bus
        self.state_subs = {g: bus.subscribe(keys.state_stream(g), JointState, self._arrived(keys.state_stream(g)))
                           for g in self.layout.groups}
        self.base_sub = (bus.subscribe(keys.BASE_STATE, BaseState, self._arrived(keys.BASE_STATE))
                         if self.layout.has_base else None)
        bus.subscribe(CHUNK_STREAM, ActionChunk, self.chunks.append)
        bus.subscribe(EPISODE_STREAM, EpisodeEvent, self.events.append)
        self.joint_pubs = {g: bus.publisher(keys.command_stream(g), JointCommand) for g in self.layout.groups}
        self.base_pub = bus.publisher(keys.BASE_COMMAND, BaseCommand) if self.layout.has_base else None
        self.state_pub = bus.publisher(PLAYER_STREAM, PlayerState)
        self.control_pub = bus.publisher(CONTROL_STREAM, RecordControl)

    def _arrived(self, stream: str):
        def note(msg) -> None:
            self.arrivals[stream] = time.monotonic()
        return note

    # ------------------------------------------------------------------ loop
    def step(self, now: float) -> None:
        while self.events:
            self._episode_event(self.events.popleft(), now)
        while self.chunks:
            self._chunk(self.chunks.popleft(), now)
        if self.phase in ("ramping", "playing", "holding"):
            stale = self._stale(now)
            if stale:
                self._halt(stale)
        row = self._command(now)
        if row is not None:
            if not np.all(np.isfinite(row)):
                self._halt("non-finite command")
            else:
                self._send(row)
        if now >= self._next_state:
            self._publish_state()

    def _episode_event(self, ev: EpisodeEvent, now: float) -> None:
        if ev.action == "open" and ev.episode != self.episode:
            self.episode, self.phase, self.reason = ev.episode, "starting", ""
            self.timeline = self.previous = self.output = self.ramp = None
            self.holds = self.played = 0
            self._ask(0.0)
        elif ev.action == "close" and ev.episode == self.episode and self.phase != "idle":
            self.phase = "idle"
            self.request = -1
            self._publish_state()

    def _ask(self, need_by: float) -> None:
        self.request += 1
        self.need_by = need_by
        self._publish_state()

    def _chunk(self, chunk: ActionChunk, now: float) -> None:
        if chunk.episode != self.episode or self.phase in ("idle", "halted") or chunk.request != self.request:
            return  # for another episode, or a request already answered
        if chunk.stop:
            self._halt(chunk.stop)
            return
        rows = np.asarray(chunk.commands, float)
        if rows.ndim != 2 or rows.shape[1] != self.layout.dim or not len(rows):
            self._halt(f"a chunk of shape {rows.shape}, the robot's commands are K x {self.layout.dim}")
            return
        if not np.all(np.isfinite(rows[: max(1, int(chunk.execute))])):
            self._halt("non-finite action")
            return
        self.played += 1
        if self.phase == "starting":
            start = self._measured()
            if start is None:
                self._halt("no measured state to ramp from")
                return
            target = rows[0]
            duration = ramp_duration(self.layout, start, target, self.ramp_speed, self.min_ramp)
            self.ramp = (start, target, now, duration)
            self.phase = "ramping"
            self._ask(now + duration)
            return
        self.previous = self.timeline if self.timeline is not None else (Hold(self.output) if self.output is not None else None)
        self.timeline = Timeline(self.layout, chunk)
        self.switched = now
        self.phase = "playing"
        self._ask(self.timeline.end)

    def _command(self, now: float) -> Optional[np.ndarray]:
        if self.phase == "ramping":
            start, target, t0, duration = self.ramp
            s = min(1.0, (now - t0) / duration) if duration > 0 else 1.0
            w = 0.5 - 0.5 * math.cos(math.pi * s)
            row = blend(self.layout, start, target, w)
            if s >= 1.0:
                self.phase = "holding"  # at the first action: waiting for the chunk asked for
            return row
        if self.phase in ("playing", "holding"):
            if self.timeline is None:
                return self.output  # after the ramp: hold its end
            new = self.timeline.at(min(now, self.timeline.end))
            if self.previous is not None and self.blend_s > 0 and now - self.switched < self.blend_s:
                old = self.previous.at(min(now, self.previous.end))
                new = blend(self.layout, old, new, (now - self.switched) / self.blend_s)
            if self.phase == "playing" and now > self.timeline.end:
                self.phase = "holding"
                self.holds += 1
            return new
        return None

    def _measured(self) -> Optional[np.ndarray]:
        joints, grippers = {}, {}
        for g, sub in self.state_subs.items():
            msg = sub.latest
            if msg is None:
                return None
            joints[g] = np.asarray(msg.position, float)
            grip = np.asarray(msg.gripper, float)
            grippers[g] = grip[:1] if grip.size else np.zeros(1)
        base = None
        if self.base_sub is not None:
            if self.base_sub.latest is None:
                return None
            base = np.asarray(self.base_sub.latest.pose, float)[:3]
        return self.layout.join(joints, grippers, base)

    def _stale(self, now: float) -> str:
        streams = [keys.state_stream(g) for g in self.layout.groups] + ([keys.BASE_STATE] if self.base_sub else [])
        return stale_reason({s: self.arrivals.get(s) for s in streams}, now, self.max_age)

    def _send(self, row: np.ndarray) -> None:
        joints, grippers, base = self.layout.split(row)
        for g, pub in self.joint_pubs.items():
            grip = grippers.get(g, np.zeros(0))
            pub.put(JointCommand(position=joints[g], gripper=grip))
        if base is not None and self.base_pub is not None:
            self.base_pub.put(BaseCommand(x=float(base[0]), y=float(base[1]), yaw=float(base[2])))
        self.output = row

    def _halt(self, reason: str) -> None:
        """Send nothing more this episode (the bridge holds the robot) and end it as a failure."""
        if self.phase == "halted":
            return
        self.phase, self.reason = "halted", reason
        self.request = -1
        self.episodes_halted += 1
        self.control_pub.put(RecordControl(command="stop", outcome="failure"))
        self._publish_state()

    def _publish_state(self) -> None:
        self.state_pub.put(PlayerState(episode=self.episode, phase=self.phase, request=self.request,
                                       need_by=self.need_by, holds=self.holds, chunks=self.played, reason=self.reason))
        self._next_state = time.monotonic() + STATE_PERIOD

    def status(self) -> str:
        text = f"{self.phase}" + (f" {self.episode}" if self.episode else "")
        text += f"; chunks {self.played}; holds {self.holds}"
        return text + (f"; halted: {self.reason}" if self.reason else "")
