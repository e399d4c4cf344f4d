"""A simulated world reset (`sim/reset`) puts the follower at its seed's start pose under the
bridge; the bridge must then hold it there. It kept the hold it had taken before the reset, and
drove the robot back toward its pre-reset pose: in `modpack deploy --replay`, whose player
sends nothing between rollouts, the first rollout's base went 4.6 cm back to the boot world's
start before the episode opened, and the whole replay ran that far off the recorded stance
(both base anchors failed that seed). Stepped tick by tick on MuJoCo physics."""

from __future__ import annotations

import numpy as np
import pytest

from modpack.bus import keys
from modpack.bus.messages import SimReset
from tests.test_bridge_safety import Harness


@pytest.fixture
def world():
    h = Harness("arx5", "mujoco", task="cloth")
    yield h
    h.close()


def reset(h: Harness, seed: int) -> None:
    h.bridge._requests.append((keys.SIM_RESET, SimReset(seed=seed)))  # as the bus callback queues it
    h.tick()


def planar(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.hypot(*(np.asarray(a)[:2] - np.asarray(b)[:2])))


def test_after_a_reset_the_robot_holds_where_the_reset_put_it(world):
    h = world
    h.tick(250)  # nothing commanded: the gates hold the boot world's start (seed 0)
    boot_base = h.base_pose.copy()
    home = h.q("right_arm").copy()
    away = home + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    for _ in range(500):  # the operator moves the right arm, then lets go: a hold at `away`
        h.offer("right_arm", away)
        h.tick()
    h.tick(150)
    assert np.abs(h.q("right_arm") - away).max() < 0.02
    assert h.bridge.gates["right_arm"].holding and h.bridge.base_gate.holding

    reset(h, seed=1)
    start_base, start_arm = h.base_pose.copy(), h.q("right_arm").copy()
    assert planar(start_base, boot_base) > 0.02, "seed 1 starts the base elsewhere: the test would show nothing"
    assert np.abs(start_arm - home).max() < 0.02, "the reset put the arm home"
    h.tick(500)  # 1 s with nothing commanded
    base, arm = h.base_pose, h.q("right_arm")
    assert planar(base, start_base) < 0.002 and abs(base[2] - start_base[2]) < 0.005, \
        f"the base moved {planar(base, start_base) * 100:.1f} cm from where the reset put it (back toward {boot_base})"
    assert np.abs(arm - start_arm).max() < 0.01, f"the arm moved back toward its pre-reset hold: {arm - start_arm}"


def test_a_command_after_the_reset_is_tracked_from_the_new_pose(world):
    """The gates forget only targets: the next command drives the robot, within the usual limits."""
    h = world
    h.tick(50)
    reset(h, seed=2)
    start = h.q("right_arm").copy()
    goal = start + np.array([0.0, 0.2, 0.0, 0.0, 0.0, 0.0])
    for _ in range(750):
        h.offer("right_arm", goal)
        h.tick()
    assert np.abs(h.q("right_arm") - goal).max() < 0.02
    assert h.bridge.gates["right_arm"].state() == "tracking"
