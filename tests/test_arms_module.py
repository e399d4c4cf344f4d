"""The arms module: mapping, engage and calibration pieces, and the module end to end in real
processes (bridge + arms with its own emulator + scripted hand)."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from modpack.bus.messages import JointState
from modpack.config import compose
from modpack.modules.arms import calibration
from modpack.modules.arms.engage import EngageRefused, Ramp, check_engage
from modpack.modules.arms.mapping import ArmMapping, mirror_signs, nearest_quarter_turn, unwrap_offsets
from modpack.runtime.plan import plan_teleop


def _mapping(n=3):
    return ArmMapping(direction=np.array([1.0, -1.0, 1.0])[:n], zero_offset=np.array([math.pi, 0.5 * math.pi, 0.0])[:n],
                      follower_sign=np.array([1.0, 1.0, -1.0])[:n], follower_offset=np.zeros(n),
                      gripper_open=0.0, gripper_closed=0.6, gripper_lower=0.0, gripper_upper=0.08)


def test_mapping_round_trip_and_gripper():
    m = _mapping()
    q = np.array([0.3, -0.2, 1.0])
    np.testing.assert_allclose(m.leader_q(m.servo_angle(q)), q)
    np.testing.assert_allclose(m.leader_from_follower(m.follower_q(q)), q)
    assert m.gripper(0.0)[0] == pytest.approx(0.08) and m.gripper(0.6)[0] == pytest.approx(0.0)
    assert m.gripper(5.0)[0] == pytest.approx(0.0) and m.gripper(float("nan"))[0] == pytest.approx(0.08)


def test_mirror_signs_for_the_rby1m_left_arm():
    leader = ([-3.14, -3.14, -3.14], [3.14, 0.017, 0.017])
    follower_left = ([-3.14, -0.017, -3.14], [3.14, 3.14, 0.017])
    np.testing.assert_array_equal(mirror_signs(*leader, *follower_left), [1, -1, 1])


def test_offsets_nearest_quarter_turn_and_power_cycle_unwrap():
    known = np.array([0.0, 1.0, -0.5])
    servo = np.array([math.pi + 0.03, -1.0 + 0.5 * math.pi - 0.02, -0.5])
    offsets = calibration.offsets_from_pose(servo, [1, -1, 1], known)
    np.testing.assert_allclose(offsets, [math.pi, 0.5 * math.pi, 0.0])
    m = _mapping()
    m.zero_offset = offsets
    # after a power cycle joint 1 reads one turn further: the offset follows, the joint does not jump
    q = m.leader_q(servo)
    shifted = servo + np.array([2 * math.pi, 0.0, 0.0])
    fixed = unwrap_offsets(m, shifted, [-1.0, -2.0, -2.0], [1.0, 2.0, 2.0])
    np.testing.assert_allclose(fixed.leader_q(shifted), q)
    assert list(fixed.turn_shifts) == [1, 0, 0]
    assert nearest_quarter_turn(1.5) == pytest.approx(0.5 * math.pi)


def test_calibration_file_round_trip_and_swap_detection(tmp_path, monkeypatch):
    path = calibration.calibration_path(str(tmp_path), "arx5_6dof")
    servos = ({"id": 1, "model": 1200},)
    cals = {"left_arm": calibration.ArmCalibration(_mapping(), "/dev/ttyUSB0", "FTA", servos),
            "right_arm": calibration.ArmCalibration(_mapping(), "/dev/ttyUSB1", "FTB", servos)}
    calibration.save(path, "arx5_6dof", cals)
    back = calibration.load(path, "arx5_6dof", 3)
    np.testing.assert_allclose(back["left_arm"].mapping.zero_offset, cals["left_arm"].mapping.zero_offset, atol=1e-6)
    monkeypatch.setattr(calibration, "adapter_serial", lambda port: "FTB")  # the right arm's adapter on the left port
    with pytest.raises(calibration.CalibrationError, match="are the arms swapped"):
        calibration.check_hardware("left_arm", back["left_arm"], "/dev/ttyUSB0", list(servos), back)
    with pytest.raises(calibration.CalibrationError, match="not 'rby1m_7dof'"):
        calibration.load(path, "rby1m_7dof", 3)


def test_engage_refuses_naming_joint_and_gap_then_ramps():
    with pytest.raises(EngageRefused, match=r"left_arm: leader joint2 is 0.50 rad \(29 deg\) from the follower"):
        check_engage("left_arm", ["joint1", "joint2"], np.array([0.0, 1.0]), np.array([0.1, 0.5]), 0.35)
    with pytest.raises(EngageRefused):
        check_engage("left_arm", ["joint1"], np.array([np.nan]), np.array([0.0]), 0.35)
    check_engage("left_arm", ["joint1", "joint2"], np.array([0.0, 1.0]), np.array([0.1, 0.8]), 0.35)
    ramp = Ramp(np.zeros(2), 2.0, t0=10.0)
    leader = np.array([0.2, -0.2])
    np.testing.assert_allclose(ramp.command(leader, 10.0), 0.0)
    assert 0.0 < ramp.command(leader, 11.0)[0] < 0.2
    np.testing.assert_allclose(ramp.command(leader, 12.0), leader)


def test_arms_owns_the_arm_streams_and_haptics_runs_no_process():
    cfg = compose(["robot=rby1m", "modules=[arms,haptics]", "operator=scripted"])
    specs = plan_teleop(cfg)
    assert [s.name for s in specs] == ["bridge", "arms", "operator"]
    assert "left_arm" not in specs[-1].options["drive"] and "neck" in specs[-1].options["drive"]


def _teleop(port, *extra, duration=9):
    return subprocess.run(
        [sys.executable, "-m", "modpack.cli.main", "teleop", "robot=arx5", "modules=[arms]", "operator=scripted",
         f"duration={duration}", "dashboard=false", f"bus.listen=[tcp/127.0.0.1:{port}]", *extra],
        capture_output=True, text=True, timeout=150)


@pytest.mark.slow
def test_teleop_with_emulated_leaders_moves_the_follower(port):
    """modpack teleop robot=arx5 modules=[arms] operator=scripted with leader.backend=sim: the
    module starts its emulators, the scripted hand moves the leaders, the follower follows."""
    from tests.conftest import sample_teleop

    proc, seen, out, err = sample_teleop(
        "arx5", port,
        ["modules=[arms]", "operator=scripted", "duration=12", "modules.arms.ramp_time=1.0",
         "modules.arms.comm_retries=10"],  # the shared test machine can starve the emulator for a while
        {"follower": ("state/left_arm", JointState), "leader": ("leader/left_arm", JointState)}, timeout=60)
    assert proc.returncode == 0, out + err
    assert "stopped: duration reached" in out
    arms_row = next(line for line in out.splitlines() if line.startswith("│ arms"))
    assert "tracking" in arms_row
    f = np.array([np.asarray(m.position) for m in seen["follower"]])
    lq = np.array([np.asarray(m.position) for m in seen["leader"]])
    assert len(f) > 20
    assert np.max(np.abs(f - f[0])) > 0.05  # the follower moved
    # after the ramp the follower tracks the (moving) leader: median gap over the last samples
    tail = slice(len(f) // 2, None)
    assert np.median(np.max(np.abs(f[tail] - lq[tail]), axis=1)) < 0.15


@pytest.mark.slow
def test_engage_refused_stops_the_run_with_the_joint_named(port):
    proc = _teleop(port, "modules.arms.engage_threshold=0.0001", duration=20)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    text = " ".join(proc.stdout.split())  # the console wraps long lines
    assert "stopped: arms failed" in text, text
    # the arm and its joint, with the gap and the limit
    assert re.search(r"FAILED arms: (left|right)_arm: leader joint \d+ \(\w+\) is \d+\.\d\d rad \(\d+ deg\) "
                     r"from the follower \(leader [+-]\d+\.\d\d, follower [+-]\d+\.\d\d; limit 0\.00 rad\)", text), text
