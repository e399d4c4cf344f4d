"""`predicted_wire_ms`: the sync write carries Goal Current for each arm's own actuated joints
(counted here from motors.yaml itself), not a fixed four."""

from __future__ import annotations

import pytest
import yaml

from modpack.leader.bench import predicted_wire_ms
from modpack.leader.dxl import load_motors
from modpack.paths import leader_arms_dir


def _counts(name: str) -> tuple[int, int]:
    raw = yaml.safe_load((leader_arms_dir() / name / "motors.yaml").read_text())
    actuated = sum(r["control_mode"] == "current" for r in raw["joints"])
    return len(raw["joints"]) + (1 if raw.get("gripper") else 0), actuated


def _bytes(servos: int, actuated: int) -> int:
    # Fast Sync Read: instruction 14 + n, answer 8 + 14 n; sync write 14 + 3 per actuated joint
    return (14 + servos) + (8 + 14 * servos) + (14 + 3 * actuated)


@pytest.mark.parametrize("name,servos,actuated", [("arx5_6dof", 7, 4), ("rby1m_7dof", 8, 5)])
def test_wire_time_counts_the_arms_own_actuated_servos(name, servos, actuated):
    assert _counts(name) == (servos, actuated)  # the files say so (gripper read, never in the write)
    w = predicted_wire_ms(load_motors(leader_arms_dir() / name))
    assert w["write_bytes"] == 14 + 3 * actuated
    assert w["read_bytes"] + w["write_bytes"] == _bytes(servos, actuated)
    assert w["wire_ms"] == pytest.approx(_bytes(servos, actuated) * 10 / 4_000_000 * 1e3)
    assert predicted_wire_ms(servos, actuated=actuated) == w


def test_rby1m_write_is_five_goal_currents_not_four():
    w = predicted_wire_ms(load_motors(leader_arms_dir() / "rby1m_7dof"))
    assert w["write_bytes"] == 29 and w["read_bytes"] + w["write_bytes"] == 171
    assert w["write_bytes"] != 14 + 3 * 4  # what the old hard-coded actuated=4 gave (168 bytes)


def test_a_servo_count_alone_is_refused():
    with pytest.raises(TypeError, match="actuated"):
        predicted_wire_ms(8)


def test_the_factory_return_delay_is_waited_once_by_fast_sync_read_and_per_servo_by_the_plain_one():
    motors = load_motors(leader_arms_dir() / "arx5_6dof")  # 7 servos
    assert predicted_wire_ms(motors)["delay_ms"] == 0.0  # Return Delay Time 0, as the driver sets it
    fast, plain = (predicted_wire_ms(motors, fast=f, return_delay_us=500.0) for f in (True, False))
    assert fast["delay_ms"] == pytest.approx(0.5) and plain["delay_ms"] == pytest.approx(3.5)
    assert fast["with_latency_ms"] == pytest.approx(fast["wire_ms"] + 1.0 + 0.5)
