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
from modpack.recording.reset_settle import HOLD, ResetSettle
from modpack.robots.model import RobotModel
from modpack.tasks.cloth_expert import ClothExpert


class _Sub:
    def __init__(self):
        self.latest = None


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
    bus.subs[keys.command_stream(group)].latest = JointCommand(position=np.asarray(command, float),
                                                               gripper=np.zeros(1), stamp=now)
    z = np.zeros(len(state))
    bus.subs[keys.state_stream(group)].latest = JointState(position=np.asarray(state, float), velocity=z, effort=z,
                                                           gripper=np.zeros(1), stamp=now)


def _wait(settle, bus, trace, dt=0.01):
    """Feed (command, state) per tick until settled; returns the tick it settled at (or None)."""
    settle.begin(0.0)
    for i, (command, state) in enumerate(trace):
        now = i * dt
        _put(bus, "arm", command, state, now)
        if settle.settled(now):
            return i
    return None


def test_a_follower_tracking_a_device_still_moving_home_is_not_settled():
    """The first version compared command and state only: the follower tracks a moving leader
    within the tolerance, and the episode opened mid-way back (measured: 0.59 rad of swing)."""
    bus = _Bus()
    settle = ResetSettle(bus, ["arm"], tolerance=0.05, timeout=20.0)
    t = np.arange(0, 4.0, 0.01)
    q = np.minimum(t / 2.5, 1.0)[:, None] * np.array([-1.4, 0.0])  # 1.4 rad home over 2.5 s, then still
    lag = np.vstack([q[:2], q[:-2]])  # the follower 20 ms behind: always within 0.05 rad
    tick = _wait(settle, bus, list(zip(q, lag)))
    assert tick is not None and tick * 0.01 >= 2.5 - 0.2, f"settled at {tick} while the command still moved"
    assert tick * 0.01 >= 2.5 + HOLD - 0.3
    assert not settle.timed_out
    settle.finish()
    assert bus.dropped == 2, "the command and state streams are dropped once the wait is over"


def test_a_follower_away_from_the_command_waits_until_the_timeout_and_says_so():
    bus = _Bus()
    settle = ResetSettle(bus, ["arm"], tolerance=0.05, timeout=1.0)
    tick = _wait(settle, bus, [([0.0, 0.0], [0.3, 0.0])] * 200)
    assert tick == 100 and settle.timed_out
    assert "0.30 rad from the arm command" in settle.status() and "reset_settle_timeout" in settle.status()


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
        bus.subs[keys.BASE_COMMAND].latest = BaseCommand(x=0.0, y=0.0, yaw=np.pi - 0.01, stamp=now)
        bus.subs[keys.BASE_STATE].latest = BaseState(pose=np.array([0.0, 0.0, -np.pi + 0.01]), velocity=np.zeros(3),
                                                     stamp=now)
        if settle.settled(now):
            break
    assert now < 1.0, "0.02 rad apart across the wrap agrees"
    bus2 = _Bus()
    settle = ResetSettle(bus2, [], tolerance=0.05, timeout=0.5, base=True)
    settle.begin(0.0)
    bus2.subs[keys.BASE_COMMAND].latest = BaseCommand(x=0.2, y=0.0, yaw=0.0, stamp=0.0)
    bus2.subs[keys.BASE_STATE].latest = BaseState(pose=np.zeros(3), velocity=np.zeros(3), stamp=0.0)
    assert not settle.settled(0.3) and settle.gap == ("base", pytest.approx(0.2))


@settings(max_examples=200, deadline=None)
@given(gap=st.floats(0.0, 1.0), timeout=st.floats(0.5, 5.0))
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
    assert plan.release(_obs(plan, 20.0, 2, home)) and plan.episode_started == 20.0
    assert "waiting" not in plan.phase
