"""The bridge's promise "at most `robot.bridge.max_lead` of maximum speed from the measured
state" (README, "Safety lives in the bridge"; modpack/bridge/safety.py), against followers that
do not land on their setpoints; and its other half, that a follower trailing by less than that
moves at full speed, in real time, however late the loop's ticks come.

The kinematic follower of tests/test_bridge_safety.py lands exactly on every setpoint, so the
measured state is always the previous setpoint and the limit never acts there. Here the real
Bridge (its step loop and safety gates, driven tick by tick with a synthetic clock as in
tests/test_bridge_safety.py) drives a follower double that lags (covers only a fraction of the
way to each setpoint per tick) or is pushed (its measured state displaced by an outside push,
once or a little every tick). Every tick, the setpoint the bridge sent must lie within
measured +- max_velocity * max_lead, the measured state being what the bridge read that same
tick. The bound tests run with max_lead at one tick (TIGHT), where the double's lag exceeds it.
"""

from __future__ import annotations

import numpy as np
import pytest

from modpack.bridge.bridge import Bridge
from modpack.bus import Bus, BusSettings
from modpack.bus.messages import BaseCommand, JointCommand
from modpack.config import compose
from modpack.sim.kinematic_follower import KinematicFollower
from tests.conftest import free_port

DT = 1.0 / 500.0  # both robots' robot.bridge.rate_hz
LAG = 0.3  # the double covers 30 % of the way to each setpoint per tick: it trails a moving
# setpoint by (1 - LAG) / LAG = 2.3 ticks of its speed, over twice the bound at full speed
EPS = 1e-9
TIGHT = DT  # max_lead for the bound tests: one tick, which the double's 2.3-tick lag exceeds


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


class LaggingFollower(KinematicFollower):
    """The kinematic follower made slow and pushable: each tick its joints and base cover only
    LAG of the way to the setpoint, then `drift` (per tick) displaces them; `shove` displaces
    them once. No cameras (the bridge's setpoints are all this test looks at)."""

    def start(self) -> None:
        super().start()
        self.drift = {name: np.zeros(g.dof) for name, g in self.model.groups.items()}
        self.base_drift = np.zeros(3)

    def shove(self, group: str, offset) -> None:
        self.q[group] = self.q[group] + offset
        self.model.set_positions(group, self.q[group])
        self.model.update()

    def shove_base(self, offset) -> None:
        self.base_pose = self.base_pose + offset

    def write(self, joint_setpoints, gripper_setpoints, base_setpoint, dt: float) -> None:
        joints = {name: self.q[name] + LAG * (sp - self.q[name]) + self.drift[name] for name, sp in joint_setpoints.items()}
        base = None
        if base_setpoint is not None and self.base_pose is not None:
            delta = base_setpoint - self.base_pose
            delta[2] = _wrap(delta[2])
            base = self.base_pose + LAG * delta + self.base_drift
            base[2] = _wrap(base[2])
        super().write(joints, gripper_setpoints, base, dt)

    def camera_images(self, now: float):
        return []


class LagHarness:
    """A Bridge whose follower is the lagging double, stepped with a synthetic clock."""

    def __init__(self, robot: str, max_lead: float | None = TIGHT):
        """`max_lead` None: the robot config's own."""
        lead = [] if max_lead is None else [f"robot.bridge.max_lead={max_lead}"]
        self.cfg = compose([f"robot={robot}", "bus.command_timeout=0.1", "robot.bridge.backend=sim_kinematic", "~task",
                            *lead])
        self.max_lead = float(self.cfg.robot.bridge.max_lead)
        self.bus = Bus(BusSettings(robot="lag-oracle", listen=[f"tcp/127.0.0.1:{free_port()}"]), "bridge-lag-test")
        self.bridge = Bridge(self.cfg, self.bus, "bridge")
        self.bridge.follower = LaggingFollower(self.cfg.robot, self.bridge.model, None)
        self.now = 1000.0
        self.bridge.clock = lambda: self.now  # set-up reads on the test's clock, as step() does
        self.bridge.setup()
        self.follower: LaggingFollower = self.bridge.follower
        self.seq = 0
        self.worst: dict[str, np.ndarray] = {}  # per stream: largest |setpoint - measured| / (vmax max_lead) seen

    def reset(self) -> None:
        """Back to home, fresh gates, no command (setup() builds both anew)."""
        self.bridge.teardown()
        self.bridge.setup()
        self.follower = self.bridge.follower
        self.worst = {}

    def _stamp(self, msg):
        self.seq += 1
        msg.seq, msg.stamp, msg.source = self.seq, self.now, "test@lag-oracle"
        return msg

    def command(self, joint_targets: dict, base_target=None) -> None:
        for name, target in joint_targets.items():
            msg = JointCommand(position=np.asarray(target, float), gripper=np.zeros(0))
            assert self.bridge.gates[name].offer(self._stamp(msg), self.now)
        if base_target is not None:
            x, y, yaw = (float(v) for v in base_target)
            pose = self.bridge.latest_state.base_pose
            assert self.bridge.base_gate.offer(self._stamp(BaseCommand(x=x, y=y, yaw=yaw)), pose, self.now)

    def tick_and_check(self, dt: float = DT) -> None:
        """One bridge tick, `dt` after the last; then the oracle on what it sent against what it
        read this tick."""
        self.now += dt
        self.bridge.step(self.now)
        measured = self.bridge.latest_state  # what step() read before computing the setpoints
        for name, g in self.bridge.model.groups.items():
            gap = np.abs(self.bridge.setpoints[name] - measured.groups[name].position)
            bound = g.max_velocity * self.max_lead
            assert np.all(gap <= bound * (1 + EPS) + EPS), (name, gap / bound)
            self.worst[name] = np.maximum(self.worst.get(name, 0.0), gap / bound)
        if self.bridge.base_gate is not None:
            gate = self.bridge.base_gate
            step = self.bridge.base_setpoint - measured.base_pose
            step[2] = _wrap(step[2])
            # the planar speed limit is on the norm of (vx, vy); yaw has its own
            gap = np.array([np.hypot(step[0], step[1]), abs(step[2])])
            bound = np.array([gate.vmax[0], gate.vmax[2]]) * self.max_lead
            assert np.all(gap <= bound * (1 + EPS) + EPS), ("base", gap / bound)
            self.worst["base"] = np.maximum(self.worst.get("base", 0.0), gap / bound)

    def home(self, name: str) -> np.ndarray:
        return self.bridge.latest_state.groups[name].position.copy()

    def close(self) -> None:
        self.bridge.teardown()
        self.bus.close()


@pytest.fixture(scope="module", params=["arx5", "rby1m"])
def h(request):
    harness = LagHarness(request.param)
    yield harness
    harness.close()


def _far_limit(g, q):
    """The joint limit farther from q, per joint (the longest move the group can make)."""
    return np.where(g.upper - q >= q - g.lower, g.upper, g.lower)


def _towards_middle(g, q):
    """(direction, room): per joint, the sign toward the middle of the range and the distance
    to the limit that way."""
    direction = np.where((g.upper + g.lower) / 2 >= q, 1.0, -1.0)
    room = np.where(direction > 0, g.upper - q, q - g.lower)
    return direction, room


def test_a_lagging_follower_gets_setpoints_within_max_lead_of_its_measured_state(h):
    h.reset()
    groups = h.bridge.model.groups
    targets = {name: _far_limit(g, h.home(name)) for name, g in groups.items()}
    base_home = h.bridge.latest_state.base_pose.copy()
    base_target = base_home + np.array([0.8, 0.6, 1.0])  # 1.0 m away (max_target_distance), and a turn
    for _ in range(400):  # 0.8 s: every stream reaches full speed while the follower trails
        h.command(targets, base_target)
        h.tick_and_check()
    # The limit was binding (the setpoint sat on measured +- vmax max_lead), so this run is evidence
    # for it: a bridge that skipped it would have sent setpoints 2.3 ticks ahead.
    for name in list(groups) + ["base"]:
        assert np.max(h.worst[name]) > 0.999, (name, h.worst[name])
    assert np.all(h.worst["base"] > 0.999), h.worst["base"]  # planar and yaw each
    for name in groups:  # and the follower still moved toward its target (it was limited, not stopped)
        assert np.max(np.abs(h.home(name) - h.bridge.model.groups[name].home)) > 0.1, name


def test_a_pushed_follower_gets_setpoints_within_max_lead_of_where_it_was_pushed(h):
    h.reset()
    groups = h.bridge.model.groups
    holds = {name: h.home(name) for name in groups}
    base_hold = h.bridge.latest_state.base_pose.copy()
    for _ in range(20):  # holding still: setpoint = measured
        h.command(holds, base_hold)
        h.tick_and_check()
    # A shove: each joint 30 % of its room toward the middle of its range (so it stays inside the
    # limits, where clamping to the limits cannot compete with the bound), the base 0.2 m and
    # 0.3 rad. Each is many ticks of maximum speed away from the setpoint the bridge last sent.
    for name, g in groups.items():
        direction, room = _towards_middle(g, holds[name])
        offset = direction * 0.3 * room
        assert np.max(np.abs(offset) / (g.max_velocity * DT)) > 5, name
        h.follower.shove(name, offset)
    h.follower.shove_base(np.array([0.2, -0.2, 0.3]))
    for _ in range(30):
        h.command(holds, base_hold)
        h.tick_and_check()
    # A steady push, faster than the robot's maximum speed, for 30 ticks (still within limits).
    for name, g in groups.items():
        direction, room = _towards_middle(g, h.home(name))
        h.follower.drift[name] = direction * np.minimum(1.5 * g.max_velocity * DT, 0.5 * room / 30)
    h.follower.base_drift = 1.5 * h.bridge.base_gate.vmax * DT * np.array([-1.0, 1.0, -1.0])
    for _ in range(30):
        h.command(holds, base_hold)
        h.tick_and_check()
    for name in list(groups) + ["base"]:
        assert np.max(h.worst[name]) > 0.999, (name, h.worst[name])


def test_a_lagging_base_gets_setpoints_within_max_lead_of_planar_speed(h):
    """The base's planar speed limit is on the norm of (vx, vy) (BaseCommandGate.setpoint); the
    bound from the measured state should be on the same norm."""
    h.reset()
    base_target = h.bridge.latest_state.base_pose + np.array([0.7, 0.7, 0.0])  # a diagonal walk
    worst = 0.0
    for _ in range(300):
        h.command({}, base_target)
        h.tick_and_check()
        offset = h.bridge.base_setpoint[:2] - h.bridge.latest_state.base_pose[:2]
        worst = max(worst, float(np.hypot(*offset)) / (h.bridge.base_gate.vmax[0] * TIGHT))
    assert worst <= 1 + EPS, worst


# The other half of the promise: the bound is on lead, not on speed. A follower that trails by
# less than max_lead at full speed (the double trails by 2.3 ticks, 4.6 ms; the configs' own
# max_lead is 0.1 s) moves at full speed, and ticks that come late move it by the time that
# passed, so a busy host does not put the robot in slow motion.


@pytest.fixture(scope="module", params=["arx5", "rby1m"])
def own(request):
    harness = LagHarness(request.param, max_lead=None)
    yield harness
    harness.close()


def _long_moves(h):
    """Per group, the joint with the most room and a target at its far limit (the others held)."""
    targets, joints = {}, {}
    for name, g in h.bridge.model.groups.items():
        q = h.home(name)
        far = _far_limit(g, q)
        j = int(np.argmax(np.abs(far - q) / g.max_velocity))  # the longest move in time at full speed
        target = q.copy()
        target[j] = far[j]
        targets[name], joints[name] = target, j
    return targets, joints


@pytest.mark.parametrize("tick", [DT, 3 * DT, 10 * DT], ids=["on-time", "3x-late", "10x-late"])
def test_a_trailing_follower_moves_at_full_speed_in_real_time_however_late_the_ticks(own, tick):
    h = own
    h.reset()
    targets, joints = _long_moves(h)
    peak = {name: 0.0 for name in list(joints) + ["base"]}  # the follower's top speed / the limit
    for _ in range(int(round(1.2 / tick))):  # 1.2 s: the base needs 1 s to reach full speed
        pose = h.bridge.latest_state.base_pose.copy()
        h.command(targets, pose + np.array([1.0, 0.0, 0.0]))  # a target that walks ahead of the base
        q_before = {name: h.home(name)[j] for name, j in joints.items()}
        h.tick_and_check(tick)
        for name, j in joints.items():
            v = abs(h.home(name)[j] - q_before[name]) / tick  # in real time
            peak[name] = max(peak[name], v / h.bridge.model.groups[name].max_velocity[j])
        moved = h.bridge.latest_state.base_pose[:2] - pose[:2]
        peak["base"] = max(peak["base"], float(np.hypot(*moved)) / tick / h.bridge.base_gate.vmax[0])
    # Full speed, less what the double's lag still owes at the top of the ramp: above 0.9 of the
    # limit, and never above it. With the lead bound at one tick the double crawls at about 0.3
    # of it; with the setpoint stepped by the nominal tick, 3x-late ticks would give a third.
    for name, v in peak.items():
        assert 0.9 <= v <= 1.0 + 1e-6, (name, v, tick)


def test_a_stalled_loop_does_not_leap(own):
    """After a 1 s stall the tick's step is what max_lead of time allows, not a second's worth."""
    h = own
    h.reset()
    targets, joints = _long_moves(h)
    for _ in range(100):
        h.command(targets)
        h.tick_and_check()
    before = {name: h.bridge.setpoints[name].copy() for name in joints}
    h.command(targets)
    h.now += 1.0 - DT
    h.tick_and_check()  # this tick comes 1 s after the last
    for name in joints:
        g = h.bridge.model.groups[name]
        step = np.abs(h.bridge.setpoints[name] - before[name])
        assert np.all(step <= g.max_velocity * h.max_lead * (1 + EPS) + EPS), (name, step)
