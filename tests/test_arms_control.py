"""The arms torque law: the physics hold-vs-fall check, the current clip for any input
(hypothesis, NaN/inf included), and the haptic term's direction, rate limit and arm scale."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from modpack.leader.bench import hold_drift
from modpack.leader.dxl import load_motors
from modpack.modules.arms.control import ArmController, HapticTerm, JointLimits, LeaderModel
from modpack.paths import leader_arms_dir

LEADERS = ["arx5_6dof", "rby1m_7dof"]


@pytest.mark.slow
@pytest.mark.parametrize("leader", LEADERS)
def test_gravity_compensation_holds_and_without_it_the_arm_falls(leader):
    motors = load_motors(leader_arms_dir() / leader)
    actuated = np.array([j.actuated for j in motors.joints])
    held = hold_drift(leader, poses=4, seconds=5.0, seed=1)
    worst = np.max([r.drift_deg for r in held], axis=0)
    assert np.all(worst < 2.0), f"drift per joint (deg) with compensation: {worst.round(2)}"
    fallen = hold_drift(leader, poses=2, seconds=5.0, gravity=False, seed=1)
    assert all(np.max(r.drift_deg[actuated]) > 10.0 for r in fallen)


@pytest.fixture(scope="module")
def rby():
    motors = load_motors(leader_arms_dir() / "rby1m_7dof")
    return motors, LeaderModel(motors.urdf)


@functools.lru_cache(maxsize=None)
def _table(name):
    from modpack.config import compose

    return compose(["robot=rby1m"]).gains.leader_arms[name]


def _limits(motors, contact=True):
    table = _table(motors.name)
    n = motors.dof
    return JointLimits.build([j.actuated for j in motors.joints], [j.torque_per_current for j in motors.joints],
                             list(table.current_limit_ma)[:n], list(table.contact_current_limit_ma)[:n] if contact else [],
                             list(table.damping)[:n])


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                          st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0]))


@settings(max_examples=300, deadline=None)
@given(q=arrays(np.float64, 7, elements=finite_or_not), qd=arrays(np.float64, 7, elements=finite_or_not),
       wrench=arrays(np.float64, 6, elements=finite_or_not), dt=st.floats(0, 1, allow_nan=False),
       gain=st.floats(0, 1.5), steps=st.integers(1, 4))
def test_current_never_exceeds_the_configured_limit(rby, q, qd, wrench, dt, gain, steps):
    motors, model = rby
    limits = _limits(motors)
    ctl = ArmController(model, limits, alpha=0.9, gain=gain,
                        haptic=HapticTerm(motors.dof, 5.0, 2.0, 1000.0))
    for _ in range(steps):
        current = ctl.step(q, qd, dt, wrench)
        assert np.all(np.isfinite(current))
        assert np.all(np.abs(current) <= limits.total_limit_ma + 1e-9)
        assert np.all(current[~limits.actuated] == 0.0)
    assert np.all(np.isfinite(ctl.tau_c))
    bad_reading = not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)))
    if bad_reading:
        assert ctl.rejected >= steps  # rejected, not passed on: the filters never saw it
        assert ctl.inter is None


@settings(max_examples=100, deadline=None)
@given(q=arrays(np.float64, 7, elements=st.floats(-3, 3)))
def test_gravity_current_is_clipped_per_joint_without_haptics(rby, q):
    motors, model = rby
    limits = _limits(motors, contact=False)
    ctl = ArmController(model, limits, gain=1.5)
    current = ctl.step(q, np.zeros(7), 0.002)
    assert np.all(np.abs(current) <= limits.gravity_limit_ma + 1e-9)


def test_non_finite_reading_keeps_the_last_command(rby):
    motors, model = rby
    ctl = ArmController(model, _limits(motors))
    q = np.array([0.0, -0.5, 0.0, -1.0, 0.0, 0.5, 0.0])
    good = ctl.step(q, np.zeros(7), 0.002)
    again = ctl.step(np.full(7, np.nan), np.zeros(7), 0.002)
    np.testing.assert_array_equal(good, again)
    assert ctl.rejected == 1


def test_push_on_the_follower_gives_a_leader_torque_opposing_it(rby):
    """The environment pushes the follower's hand down (-z): the leader's tip is pushed down
    too, i.e. against an operator pressing the follower into the surface; the work the haptic
    torque does along the push direction is positive."""
    motors, model = rby
    q = np.array([0.0, -0.3, 0.0, -1.2, 0.0, 0.6, 0.0])
    J = model.jacobian(q)
    haptic = HapticTerm(7, gain=1.0, arm_scale=1.0, rate_limit=1e6)
    push = np.array([0.0, 0.0, -10.0, 0.0, 0.0, 0.0])
    tau = haptic.step(J, push, dt=0.002)
    assert tau @ (np.linalg.pinv(J[:3]) @ np.array([0.0, 0.0, -1.0])) > 0  # the torque moves the tip along the push
    np.testing.assert_allclose(tau, J.T @ push)
    # the leader's tip is pushed down too: the joints moving along the torque move the tip down
    tip_velocity = J[:3] @ tau
    assert tip_velocity[2] < 0, tip_velocity


def test_haptic_rate_limit_and_arm_scale(rby):
    motors, model = rby
    q = np.array([0.0, -0.3, 0.0, -1.2, 0.0, 0.6, 0.0])
    J = model.jacobian(q)
    push = np.array([0.0, 0.0, -40.0, 0.0, 0.0, 0.0])
    left = HapticTerm(7, gain=1.0, arm_scale=0.8, rate_limit=50.0)
    right = HapticTerm(7, gain=1.0, arm_scale=1.0, rate_limit=50.0)
    dt = 0.002
    previous = np.zeros(7)
    for _ in range(2000):
        tau = left.step(J, push, dt)
        assert np.all(np.abs(tau - previous) <= 50.0 * dt + 1e-12)  # never faster than 50 N m/s
        previous = tau.copy()
        right.step(J, push, dt)
    np.testing.assert_allclose(left.tau, 0.8 * J.T @ push, atol=1e-9)  # settles at the scaled value
    np.testing.assert_allclose(left.tau, 0.8 * right.tau, atol=1e-9)
    # a NaN wrench counts as no wrench: the torque winds down at the rate limit
    before = left.tau.copy()
    after = left.step(J, np.full(6, np.nan), dt)
    assert left.rejected == 1
    assert np.all(np.abs(after - before) <= 50.0 * dt + 1e-12)
    assert np.linalg.norm(after) < np.linalg.norm(before)
