"""After a simulated world's reset, wait for the follower and the operator to agree before an
episode opens.

A reset puts the follower at its home pose at once, but the operator's devices (the leader
arms, the head, the walk's base target) are still where the last episode left them, and the bridge makes the follower
obey them again. Opened at once, every episode after the first would begin with the follower
swinging out to the devices and, as the operator brings them home, back: a motion that is not
the task, learned by every policy trained on the data. So the episode opens only once each
joint group's (and the base's) latest command is within `tolerance` of its measured position and both have
stayed so, with the commands at rest (within `REST` of where they were), for `HOLD` s;
after `timeout` s it opens anyway and says why.

Only groups that are being commanded count (a command sent less than `FRESH` s ago): a group
nothing commands has nothing to agree with (a group is given `FRESH` s from the start of the
wait to be heard). The command and state streams are subscribed to
only while a wait lasts, so the recorder decodes no 500 Hz stream while it records.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from modpack.bus import keys
from modpack.bus.messages import BaseCommand, BaseState, JointCommand, JointState

HOLD = 0.5  # s the follower must stay with the commands, and they at rest (one reading is not a rest)
REST = 0.01  # rad a command may move during HOLD and still be at rest
FRESH = 0.5  # s: a group whose last command is older than this is not being commanded


def _vector(msg) -> np.ndarray:
    """The positions a command or a state gives: joints (rad), or the base's x, y (m), yaw (rad)."""
    if isinstance(msg, BaseCommand):
        return np.array([msg.x, msg.y, msg.yaw], float)
    return np.asarray(msg.pose if isinstance(msg, BaseState) else msg.position, float).copy()


class ResetSettle:
    def __init__(self, bus, groups: list[str], tolerance: float, timeout: float, base: bool = False):
        """`groups`: the joint groups; `base`: the mobile base too (its x, y in m, yaw in rad);
        `tolerance`: rad (m), the largest gap between command and measured state that counts
        as agreeing; `timeout`: s the wait may last before the episode opens anyway (0: no wait)."""
        self.bus, self.groups, self.base = bus, list(groups), base
        self.tolerance, self.timeout = float(tolerance), float(timeout)
        self.subs: dict[str, tuple] = {}
        self.began: Optional[float] = None
        self.agreed_since: Optional[float] = None
        self.gap: tuple[str, float] = ("", 0.0)  # the group furthest from its command, and by how much (rad)
        self.timed_out = False
        self.heard: dict[str, np.ndarray] = {}  # each commanded group's latest command (rad)
        self.rest: dict[str, np.ndarray] = {}  # the commands when the agreement began

    def begin(self, now: float) -> None:
        """The world shows the new episode's reset: the wait starts now."""
        self.finish()
        self.subs = {g: (self.bus.subscribe(keys.command_stream(g), JointCommand),
                         self.bus.subscribe(keys.state_stream(g), JointState)) for g in self.groups}
        if self.base:
            self.subs["base"] = (self.bus.subscribe(keys.BASE_COMMAND, BaseCommand),
                                 self.bus.subscribe(keys.BASE_STATE, BaseState))
        self.began, self.agreed_since, self.timed_out, self.gap = now, None, False, ("", 0.0)

    def finish(self) -> None:
        for pair in self.subs.values():
            for sub in pair:
                self.bus.unsubscribe(sub)
        self.subs = {}

    def agree(self, now: float) -> bool:
        worst, unheard = ("", 0.0), False
        self.heard = {}
        for g, (command_sub, state_sub) in self.subs.items():
            command, state = command_sub.latest, state_sub.latest
            if command is None or state is None or now - command.stamp > FRESH:
                unheard = unheard or now - self.began < FRESH  # not heard yet, or not commanded at all
                continue
            cq, sq = _vector(command), _vector(state)
            if cq.shape != sq.shape:
                continue
            self.heard[g] = cq
            d = cq - sq
            if isinstance(command, BaseCommand):
                d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi  # yaw: the short way round
            gap = float(np.max(np.abs(d))) if cq.size else 0.0
            gap = gap if np.isfinite(gap) else float("inf")
            if gap > worst[1]:
                worst = (g, gap)
        self.gap = worst
        return not unheard and worst[1] <= self.tolerance

    def settled(self, now: float) -> bool:
        """True once the follower has stayed with the commands for HOLD s, or the wait timed out."""
        if self.began is None:
            self.begin(now)
        if self.timeout <= 0:
            return True
        if self.agree(now) and self._at_rest():
            if self.agreed_since is None:
                self.agreed_since, self.rest = now, dict(self.heard)
            if now - self.agreed_since >= HOLD:
                return True
        else:
            self.agreed_since = None
        if now - self.began >= self.timeout:
            self.timed_out = True
            return True
        return False

    def _at_rest(self) -> bool:
        """The commands have stayed within REST of where they were when the agreement began (a
        follower that tracks a device still moving home agrees with it all the way)."""
        if self.agreed_since is None:
            return True
        for g, q in self.heard.items():
            ref = self.rest.get(g)
            moved = float(np.max(np.abs(q - ref), initial=0.0)) if ref is not None and ref.shape == q.shape else np.inf
            if moved > REST:
                self.gap = (g, max(self.gap[1], moved))
                return False
        return True

    def status(self) -> str:
        """What the wait is for (or why it gave up), for the live view."""
        group, gap = self.gap
        if self.timed_out:
            return (f"the follower was still {gap:.2f} rad from the {group} command {self.timeout:.0f} s after the "
                    f"reset (record.reset_settle_timeout): the episode opened anyway")
        return f"waiting for the follower to reach the operator's pose ({group} {gap:.2f} rad away)" if group else \
            "waiting for the follower to reach the operator's pose"
