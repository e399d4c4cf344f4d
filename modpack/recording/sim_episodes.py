"""Episodes in a simulated world: each one starts from a fresh seeded reset of the task, and
an unattended episode's outcome is the task's own success check.

Only where the follower accepts `sim/reset` (the MuJoCo follower) and a task is configured;
a real robot is never reset from here. Before an episode opens, the recorder asks for a reset
with the episode's number as the seed and waits until `sim/state` shows that seed, so no row
of the episode comes from the previous one's world; under `modpack record` it then waits for
the follower to agree with the operator's devices again (`reset_settle`), so no episode begins
with a swing back from where the last one ended.
"""

from __future__ import annotations

import json
import time
from typing import Optional

from modpack.bus import keys
from modpack.bus.messages import SimReset, SimState
from modpack.recording.reset_settle import ResetSettle
from modpack.runtime import registry

RESET_RETRY = 1.0  # s between reset requests while sim/state does not show the new seed


class SimEpisodes:
    def __init__(self, bus, split: str = "demo", success_hold: Optional[float] = None,
                 settle: Optional[ResetSettle] = None):
        """`split`: the task's scenario table the seeds pick from (demo for recording, rollout
        for deploy's evaluation); `success_hold`: s the success check must hold for an
        unattended episode to end on it (None: episodes run their full length); `settle`: the
        wait after a reset for the follower to agree with the operator (None: none, as where a
        policy's player ramps in from wherever the robot is)."""
        self.split = split
        self.settle = settle
        self._settling: Optional[int] = None  # the seed whose settle wait is under way
        self.success_hold = success_hold
        self._success_since: Optional[float] = None
        self.reset_pub = bus.publisher(keys.SIM_RESET, SimReset)
        bus.subscribe(keys.SIM_STATE, SimState, self._on_state)
        self.seed_seen: Optional[int] = None
        self.report: Optional[dict] = None  # the task's last report for the current seed
        self.pending: Optional[int] = None
        self._asked_at = 0.0

    @staticmethod
    def wanted(cfg) -> bool:
        """A task in a world whose follower takes `sim/reset` (decided where the plan is made,
        so the recorder's process never imports a follower backend)."""
        if cfg.get("task") is None or cfg.robot.bridge.remote:
            return False
        backend = registry.followers.get(cfg.robot.bridge.backend)
        return keys.SIM_RESET in getattr(backend, "accepts", {})

    def _on_state(self, msg: SimState) -> None:
        if msg.split != self.split:  # the world still shows the other table's episode
            self.seed_seen, self.report, self._success_since = None, None, None
            return
        if msg.seed != self.seed_seen:
            self.seed_seen, self.report, self._success_since = int(msg.seed), None, None
        if msg.task:
            try:
                self.report = json.loads(msg.task)
            except ValueError:
                pass

    def ready(self, seed: int) -> bool:
        """True once the world shows episode `seed` (and the follower has settled, with `settle`);
        asks for the reset (again, now and then) until the world shows it."""
        now = time.monotonic()
        if self.seed_seen == seed and self.report is not None:
            self.pending = None
            if self.settle is not None:
                if self._settling != seed:
                    self._settling = seed
                    self.settle.begin(now)
                if not self.settle.settled(now):
                    return False
                self.settle.finish()
            self._settling = None
            return True
        if self.pending != seed or now - self._asked_at > RESET_RETRY:
            self.pending, self._asked_at = seed, now
            self.reset_pub.put(SimReset(seed=seed, split=self.split))
            if self.settle is not None:
                self.settle.listen()  # heard by the time the world shows the reset
        return False

    def waiting_for(self, episode: str) -> str:
        """What an episode about to open waits for, for the live view."""
        if self._settling is not None and self.settle is not None:
            return f"{episode}: {self.settle.status()}"
        return f"resetting the simulated world for {episode}"

    def succeeded(self, now: float) -> bool:
        """True once the success check has held for `success_hold` s (never without one)."""
        if self.success_hold is None or self.report is None or not self.report.get("success"):
            self._success_since = None
            return False
        if self._success_since is None:
            self._success_since = now
        return now - self._success_since >= self.success_hold

    def outcome(self) -> Optional[str]:
        """success or failure by the task's check, or None without a report."""
        if self.report is None or "success" not in self.report:
            return None
        return "success" if self.report["success"] else "failure"

    def attrs(self) -> dict:
        if self.report is None:
            return {}
        return {"sim": {"seed": self.report.get("seed"), "split": self.split, "scenario": self.report.get("scenario"),
                        "success": self.report.get("success")}}
