"""`modpack calibrate arms` against the emulated servo bus: quarter-turn offsets recovered,
a file the arms module accepts, a pose too far off refused."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from modpack.config import compose
from modpack.modules.arms import calibrate, calibration
from modpack.modules.arms import setup as arms_setup

pytestmark = pytest.mark.slow


def _cfg(tmp_path):
    return compose(["robot=arx5", "modules=[arms]", f"modules.arms.calibration_dir={tmp_path}"])


def test_recovers_quarter_turn_mounting(tmp_path):
    cfg = _cfg(tmp_path)
    motors = arms_setup.load_leader(cfg)
    turns = {"left_arm": [1, 0, -1, 2, 0, 1], "right_arm": [0, 3, 0, -2, 1, 0]}
    mounting = {arm: {"direction": [1] * motors.dof, "offset": [t * np.pi / 2 for t in ts], "turns": [0] * motors.dof}
                for arm, ts in turns.items()}
    emulator, ports = calibrate.sim_ports(cfg, mounting)
    try:
        asked = []
        results = calibrate.calibrate(cfg, ports, asked.append)
        path = calibrate.save(cfg, ports, results, motors)
    finally:
        emulator.stop()
    assert asked and "pose shown" in asked[0]
    for arm, ts in turns.items():
        np.testing.assert_allclose(results[arm].mapping.zero_offset, np.array(ts) * np.pi / 2, atol=1e-9)
    loaded = calibration.load(path, motors.name, motors.dof)
    np.testing.assert_allclose(loaded["left_arm"].mapping.zero_offset, np.array(turns["left_arm"]) * np.pi / 2, atol=1e-6)
    assert [s["id"] for s in loaded["left_arm"].servos] == [r.bus_id for r in motors.servos]


def test_pose_far_from_shown_is_refused(tmp_path):
    cfg = _cfg(tmp_path)
    motors = arms_setup.load_leader(cfg)
    # Servo 2 mounted 40 degrees off any quarter turn: the operator cannot be holding the pose shown.
    offsets = [0.0, np.radians(40), 0.0, 0.0, 0.0, 0.0]
    mounting = {arm: {"direction": [1] * motors.dof, "offset": offsets, "turns": [0] * motors.dof}
                for arm in ("left_arm", "right_arm")}
    emulator, ports = calibrate.sim_ports(cfg, mounting)
    try:
        with pytest.raises(calibration.CalibrationError, match=r"joint joint2 is [+-](3[5-9]|4[0-5]) deg from the pose shown"):
            calibrate.calibrate(cfg, ports, lambda message: None)
    finally:
        emulator.stop()
    assert not calibration.calibration_path(str(tmp_path), motors.name).exists()


def test_cli_writes_the_file(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", "calibrate", "arms", "robot=arx5", "--yes",
                           "leader_arm.backend=sim", f"modules.arms.calibration_dir={tmp_path}"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (tmp_path / "arx5_6dof.yaml").is_file()
    assert "offsets (quarter turns) [0, 0, 0, 0, 0, 0]" in proc.stdout


@pytest.mark.parametrize("backend", ["leader_arm.backend=dynamixel", "leader_arm.backend=auto"])
def test_cli_real_backend_without_ports_is_one_line(tmp_path, backend):
    """operator=hardware (the default) means the real leader arms, whose ports have no default."""
    proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", "calibrate", "arms", "robot=arx5", "--yes",
                           backend, f"modules.arms.calibration_dir={tmp_path}"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "set the serial port of left_arm" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
