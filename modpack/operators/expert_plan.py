"""What an expert plan is: from privileged task state and the robot's measured state, the
targets of the operator's devices (leader arms, walk, head) tick by tick.

A plan is a list of steps. Each step starts from what is observed when it begins (object
poses, the measured base), sets smooth (minimum-jerk) moves of the device channels, and ends
once its moves are done and its condition holds. Plans work in the follower's terms: a hand
target is the follower joint positions the leader must be held at (the leader is a kinematic
replica), a walk target the base pose the operator walks the robot to, a head target the head
camera's pose in the base frame.

A task names its plan (`SimTask.expert`, "package.module:Class"); nothing else chooses it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, ClassVar, Optional

import numpy as np
import pinocchio as pin

from modpack.angles import wrap
from modpack.operators.ik import GroupIK
from modpack.recording.reset_settle import NECK_HOME_TOLERANCE
from modpack.robots.model import RobotModel

RETURN_TIME = 2.5  # s the longest the hands take to bring the leader arms back to the robot's home after a reset
LOOK_AHEAD = 0.5  # s: the walking operator aims where the base will be this much later at its speed now (times walk_gain it must stay below 1: aiming at where a lagging base will be is derivative feedback through a delay, and a gain above 1 on it oscillates whatever the delay: 4 s made the yaw swing ±0.2 rad)
WALK_MARGIN = (0.05, 0.12)  # m/s, rad/s the operator walks (turns) faster than the base moves at most
TURN_FIRST = 0.05  # rad: with more yaw than this still to turn the operator turns in place
TURN_RATE_AT_REST = 0.03  # rad/s: the base turning faster than this is still turning
# The head's recentre after a reset (ExpertPlan._recentre): two sure tracking jumps re-reference
# the head module with the headset where the neck is, then the head turns the neck home.
RECENTRE_REST = 0.3  # s the neck's command must stay still before the expert judges where it rests
RECENTRE_STILL = 0.005  # rad the command may move in that time and still be still
RECENTRE_FOLLOWED = 0.03  # rad: the follower must be this near the command (a slowed world lags it by seconds)
RECENTRE_FOLLOW_WAIT = 2.0  # s the turn home waits for the follower at most before it steps on (a follower that sags)
RECENTRE_SPEED = 0.2  # rad/s the turn home's largest joint: under a tracking jump's 0.1 rad even for poses arriving three at once at 26 Hz
RECENTRE_LIFT = 0.5  # s the head is held lifted (the first jump) before it comes back (the second)
RECENTRE_PAUSE = 0.5  # s after the second jump before the head turns the neck home
RECENTRE_STEP_TIME = 0.04  # s the longest tick the turn home steps for (a stalled expert does not jump the head)
RECENTRE_HEIGHT = 1.0  # m the lift: a sure jump even across a gap (head.max_head_speed x head.timeout is 0.2 m)
RECENTRE_TRIES = 3  # recentres an episode's hold may take (then the recorder's settle times out and says why)


@dataclass
class Observation:
    now: float  # s, monotonic
    seed: int  # the episode's seed (sim/state)
    objects: dict[str, np.ndarray]  # name -> x, y, z, qw, qx, qy, qz (world), from the task's report
    joints: dict[str, np.ndarray]  # group -> measured follower joints (rad)
    grippers: dict[str, float]  # group -> measured opening (m)
    base: np.ndarray  # measured x, y, yaw of the base (odometry frame)
    base_velocity: Optional[np.ndarray] = None  # its velocity in the odometry frame (m/s, m/s, rad/s)
    world: Optional[float] = None  # s, the world's clock (world_clock.WorldClock: a simulation's pace); None: now's
    head_command: Optional[np.ndarray] = None  # the neck's latest command (rad) from the head module; None: none fresh

    @property
    def world_now(self) -> float:
        return self.now if self.world is None else self.world


@dataclass
class Targets:
    hands: dict[str, tuple[np.ndarray, float]]  # arm -> (follower joints rad, gripper opening m)
    walk: Optional[np.ndarray]  # x, y, yaw (odometry frame) the operator walks the base to
    head: Optional[pin.SE3]  # head camera pose in the base frame


def min_jerk(s: float) -> float:
    s = min(1.0, max(0.0, s))
    return s * s * s * (10 - 15 * s + 6 * s * s)


class Channel:
    """A vector that moves between targets along minimum-jerk segments."""

    def __init__(self, value):
        self.start = self.end = np.asarray(value, float).copy()
        self.t0, self.duration = 0.0, 0.0

    def at(self, now: float) -> np.ndarray:
        if self.duration <= 0:
            return self.end.copy()
        return self.start + (self.end - self.start) * min_jerk((now - self.t0) / self.duration)

    def move(self, now: float, to, duration: float) -> None:
        self.start, self.end = self.at(now), np.asarray(to, float).copy()
        self.t0, self.duration = now, float(duration)

    def set(self, value) -> None:
        """Jump there (the device is put there at once)."""
        self.start = self.end = np.asarray(value, float).copy()
        self.duration = 0.0

    def done(self, now: float) -> bool:
        return now >= self.t0 + self.duration


class Walker:
    """The operator's walk, closed on the robot: they step towards the goal at a speed that
    grows with how far the *robot* still is from it (odometry frame), so the base gets there
    whatever the phone-to-base mapping's offset (the base module takes a new reference after
    a stale or jumping pose, which shifts it) and however slowly the base follows."""

    def __init__(self, base, gain: float, speed: float, turn: float):
        self.point = np.asarray(base, float).copy()  # x, y, yaw the operator walks the base to (the phone's)
        self.goal = self.point.copy()
        self.gain, self.speed, self.turn = float(gain), float(speed), float(turn)
        self.last: Optional[float] = None

    def update(self, now: float, base: np.ndarray, velocity: Optional[np.ndarray] = None) -> np.ndarray:
        """The operator's next walk point, from the base pose (and its odometry-frame velocity:
        the operator stops walking where the base, still moving, will come to rest). `now` is
        the world's clock, which the base's velocity is measured in: on a wall clock faster
        than a slowed simulation the velocity feedback's gain grows by the factor, and the
        base swings (see world_clock)."""
        dt = 0.0 if self.last is None else min(now - self.last, 0.1)
        self.last = now
        ahead = base if velocity is None else base + LOOK_AHEAD * np.asarray(velocity, float)
        err = self.goal - ahead
        err[2] = wrap(err[2])
        v = self.gain * err
        # no faster than the base comes along, and a little: the operator does not run ahead of
        # a base that follows slowly (on a loaded host the base lags its target by seconds)
        speed, turn = self.speed, self.turn
        if velocity is not None:
            speed = min(speed, float(np.hypot(velocity[0], velocity[1])) + WALK_MARGIN[0])
            turn = min(turn, abs(float(velocity[2])) + WALK_MARGIN[1])
        planar = np.hypot(v[0], v[1])
        if planar > speed:
            v[:2] *= speed / planar
        v[2] = np.clip(v[2], -turn, turn)
        turning = velocity is not None and abs(float(velocity[2])) > TURN_RATE_AT_REST
        if abs(wrap(self.goal[2] - base[2])) > TURN_FIRST or turning:
            v[:2] = 0.0  # turn first, then walk: while the base lags in yaw the mapping's rotation is unknown
        # The base moves by the operator's steps turned by the mapping's rotation, which is the
        # walk's heading less the base's once both have settled (a new reference turns it)
        c, s = np.cos(wrap(self.point[2] - base[2])), np.sin(wrap(self.point[2] - base[2]))
        v[:2] = [c * v[0] - s * v[1], s * v[0] + c * v[1]]
        self.point = self.point + v * dt
        return self.point.copy()

    def error(self, base: np.ndarray) -> tuple[float, float]:
        err = self.goal - base
        return float(np.hypot(err[0], err[1])), abs(float((err[2] + np.pi) % (2 * np.pi) - np.pi))


@dataclass
class Step:
    name: str
    begin: Callable[["ExpertPlan", Observation], None]  # sets the channels' moves
    until: Optional[Callable[["ExpertPlan", Observation], bool]] = None  # and then waits for this
    timeout: float = 10.0  # s of the world's time the condition may take before the step gives up waiting


@dataclass
class Speeds:
    """How fast the expert moves its devices (average over a minimum-jerk move)."""

    joint: float = 0.5  # rad/s, the largest joint's
    walk: float = 0.15  # m/s
    turn: float = 0.4  # rad/s
    gripper: float = 0.1  # m/s of opening
    least: float = 0.4  # s, no move is shorter
    walk_gain: float = 0.8  # 1/s, the operator's walking speed per metre (radian) the base is from the goal


class ExpertPlan:
    #: the modules whose devices the plan moves (the expert runs only where all are enabled)
    devices: ClassVar[tuple[str, ...]] = ("arms", "base", "head")

    def __init__(self, cfg, model: Optional[RobotModel] = None):
        self.cfg = cfg
        self.model = model or RobotModel(cfg.robot)
        self.arms = [g for g, gc in cfg.robot.groups.items() if gc.gripper is not None]
        self.head_group = cfg.robot.head_group
        self.ik = {g: GroupIK(self.model, g) for g in self.arms + [self.head_group]}
        self.speeds = Speeds()
        self.steps: list[Step] = self.build()
        self.index = 0
        self.step_started = 0.0
        self.step_started_world = 0.0  # (the world's clock: Observation.world_now)
        self.waiting = False
        self.holding = False  # start(hold=True) until release(): the devices go home and wait
        self.recentres = 0  # head recentres in this episode's hold (_recentre)
        self._lift_until: Optional[float] = None  # the recentre's lifted head, until then
        self._back_until: Optional[float] = None  # the recentre's pause after the head came back, until then
        self._still: Optional[tuple[np.ndarray, float]] = None  # (the neck command, since when it has stayed there)
        self._homing: Optional[float] = None  # the recentre's turn home: when it last stepped (None: not turning)
        self._follow_wait: Optional[float] = None  # since when the turn home has waited for the follower
        self.failed: str = ""  # why the plan gave up (IK failed, a condition timed out); "" while it goes on
        self.note: str = ""  # what a step's condition last found wanting (shown when it times out)

    # -- what a task's plan provides
    def build(self) -> list[Step]:
        raise NotImplementedError

    # -- the plan's run
    def start(self, obs: Observation, hold: bool = False) -> None:
        """A new episode's world: every device goes back to the robot's home pose, where the
        reset put the follower, as a person brings the leaders back before the next take (the
        head at once, the hands not: the leader arms may still be where the last episode left
        them, and the follower obeys them). `hold`: the task's first step waits for `release`
        (the recorder opens the episode once the follower is back with the devices, so no
        recorded episode starts with the previous one's swing back)."""
        previous = getattr(self, "hand", None)  # None: the run's first world, the devices where the robot is
        home = {g: np.asarray(self.model.groups[g].home, float) for g in self.arms + [self.head_group]}
        self.hand = {g: Channel(obs.joints[g] if previous is None else previous[g].at(obs.now)) for g in self.arms}
        self.grip = {g: Channel([self.open_width(g)] if previous is None else self.grip[g].at(obs.now)) for g in self.arms}
        # The head is put back at once: the reset moved the body and the neck under it, the head
        # module takes a new reference at that jump (odometry and head tracking jumps), and a
        # head still turning home after it would turn the camera by its inverse (a second
        # episode began with the neck at its joint limits).
        self.neck = Channel(obs.joints[self.head_group] if previous is None else home[self.head_group])
        for channel, to in [(self.hand[g], home[g]) for g in self.arms]:
            channel.move(obs.now, to, min(RETURN_TIME, self.joint_time(channel, to)))
        for g in self.arms:
            opening = abs(self.open_width(g) - float(self.grip[g].end[0]))
            self.grip[g].move(obs.now, [self.open_width(g)], max(self.speeds.least, opening / self.speeds.gripper) if opening else 0.0)
        self.walk = Walker(obs.base, self.speeds.walk_gain, 2 * self.speeds.walk, 2 * self.speeds.turn)
        self.index, self.failed, self.waiting = 0, "", False
        self.step_started, self.step_started_world = obs.now, obs.world_now
        self.episode_started = obs.now
        self.holding = hold
        self.recentres, self._lift_until, self._back_until, self._still, self._homing = 0, None, None, None, None
        self._follow_wait = None
        if not hold:
            self._begin(obs)

    def release(self, obs: Observation) -> bool:
        """The episode is open: the task's first step begins once the devices are home (True
        from then on)."""
        if self.holding and not self.moving(obs.now):
            self.holding = False
            self.episode_started = obs.now
            self._begin(obs)
        return not self.holding

    def _begin(self, obs: Observation) -> None:
        self.step_started, self.step_started_world = obs.now, obs.world_now
        self.waiting = False
        if self.index < len(self.steps):
            try:
                self.steps[self.index].begin(self, obs)
            except ValueError as err:  # IKError: the plan cannot go on; the devices hold
                self.failed = f"{self.steps[self.index].name}: {err}"

    @property
    def phase(self) -> str:
        if self.failed:
            return f"failed ({self.failed})"
        if self.holding:
            if self.recentres:
                return f"recentring the head ({self.recentres}), then waiting for the episode to open"
            return "bringing the devices home, then waiting for the episode to open"
        return self.steps[self.index].name if self.index < len(self.steps) else "done"

    def moving(self, now: float) -> bool:
        channels = list(self.hand.values()) + list(self.grip.values()) + [self.neck]
        return self.recentring or not all(c.done(now) for c in channels)

    @property
    def recentring(self) -> bool:
        return self._lift_until is not None or self._back_until is not None or self._homing is not None

    def _recentre(self, obs: Observation) -> None:
        """While the devices wait for the episode: bring the neck home, closed on its command.

        The head module pairs the headset with the neck when it re-references (an odometry
        jump, a tracking jump: the reset is both), and the neck it pairs with is where the
        follower is when the module gets there. On a loaded host the module is late, and the
        follower, put home by the reset, has meanwhile obeyed the last episode's commands back
        towards them: the reference pairs the head at home with that neck, and the neck stays
        there (a CI run began its second episode with the neck 0.9 rad from home). A person
        sees the view off and turns their head; the mapping is relative, so turning cannot
        undo a bad pairing, and the expert re-pairs instead: the head jumps up RECENTRE_HEIGHT
        (a tracking jump: the module holds the neck and re-references), then back to the camera
        pose of the neck it holds (a second jump: paired with the neck where it is), then turns
        the neck home (_turn_home). It waits for the follower to reach the command first: a
        jump makes the module hold the neck where it is measured (a world slowed to a fifth of
        real time lags the command by seconds, and each recentre paired off again). The expert
        reads the neck's command, not its measured joints: the recorder's settle checks the
        command against home (NECK_HOME_TOLERANCE), and a follower's sag under gravity is no
        head turn's to remove."""
        now = obs.now
        if self._lift_until is not None:
            if now >= self._lift_until:
                self._lift_until, self._back_until = None, now + RECENTRE_PAUSE
            return
        if self._back_until is not None:
            if now >= self._back_until:
                self._back_until, self._homing, self._still = None, now, None
            return
        if self._homing is not None:
            self._turn_home(obs)
            return
        q = obs.head_command
        if q is None or not self.neck.done(now) or self.recentres >= RECENTRE_TRIES:
            self._still = None
            return
        q = np.asarray(q, float)
        if self._still is None or q.shape != self._still[0].shape or np.max(np.abs(q - self._still[0])) > RECENTRE_STILL:
            self._still = (q.copy(), now)
            return
        home = self.neck_home
        if now - self._still[1] < RECENTRE_REST or q.shape != home.shape or np.max(np.abs(q - home)) <= NECK_HOME_TOLERANCE:
            return
        if not self._follower_at_command(obs):
            return  # the module pairs with the measured neck (where it can stop): wait for the follower to get there
        self.recentres += 1
        self.neck.set(obs.joints[self.head_group])  # where the module will hold the neck when it pairs
        self._lift_until = now + RECENTRE_LIFT

    @property
    def neck_home(self) -> np.ndarray:
        return np.asarray(self.model.groups[self.head_group].home, float)

    def _follower_at_command(self, obs: Observation) -> bool:
        """The measured neck within RECENTRE_FOLLOWED of its fresh command."""
        q, measured = obs.head_command, np.asarray(obs.joints[self.head_group], float)
        return q is not None and q.shape == measured.shape and float(np.max(np.abs(measured - q))) <= RECENTRE_FOLLOWED

    def _turn_home(self, obs: Observation) -> None:
        """The recentre's turn home, at RECENTRE_SPEED, and only while the follower keeps up
        with the command (within RECENTRE_FOLLOWED; at most RECENTRE_FOLLOW_WAIT at a time). On
        a loaded host the headset's poses arrive bunched, and a turn at the expert's 0.5 rad/s
        made steps between two of them that read as tracking jumps (15 in one run), each
        pairing the headset with the neck where it lagged, until the command stopped moving. A
        gap in the headset's stream longer than head.reengage_after makes the module pair the
        headset with the neck where it is measured, and a follower seconds behind its command
        (a slowed world) baked that lag into the pairing (a loaded run ended each recentre 0.2
        rad from home). The last stretch (within 2 x NECK_HOME_TOLERANCE) does not wait: the
        command must keep moving there, or the recorder's settle could end the hold before the
        neck is home."""
        now, last = obs.now, self._homing
        at = self.neck.end
        left = self.neck_home - at
        if float(np.max(np.abs(left))) < 1e-6:
            self._homing, self._follow_wait = None, None
            return
        near = float(np.max(np.abs(left))) <= 2 * NECK_HOME_TOLERANCE
        if not near and not self._follower_at_command(obs):
            if self._follow_wait is None:
                self._follow_wait = now
            if now - self._follow_wait < RECENTRE_FOLLOW_WAIT:
                self._homing = now
                return  # wait for the follower
        self._follow_wait = None
        self._homing = now
        step = RECENTRE_SPEED * min(max(now - last, 0.0), RECENTRE_STEP_TIME)
        self.neck.set(at + np.clip(left, -step, step))

    def step(self, obs: Observation) -> Targets:
        now = obs.now
        if self.holding:
            self._recentre(obs)
            return self.targets(now, obs.base, obs.base_velocity, obs.world_now)
        while not self.failed and self.index < len(self.steps):
            s = self.steps[self.index]
            if s.until is None and self.moving(now):
                break
            if s.until is not None and not s.until(self, obs):  # (it may move the channels on)
                # a person waits as long in a slowed world as in real time: the timeout counts
                # the world's time, and never ends before the step's own moves (wall clock) do
                if (obs.world_now - self.step_started_world > s.timeout
                        and now - self.step_started > s.timeout + self._moves_time()):
                    self.failed = (f"{s.name}: gave up waiting after {s.timeout:.0f} s of the world's time "
                                   f"({now - self.step_started:.0f} s of wall time)" + (f"; {self.note}" if self.note else ""))
                break
            if self.moving(now):
                break
            self.index += 1
            self._begin(obs)
        return self.targets(now, obs.base, obs.base_velocity, obs.world_now)

    def _moves_time(self) -> float:
        channels = list(self.hand.values()) + list(self.grip.values()) + [self.neck]
        # (moves that ended before the step began, as the return home before a held start, count 0)
        return max(0.0, max(c.t0 + c.duration for c in channels) - self.step_started)

    def targets(self, now: float, base: Optional[np.ndarray] = None, velocity: Optional[np.ndarray] = None,
                world: Optional[float] = None) -> Targets:
        """The devices' targets at `now`: the hands' and the head's moves on the wall clock (open
        loop: the steps wait for the robot to arrive), the walk closed on the base on the world's
        clock `world` (now's where None)."""
        hands = {g: (self.hand[g].at(now), float(self.grip[g].at(now)[0])) for g in self.arms}
        head = self.ik[self.head_group].fk(self.neck.at(now))
        if self._lift_until is not None:
            head = pin.SE3(np.eye(3), np.array([0.0, 0.0, RECENTRE_HEIGHT])) * head
        clock = now if world is None else world
        walk = self.walk.update(clock, base, velocity) if base is not None else self.walk.point.copy()
        return Targets(hands=hands, walk=walk, head=head)

    # -- helpers for plans
    def open_width(self, arm: str) -> float:
        return float(self.model.groups[arm].gripper_range[1])

    def joint_time(self, channel: Channel, to) -> float:
        d = float(np.max(np.abs(np.asarray(to, float) - channel.end))) if len(channel.end) else 0.0
        return max(self.speeds.least, d / self.speeds.joint)

    def move_arm(self, obs: Observation, arm: str, q, duration: Optional[float] = None) -> float:
        ch = self.hand[arm]
        t = self.joint_time(ch, q) if duration is None else duration
        ch.move(obs.now, q, t)
        return t

    def move_gripper(self, obs: Observation, arm: str, opening: float) -> float:
        ch = self.grip[arm]
        t = max(self.speeds.least, abs(opening - float(ch.end[0])) / self.speeds.gripper)
        ch.move(obs.now, [opening], t)
        return t

    def move_neck(self, obs: Observation, q, duration: Optional[float] = None) -> float:
        t = self.joint_time(self.neck, q) if duration is None else duration
        self.neck.move(obs.now, q, t)
        return t

    def walk_to(self, obs: Observation, pose) -> float:
        """Walk the base to `pose` (odometry frame); returns about how long it takes."""
        pose = np.asarray(pose, float).copy()
        here = obs.base
        pose[2] = here[2] + (pose[2] - here[2] + np.pi) % (2 * np.pi) - np.pi  # turn the short way
        self.walk.goal = pose
        d = float(np.hypot(*(pose[:2] - here[:2])))
        return max(self.speeds.least, d / self.speeds.walk, abs(pose[2] - here[2]) / self.speeds.turn)

    @staticmethod
    def world_to_base(base: np.ndarray, p) -> np.ndarray:
        """A world point in the base frame (base = x, y, yaw; z unchanged)."""
        x, y, yaw = base
        c, s = np.cos(yaw), np.sin(yaw)
        d = np.asarray(p, float)[:3] - np.array([x, y, 0.0])
        return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])
