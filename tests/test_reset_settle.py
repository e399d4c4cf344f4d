"""After a simulated reset an episode opens only once the follower is back at rest with the
operator's devices (recording.reset_settle), and the expert brings its devices home and starts
the task only when the episode opens (operators.expert_plan). Without both, every recorded
episode after the first began with the follower swinging out to where the last episode had
left the leader arms, and back (1.45 rad on the right arm, measured)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from modpack.bus import keys
from modpack.bus.messages import BaseCommand, BaseState, JointCommand, JointState
from modpack.config import compose
from modpack.operators.expert_plan import RETURN_TIME, Observation
from modpack.recording import reset_settle
from modpack.recording.reset_settle import EXPERT_REST, HOLD, ResetSettle
from modpack.robots.model import RobotModel
from modpack.tasks.cloth_expert import ClothExpert


class _Sub:
    """A subscription: its latest message and when it arrived (`stats.age`)."""

    def __init__(self):
        self.latest = None
        self.arrived = None
        self.stats = self

    def put(self, msg, now):
        self.latest, self.arrived = msg, now

    def age(self, now):
        return None if self.arrived is None else now - self.arrived


class _Bus:
    """Subscriptions whose latest message the test sets; unsubscribing is recorded."""

    def __init__(self):
        self.subs: dict[str, _Sub] = {}
        self.dropped = 0

    def subscribe(self, key, kind):
        self.subs[key] = _Sub()
        return self.subs[key]

    def unsubscribe(self, sub):
        self.dropped += 1


def _put(bus, group, command, state, now):
    bus.subs[keys.command_stream(group)].put(JointCommand(position=np.asarray(command, float), gripper=np.zeros(1)), now)
    z = np.zeros(len(state))
    bus.subs[keys.state_stream(group)].put(JointState(position=np.asarray(state, float), velocity=z, effort=z,
                                                      gripper=np.zeros(1)), now)


def _wait(settle, bus, trace, dt=0.01):
    """Feed (command, state) per tick until settled; returns the tick it settled at (or None)."""
    settle.begin(0.0)
    for i, (command, state) in enumerate(trace):
        now = i * dt
        _put(bus, "arm", command, state, now)
        if settle.settled(now):
            return i
    return None


def _homecoming():
    """An expert's device 1.4 rad out coming home over 2.5 s, then still; the follower 20 ms
    behind it, always within 0.05 rad of it."""
    t = np.arange(0, 4.0, 0.01)
    q = (1.0 - np.minimum(t / 2.5, 1.0))[:, None] * np.array([1.4, 0.0])
    lag = np.vstack([q[:2], q[:-2]])
    return list(zip(q, lag))


def test_a_follower_tracking_an_expert_device_still_moving_home_is_not_settled():
    """The first version compared command and state only: the follower tracks a moving leader
    within the tolerance, and the episode opened mid-way back (measured: 0.59 rad of swing)."""
    bus = _Bus()
    settle = ResetSettle(bus, ["arm"], tolerance=0.05, timeout=20.0, rest=EXPERT_REST)
    tick = _wait(settle, bus, _homecoming())
    assert tick is not None and tick * 0.01 >= 2.5 + HOLD - 0.05, f"settled at {tick} while the command still moved"
    assert not settle.timed_out
    person = ResetSettle(_Bus(), ["arm"], tolerance=0.05, timeout=20.0)  # a person: agreement is enough
    tick = _wait(person, person.bus, _homecoming())
    assert tick is not None and tick * 0.01 < 1.0


def test_an_expert_device_at_rest_away_from_home_is_not_settled():
    """The expert's process stalled right after the reset: its devices rest at the last
    episode's end pose and the follower has swung out to them and agrees."""
    bus = _Bus()
    settle = ResetSettle(bus, ["arm"], tolerance=0.05, timeout=2.0, rest=EXPERT_REST, home={"arm": [0.0, 0.0]})
    assert _wait(settle, bus, [([1.4, 0.0], [1.4, 0.0])] * 300) == 200 and settle.timed_out
    assert "come home (arm 1.40 rad away)" in settle.status()
    settle = ResetSettle(bus, ["arm"], tolerance=0.05, timeout=20.0, rest=EXPERT_REST, home={"arm": [0.0, 0.0]})
    tick = _wait(settle, bus, _homecoming())
    assert tick is not None and not settle.timed_out, settle.status()
    settle.finish()
    assert bus.dropped == 2, "the command and state streams are dropped once the wait is over"


def test_the_neck_must_come_nearer_home_than_the_arms():
    """The head has no leader to sag: its command 0.15 rad from home (an arm's would do) keeps
    the wait going, within NECK_HOME_TOLERANCE it ends."""
    off = [0.15, 0.0]
    for group, neck, settles in (("arm", None, True), ("arm", "arm", False)):
        bus = _Bus()
        settle = ResetSettle(bus, [group], tolerance=0.05, timeout=2.0, rest=EXPERT_REST, home={group: [0.0, 0.0]}, neck=neck)
        _wait(settle, bus, [(off, off)] * 300)
        assert (not settle.timed_out) == settles, settle.status()
    bus = _Bus()
    near = [reset_settle.NECK_HOME_TOLERANCE * 0.9, 0.0]
    settle = ResetSettle(bus, ["arm"], tolerance=0.05, timeout=2.0, rest=EXPERT_REST, home={"arm": [0.0, 0.0]}, neck="arm")
    assert _wait(settle, bus, [(near, near)] * 300) is not None and not settle.timed_out


def test_a_follower_away_from_the_command_waits_until_the_timeout_and_says_so():
    bus = _Bus()
    settle = ResetSettle(bus, ["arm"], tolerance=0.05, timeout=1.0)
    tick = _wait(settle, bus, [([0.0, 0.0], [0.3, 0.0])] * 200)
    assert tick == 100 and settle.timed_out
    assert "reset_settle_timeout" in settle.status() and "arm 0.30 away" in settle.status(), settle.status()


def test_nothing_commanded_has_nothing_to_agree_with_but_is_given_time_to_be_heard():
    bus = _Bus()
    settle = ResetSettle(bus, ["arm"], tolerance=0.05, timeout=20.0)
    settle.begin(0.0)
    for i in range(200):
        now = i * 0.01
        if settle.settled(now):
            break
    assert reset_settle.FRESH <= now < reset_settle.FRESH + HOLD + 0.05


def test_the_base_counts_with_its_yaw_the_short_way_round():
    bus = _Bus()
    settle = ResetSettle(bus, [], tolerance=0.05, timeout=20.0, base=True)
    settle.begin(0.0)
    for i in range(100):
        now = i * 0.01
        bus.subs[keys.BASE_COMMAND].put(BaseCommand(x=0.0, y=0.0, yaw=np.pi - 0.01), now)
        bus.subs[keys.BASE_STATE].put(BaseState(pose=np.array([0.0, 0.0, -np.pi + 0.01]), velocity=np.zeros(3)), now)
        if settle.settled(now):
            break
    assert now < 1.0, "0.02 rad apart across the wrap agrees"
    bus2 = _Bus()
    settle = ResetSettle(bus2, [], tolerance=0.05, timeout=0.5, base=True)
    settle.begin(0.0)
    bus2.subs[keys.BASE_COMMAND].put(BaseCommand(x=0.2, y=0.0, yaw=0.0), 0.0)
    bus2.subs[keys.BASE_STATE].put(BaseState(pose=np.zeros(3), velocity=np.zeros(3)), 0.0)
    assert not settle.settled(0.3) and "(base 0.20 away)" in settle.status()


@settings(max_examples=60, deadline=None)
@given(gap=st.floats(0.0, 1.0), timeout=st.floats(0.5, 2.0))
def test_it_never_opens_early_on_a_gap_above_the_tolerance(gap, timeout):
    """Settled before the timeout only if the gap is within the tolerance; never later than the timeout."""
    bus = _Bus()
    settle = ResetSettle(bus, ["arm"], tolerance=0.05, timeout=timeout)
    tick = _wait(settle, bus, [([0.0], [gap])] * int(timeout * 100 + 20))
    assert tick is not None and tick * 0.01 <= timeout + 0.01 + 1e-9  # the first tick at or after it
    if gap > 0.05:
        assert settle.timed_out
    else:
        assert not settle.timed_out and tick * 0.01 >= HOLD - 1e-9


@pytest.fixture(scope="module")
def plan():
    cfg = compose(["robot=arx5", "robot.bridge.backend=mujoco", "task=cloth", "operator=scripted",
                   "modules=[arms,base,head]"])
    return ClothExpert(cfg, RobotModel(cfg.robot))


def _obs(plan, now, seed, joints):
    return Observation(now, seed, {"cloth": np.array([0.87, -0.2, 0.738, 1, 0, 0, 0]),
                                   "basket": np.array([-0.1, 1.15, 0, 1, 0, 0, 0])},
                       joints, {g: 0.044 for g in plan.arms}, np.zeros(3), np.zeros(3))


def test_from_config_waits_on_every_group_and_the_base_and_asks_the_expert_for_rest_near_home():
    cfg = compose(["robot=arx5", "modules=[arms,base,head]", "task=cloth"])
    expert = ResetSettle.from_config(_Bus(), cfg, "rest")
    person = ResetSettle.from_config(_Bus(), cfg, "agree")
    for settle in (expert, person):
        assert settle.groups == list(cfg.robot.groups) and settle.base
        assert settle.tolerance == cfg.record.reset_settle_tolerance and settle.timeout == cfg.record.reset_settle_timeout
    assert expert.rest == EXPERT_REST and person.rest is None
    assert set(expert.home) == set(cfg.robot.groups) and person.home == {}
    assert np.allclose(expert.home["left_arm"], list(cfg.robot.groups.left_arm.home))
    with pytest.raises(ValueError, match="'agree' or 'rest'"):
        ResetSettle.from_config(_Bus(), cfg, "still")


def test_after_a_reset_the_expert_brings_the_devices_home_and_starts_the_task_when_the_episode_opens(plan):
    model = plan.model
    home = {g: model.groups[g].home.copy() for g in model.groups}
    plan.start(_obs(plan, 0.0, 1, home))
    away = {g: q + 0.8 for g, q in home.items()}  # where the first episode left the devices
    for g in plan.arms:
        plan.hand[g].set(away[g])
    plan.neck.set(away[plan.head_group])
    plan.start(_obs(plan, 10.0, 2, home), hold=True)  # the reset: the follower is home again
    first = plan.step(_obs(plan, 10.0, 2, home))
    for g in plan.arms:
        assert np.allclose(first.hands[g][0], away[g]), "the hands ease back, they do not jump"
    assert not plan.release(_obs(plan, 10.0 + RETURN_TIME / 2, 2, home)), "not while the devices still move"
    held = plan.step(_obs(plan, 10.0 + RETURN_TIME + 5.0, 2, home))
    for g in plan.arms:
        assert np.allclose(held.hands[g][0], home[g]), "home, and held there until the episode opens"
    assert np.allclose(plan.neck.at(10.0 + RETURN_TIME + 5.0), home[plan.head_group])
    assert "waiting for the episode" in plan.phase
    assert plan.release(_obs(plan, 40.0, 2, home)) and plan.episode_started == 40.0
    assert "waiting" not in plan.phase
    plan.step(_obs(plan, 41.0, 2, home))  # a long hold (30 s) is not time the first step waited
    assert not plan.failed, plan.failed
