"""Bridge safety: NaN, inf, wrong shapes, out-of-limit and stale commands never move the
follower out of bounds (hypothesis over random bad messages), driven tick by tick, on every
follower backend: the kinematic one (lands on each setpoint) and MuJoCo physics (servos
that lag and are pushed by dynamics). Every assertion reads the follower's measured state."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from modpack.bridge.bridge import Bridge
from modpack.bus import Bus, BusSettings
from modpack.bus.messages import BaseCommand, JointCommand
from modpack.config import compose
from tests.conftest import free_port

DT = 1.0 / 500.0


class Harness:
    """A Bridge with a simulated follower, stepped with a synthetic clock."""

    def __init__(self, robot: str, backend: str, start: float = 1000.0, task: str | None = None):
        # no task (the default): an empty world, no counter in the arms' way
        self.cfg = compose([f"robot={robot}", "bus.command_timeout=0.1", f"robot.bridge.backend={backend}",
                            "~task" if task is None else f"task={task}"])
        self.bus = Bus(BusSettings(robot="safety", listen=[f"tcp/127.0.0.1:{free_port()}"]), "bridge-test")
        self.bridge = Bridge(self.cfg, self.bus, "bridge")
        # The bridge reads (at set-up) on this clock too: on the wall clock, MuJoCo's time was
        # locked to the machine's uptime, and when that was under 1000 s (a fresh machine) the
        # first tick caught up 10 physics steps at once.
        self.now = start
        self.bridge.clock = lambda: self.now
        self.bridge.setup()

    def tick(self, n: int = 1):
        for _ in range(n):
            self.now += DT
            self.bridge.step(self.now)
        return self

    def measured(self):
        return self.bridge.follower.read(self.now)

    def q(self, group: str) -> np.ndarray:
        return self.measured().groups[group].position

    def setpoint(self, group: str) -> np.ndarray:
        """What the bridge sent the follower this tick (the kinematic one lands on it exactly)."""
        return self.bridge.setpoints[group].copy()

    def assert_measured_in_limits(self, group: str, g) -> None:
        # MuJoCo's joint limits are stiff constraints, not clips: a joint may press 2 mrad past one.
        q = self.q(group)
        assert np.all(q >= g.lower - 2e-3) and np.all(q <= g.upper + 2e-3)

    @property
    def base_pose(self) -> np.ndarray:
        return self.measured().base_pose

    def stamped(self, msg):
        """`msg` numbered, stamped and named as a publisher on the bus would send it."""
        self.seq = getattr(self, "seq", 0) + 1
        msg.seq, msg.stamp, msg.source = self.seq, self.now, "test@harness"
        return msg

    def offer(self, group: str, position, gripper=()) -> bool:
        msg = JointCommand(position=np.asarray(position, float), gripper=np.asarray(gripper, float))
        return self.bridge.gates[group].offer(self.stamped(msg), self.now)

    def close(self):
        self.bridge.teardown()
        self.bus.close()


@pytest.fixture(scope="module", params=[("arx5", "sim_kinematic"), ("rby1m", "sim_kinematic"),
                                        ("arx5", "mujoco"), ("rby1m", "mujoco")], ids=lambda p: "-".join(p))
def harness(request):
    h = Harness(*request.param)
    yield h
    h.close()


def _reset(h: Harness):
    """Back to home with fresh gates and no command (setup() builds both anew)."""
    h.bridge.teardown()
    h.bridge.setup()


@pytest.mark.parametrize("offset", [3600.0, -3600.0], ids=["clock-ahead-of-the-wall", "clock-behind-the-wall"])
def test_the_bridge_sets_up_on_its_loops_clock(offset):
    """MuJoCo locks simulated time to the first read's clock: a set-up read on the wall clock
    while the loop ticks on another (a harness's, or the wall clock after a long set-up) made
    the first tick catch up MAX_CATCH_UP physics steps, and the setpoints step by that."""
    h = Harness("arx5", "mujoco", start=time.monotonic() + offset)
    try:
        timestep = h.bridge.follower.m.opt.timestep
        for _ in range(3):
            before = h.bridge.follower.d.time
            h.tick()
            assert h.bridge.follower.d.time - before == pytest.approx(timestep)
    finally:
        h.close()


bad_value = st.sampled_from([np.nan, np.inf, -np.inf])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_non_finite_or_misshapen_commands_never_move_the_follower(harness, data):
    h = harness
    _reset(h)
    group = data.draw(st.sampled_from(sorted(h.bridge.model.groups)))
    g = h.bridge.model.groups[group]
    home = h.q(group).copy()
    kind = data.draw(st.sampled_from(["nan_joint", "nan_gripper", "short", "long"]))
    position = home + data.draw(st.floats(-0.3, 0.3))
    gripper = np.array([0.02]) if g.gripper_range else np.zeros(0)
    if kind == "nan_joint":
        position = position.copy()
        position[data.draw(st.integers(0, g.dof - 1))] = data.draw(bad_value)
    elif kind == "nan_gripper":
        gripper = np.array([data.draw(bad_value)])
    elif kind == "short":
        position = position[:-1]
    else:
        position = np.append(position, 0.0)
    before = h.bridge.gates[group].counters.rejected
    accepted = h.offer(group, position, gripper)
    f = h.tick(50)
    # (nan_gripper on a group without a gripper: the shape check rejects it instead)
    assert not accepted
    assert h.bridge.gates[group].counters.rejected == before + 1
    # A physics follower holds to rounding (1e-17 rad), not to the bit; a command that got
    # through would move it by at least a tick of motion (1e-3 rad and more).
    np.testing.assert_allclose(f.q(group), home, rtol=0, atol=1e-9)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_finite_target_stays_in_limits_and_is_rate_limited(harness, data):
    h = harness
    _reset(h)
    group = data.draw(st.sampled_from(sorted(h.bridge.model.groups)))
    g = h.bridge.model.groups[group]
    target = np.array(data.draw(st.lists(st.floats(-1e6, 1e6), min_size=g.dof, max_size=g.dof)))
    q_prev = h.setpoint(group)
    v_prev = np.zeros(g.dof)
    for _ in range(8):
        h.offer(group, target)
        for _ in range(25):
            f = h.tick()
            q = f.setpoint(group)
            assert np.all(q >= g.lower - 1e-12) and np.all(q <= g.upper + 1e-12)
            v = (q - q_prev) / DT
            assert np.all(np.abs(v) <= g.max_velocity * (1 + 1e-9) + 1e-9)
            # The last tick of an approach may brake up to 15 % harder (time discretisation).
            assert np.all(np.abs(v - v_prev) <= g.max_acceleration * DT * 1.15 + 1e-9)
            q_prev, v_prev = q.copy(), v
        f.assert_measured_in_limits(group, g)


def _follower_time(h: Harness) -> float:
    """The follower's own clock: simulated time for MuJoCo, the (synthetic) wall clock else."""
    d = getattr(h.bridge.follower, "d", None)
    return float(d.time) if d is not None else h.now


@pytest.mark.parametrize("late", [1, 5, 30])
def test_late_ticks_move_the_robot_at_its_limits_in_its_own_time(harness, late):
    """Ticks `late` x the nominal period apart: each tick's setpoint step is at most max
    velocity times the time the follower advances over it (MuJoCo takes at most 10 physics
    steps a tick, so 30x late it falls behind the wall clock: stepping by wall time would then
    move its joints 3x too fast in simulated time), and the fastest joint still gets to full
    speed (a late loop is no slow motion)."""
    h = harness
    _reset(h)
    h.now = time.monotonic()  # the clock setup() locked the simulation to (its first read)
    group = sorted(h.bridge.model.groups)[0]
    g = h.bridge.model.groups[group]
    q0 = h.setpoint(group)
    target = np.where(g.upper - q0 >= q0 - g.lower, g.upper, g.lower)
    j = int(np.argmax(np.abs(target - q0) / g.max_velocity))
    peak = 0.0
    start = _follower_time(h)
    while _follower_time(h) - start < 0.4:  # 0.4 s of the follower's time: past the acceleration
        h.offer(group, target)
        q_before, t_before = h.setpoint(group), _follower_time(h)
        h.now += late * DT - DT
        h.tick()
        advanced = _follower_time(h) - t_before
        step = np.abs(h.setpoint(group) - q_before)
        assert np.all(step <= g.max_velocity * advanced * (1 + 1e-9) + 1e-9), (step, advanced)
        peak = max(peak, step[j] / advanced / g.max_velocity[j])
    assert peak > 0.99, peak


def test_stale_command_holds(harness):
    h = harness
    _reset(h)
    h.now = time.monotonic()  # the clock setup() locked the simulation to (its first read)
    group = sorted(h.bridge.model.groups)[0]
    g = h.bridge.model.groups[group]
    target = g.clamp(h.q(group) + 1.0)
    h.offer(group, target)
    # moving, the command still fresh: 0.09 s old, inside bus.command_timeout (0.1 s); at
    # exactly 0.1 s the clock's rounding decides (h.now is time.monotonic(), not a round number)
    h.tick(int(0.09 / DT))
    assert h.bridge.gates[group].state() == "tracking"
    h.tick(int(0.06 / DT) + 2)  # now stale
    assert h.bridge.gates[group].state() == "holding"
    h.tick(int(1.0 / DT))
    held = h.q(group).copy()
    h.tick(int(1.0 / DT))
    np.testing.assert_allclose(h.q(group), held, atol=1e-12)
    assert np.any(np.abs(held - target) > 0.1), "a stale command must not be followed to its target"
    assert h.bridge.report()[group]["state"] == "holding"


def test_out_of_limit_command_is_clamped_and_counted(harness):
    h = harness
    _reset(h)
    group = h.cfg.robot.head_group  # light enough for a physics follower to reach every limit
    g = h.bridge.model.groups[group]
    h.offer(group, g.upper + 5.0)
    assert h.bridge.gates[group].counters.clamped == 1
    for _ in range(400):
        h.offer(group, g.upper + 5.0)
        h.tick(5)
    np.testing.assert_allclose(h.setpoint(group), g.upper, atol=1e-6)
    h.assert_measured_in_limits(group, g)


def test_base_rejects_nan_and_clamps_distance(harness):
    h = harness
    _reset(h)
    gate = h.bridge.base_gate
    pose = h.base_pose.copy()
    assert not gate.offer(h.stamped(BaseCommand(x=float("nan"), y=0.0, yaw=0.0)), pose, h.now)
    h.tick(100)
    np.testing.assert_allclose(h.base_pose, pose, rtol=0, atol=1e-9)  # (a physics base holds to rounding)
    base_cfg = h.cfg.robot.base
    prev = pose.copy()
    for _ in range(200):
        gate.offer(h.stamped(BaseCommand(x=100.0, y=0.0, yaw=0.0)), h.base_pose, h.now)
        f = h.tick()
        speed = np.hypot(*(f.base_pose[:2] - prev[:2])) / DT
        assert speed <= base_cfg.max_linear_velocity * (1 + 1e-9)
        prev = f.base_pose.copy()
    assert gate.counters.clamped > 0
