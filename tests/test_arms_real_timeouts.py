"""One end-to-end run at the servo bus settings real servos get: the defaults of comm_retries,
latency_timer (the packet timeout's USB latency allowance) and sync_read, none overridden.

With leader_arm.backend=sim the arms module allows its emulator 50 ms of latency
(module.SIM_LATENCY_MS) whatever latency_timer says, and the other end-to-end tests raise
comm_retries, so none of them runs under the packet timeout a real U2D2 gets. Here the
emulator is started by the test, and `modpack teleop` drives it as real hardware
(leader_arm.backend=dynamixel, its pseudo-terminals as leader_arm.ports): the packet timeout
is 2 * latency_timer + 2 ms plus the bytes' time, a failed transaction is retried
comm_retries times, and a stalled loop is a fault (ArmsModule.stall_is_fault)."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from modpack.cli.main import app
from modpack.config import compose
from modpack.modules.arms import calibrate
from modpack.modules.arms import setup as arms_setup
from modpack.modules.arms.config import ArmsModuleConfig


def _row(out: str, first: str) -> list[str]:
    """The cells of the summary table's row that starts with `first`."""
    line = next(line for line in out.splitlines() if re.match(rf"│ {re.escape(first)}\s+│", line))
    return [cell.strip() for cell in line.strip("│").split("│")]


@pytest.mark.slow  # the emulator and a 6 s teleop: real processes
def test_teleop_on_the_emulated_servos_at_the_real_bus_settings(tmp_path, port):
    cfg = compose(["robot=arx5", "modules=[arms]", "operator=scripted"])
    emulator, ports = calibrate.sim_ports(cfg)  # both leaders held still at the follower's home pose
    try:
        overrides = ["robot=arx5", "modules=[arms]", "leader_arm.backend=dynamixel",
                     f"leader_arm.ports.left_arm={ports['left_arm']}", f"leader_arm.ports.right_arm={ports['right_arm']}",
                     f"modules.arms.calibration_dir={tmp_path}"]
        real = compose(overrides)
        a, defaults = real.modules.arms, ArmsModuleConfig()
        assert arms_setup.leader_backend(real) == "dynamixel"  # latency_timer, not the emulator's 50 ms
        assert (a.comm_retries, a.latency_timer, a.sync_read, a.rate_hz) == (
            defaults.comm_retries, defaults.latency_timer, defaults.sync_read, defaults.rate_hz)
        # the real arms need a calibration: taken at the same settings
        result = CliRunner().invoke(app, ["calibrate", "arms", "--yes", *overrides])
        assert result.exit_code == 0, result.output
        proc = subprocess.run(
            [sys.executable, "-m", "modpack.cli.main", "teleop", *overrides, "duration=6", "dashboard=false",
             f"bus.listen=[tcp/127.0.0.1:{port}]"], capture_output=True, text=True, timeout=240)
    finally:
        emulator.stop()
    out, err = proc.stdout, proc.stderr
    assert proc.returncode == 0, out + err
    assert "stopped: duration reached" in out, out + err
    # The arms loop must not stall; the follower here is the kinematic simulation on this
    # machine, whose pauses the summary shows and counts no fault (runtime/stalls.py): `make
    # test-loaded` failed this test twice in eight runs on "bridge stalled 0.15 s (budget 0.1 s)"
    # with the arms at 475 Hz and nothing else wrong (the bridge held, as it should).
    for failure in ("does not answer", "tries in", "BusLost", "arms stalled", "Traceback"):
        assert failure not in out + err, out + err
    arms = _row(out, "arms")
    print(" | ".join(arms))  # shown with -rP: the rate it ran at, and whether Fast Sync Read held
    rate, target = float(arms[1]), float(arms[2])
    assert target == defaults.rate_hz
    assert rate >= target / 10, arms  # an order of magnitude of its rate, on a loaded shared machine
    sent, received = (int(x) for x in _row(out, "cmd/left_arm")[3:5])
    assert received == sent > 100, _row(out, "cmd/left_arm")  # it engaged and commanded the follower
