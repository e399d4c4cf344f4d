"""After a simulated world's reset, wait for the follower and the operator to agree before an
episode opens.

A reset puts the follower at its home pose at once, but the operator's devices (the leader
arms, the head, the walk's base target) are still where the last episode left them, and the
bridge makes the follower obey them again. Opened at once, every episode after the first
would begin with the follower swinging out to the devices (and, as the expert brings them
home, back): a motion that is not the task, learned by every policy trained on the data. So
the episode opens only once each joint group's (and the base's) latest command is within
`tolerance` of its measured position, and has stayed so for `HOLD` s; with `rest` (the
expert, whose devices come home and stop) the commands must also have stayed within `rest`
of where they were, since a follower tracks a device still moving home closely all the way.
The expert's commands must also be near the robot's home, where it brings its devices. A
person is not asked to keep that still, nor to come home: agreement is enough. After `timeout` s the episode
opens anyway and says why.

Only groups that are being commanded count (a command arrived less than `FRESH` s ago, by
this process's clock): a group nothing commands has nothing to agree with, and each group is
given `FRESH` s from the start of the wait to be heard. The streams are subscribed to when
the reset is asked for and dropped once the episode opens, so the recorder decodes no 500 Hz
stream while it records.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from modpack.angles import wrap
from modpack.bus import keys
from modpack.bus.messages import BaseCommand, BaseState, JointCommand, JointState

HOLD = 0.5  # s the follower must stay with the commands (one reading is not a rest)
FRESH = 0.5  # s: a group whose last command arrived longer ago than this is not being commanded
EXPERT_REST = 0.01  # rad (m) an expert's command may move during HOLD and still be at rest
HOME_TOLERANCE = 0.2  # rad, how near the robot's home an expert's commands must be (its leaders hold home 0.06 rad off)
# rad, as HOME_TOLERANCE for the head group: its command is the head module's IK solution of the
# expert's camera pose, with no leader to sag, and the expert brings it home closed on it
# (operators/expert_plan.py, ExpertPlan._recentre, which recentres past this same figure; a
# recentre on a host so loaded that the world runs at a fifth of real time can end farther off
# than it began, so a nearer neck is left as it is)
NECK_HOME_TOLERANCE = 0.1


def _vector(msg) -> np.ndarray:
    """The positions a command or a state gives: joints (rad), or the base's x, y (m), yaw (rad)."""
    if isinstance(msg, BaseCommand):
        return np.array([msg.x, msg.y, msg.yaw], float)
    return np.asarray(msg.pose if isinstance(msg, BaseState) else msg.position, float).copy()


def _gap(command, a: np.ndarray, b: np.ndarray) -> float:
    d = a - b
    if isinstance(command, BaseCommand):
        d[2] = wrap(d[2])  # yaw: the short way round
    gap = float(np.max(np.abs(d))) if d.size else 0.0
    return gap if np.isfinite(gap) else float("inf")


class ResetSettle:
    def __init__(self, bus, groups: list[str], tolerance: float, timeout: float, base: bool = False,
                 rest: Optional[float] = None, home: Optional[dict[str, np.ndarray]] = None,
                 neck: Optional[str] = None):
        """`groups`: the joint groups; `base`: the mobile base too (its x, y in m, yaw in rad);
        `tolerance`: rad (m), the largest gap between command and measured state that counts
        as agreeing; `timeout`: s the wait may last before the episode opens anyway (0: no
        wait); `rest`: rad (m) the commands may move during HOLD (None: they may move);
        `home`: joint group -> the pose its command must also be within HOME_TOLERANCE of (the
        expert brings its devices there: a follower that swung out to devices the expert had
        not begun to move yet, its process stalled, agrees with them at rest too); `neck`: the
        head group, whose command must be within NECK_HOME_TOLERANCE of its home instead."""
        self.bus, self.groups, self.base = bus, list(groups), base
        self.tolerance, self.timeout, self.rest = float(tolerance), float(timeout), rest
        self.home = {g: np.asarray(q, float) for g, q in (home or {}).items()}
        self.home_tolerance = {g: NECK_HOME_TOLERANCE if g == neck else HOME_TOLERANCE for g in self.home}
        self.subs: dict[str, tuple] = {}
        self.began: Optional[float] = None
        self.agreed_since: Optional[float] = None
        self.why: str = ""  # what the wait is waiting for now (or why it gave up), for the live view
        self.timed_out = False
        self.heard: dict[str, tuple] = {}  # each commanded group: (its latest command message, its vector)
        self.rest_at: dict[str, np.ndarray] = {}  # the commands when the agreement began

    @classmethod
    def from_config(cls, bus, cfg, mode: str) -> "ResetSettle":
        """The wait for a composed config's robot (every joint group, and the base if it has one):
        `mode` "agree" (a person: agreement is enough) or "rest" (the expert: its commands must
        also be at rest, near the robot's home)."""
        if mode not in ("agree", "rest"):
            raise ValueError(f"reset settle mode must be 'agree' or 'rest', not {mode!r}")
        rcfg, expert = cfg.record, mode == "rest"
        return cls(bus, list(cfg.robot.groups), float(rcfg.reset_settle_tolerance), float(rcfg.reset_settle_timeout),
                   base=cfg.robot.base is not None, rest=EXPERT_REST if expert else None,
                   home={g: [float(v) for v in gc.home] for g, gc in cfg.robot.groups.items()} if expert else None,
                   neck=cfg.robot.head_group or None)

    def listen(self) -> None:
        """Subscribe to the command and state streams (when the reset is asked for, so they are
        heard by the time the world shows it)."""
        if self.subs:
            return
        self.subs = {g: (self.bus.subscribe(keys.command_stream(g), JointCommand),
                         self.bus.subscribe(keys.state_stream(g), JointState)) for g in self.groups}
        if self.base:
            self.subs["base"] = (self.bus.subscribe(keys.BASE_COMMAND, BaseCommand),
                                 self.bus.subscribe(keys.BASE_STATE, BaseState))

    def begin(self, now: float) -> None:
        """The world shows the new episode's reset: the wait starts now."""
        self.listen()
        self.began, self.agreed_since, self.timed_out, self.why = now, None, False, ""

    def finish(self) -> None:
        for pair in self.subs.values():
            for sub in pair:
                self.bus.unsubscribe(sub)
        self.subs = {}

    def agree(self, now: float) -> bool:
        """Every commanded group within the tolerance of its command (sets `why` when not)."""
        worst, unheard = ("", 0.0), []
        self.heard = {}
        for g, (command_sub, state_sub) in self.subs.items():
            command, state, age = command_sub.latest, state_sub.latest, command_sub.stats.age(now)
            if command is None or state is None or age is None or age > FRESH:
                if now - self.began < FRESH:
                    unheard.append(g)  # not heard yet (or not commanded at all: it gets FRESH s)
                continue
            cq, sq = _vector(command), _vector(state)
            if cq.shape != sq.shape:
                continue
            self.heard[g] = (command, cq)
            gap = _gap(command, cq, sq)
            home = self.home.get(g)
            if home is not None and home.shape == cq.shape and _gap(command, cq, home) > self.home_tolerance[g]:
                self.why = f"waiting for the operator's devices to come home ({g} {_gap(command, cq, home):.2f} rad away)"
                return False
            if gap > worst[1]:
                worst = (g, gap)
        if unheard:
            self.why = f"waiting to hear the commands and states of {', '.join(unheard)}"
            return False
        if worst[1] > self.tolerance:
            self.why = f"waiting for the follower to reach the operator's pose ({worst[0]} {worst[1]:.2f} away)"
            return False
        return True

    def at_rest(self) -> bool:
        """The commands have stayed within `rest` of where they were when the agreement began."""
        if self.rest is None or self.agreed_since is None:
            return True
        for g, (command, q) in self.heard.items():
            ref = self.rest_at.get(g)
            moved = _gap(command, q, ref) if ref is not None and ref.shape == q.shape else float("inf")
            if moved > self.rest:
                self.why = f"waiting for the operator's devices to come to rest ({g} still moving)"
                return False
        return True

    def settled(self, now: float) -> bool:
        """True once the follower has stayed with the commands for HOLD s, or the wait timed out."""
        if self.began is None:
            self.begin(now)
        if self.timeout <= 0:
            return True
        if self.agree(now) and self.at_rest():
            if self.agreed_since is None:
                self.agreed_since = now
                self.rest_at = {g: q for g, (_, q) in self.heard.items()}
            if now - self.agreed_since >= HOLD:
                return True
        else:
            self.agreed_since = None
        if now - self.began >= self.timeout:
            self.timed_out = True
            self.why = (f"the episode opened {self.timeout:g} s after the reset without the follower settling "
                        f"(record.reset_settle_timeout): {self.why or 'no command was heard'}")
            return True
        return False

    def status(self) -> str:
        """What the wait is for (or why it gave up), for the live view."""
        return self.why or "waiting for the follower to settle after the reset"
