"""End to end with real processes: `modpack teleop` on both robots, and bad commands sent
over the bus to a running bridge."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from modpack.bus import Bus, BusSettings
from modpack.bus.messages import JointCommand, JointState
from modpack.config import compose
from modpack.runtime.supervisor import ProcessSpec, Supervisor
from tests.conftest import wait_for, wait_for_stream

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("robot", ["arx5", "rby1m"])
def test_teleop_scripted_runs_and_summarises(robot, port):
    proc = subprocess.run(
        [sys.executable, "-m", "modpack.cli.main", "teleop", f"robot={robot}", "operator=scripted", "duration=4",
         f"bus.listen=[tcp/127.0.0.1:{port}]"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    assert "stopped: duration reached" in out
    for stream in ("cmd/left_arm", "state/right_arm", "cmd/base", "camera/"):
        assert stream in out
    assert "FAILED" not in out


def test_bad_commands_over_the_bus_never_move_the_follower(port):
    cfg = compose(["robot=arx5", f"bus.listen=[tcp/127.0.0.1:{port}]"])
    seen = {}

    def probe(sup: Supervisor) -> None:
        if sup.phase != "running" or seen.get("done"):
            return
        seen["done"] = True
        settings = BusSettings(robot="arx5", listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])
        with Bus(settings, "attacker") as bus:
            state = bus.subscribe("state/left_arm", JointState)
            cmd = bus.publisher("cmd/left_arm", JointCommand)
            wait_for(lambda: state.latest is not None)
            wait_for(lambda: cmd._pub.matching_status.matching)  # the bridge's subscription is known here
            start = np.asarray(state.latest.position).copy()
            bad = [np.full(6, np.nan), np.array([np.inf, 0, 0, 0, 0, 0]), np.zeros(5), np.zeros(7)]
            for _ in range(50):
                for position in bad:
                    cmd.put(JointCommand(position=position, gripper=np.array([0.01])))
                time.sleep(0.01)
            # the bridge has judged all 200 (its periodic status says so), and sent a state since
            wait_for(lambda: sup.bridge_report.get("left_arm", {}).get("rejected", 0) >= 200)
            count = state.stats.count
            wait_for(lambda: state.stats.count > count)
            seen["moved"] = float(np.max(np.abs(np.asarray(state.latest.position) - start)))
        sup.request_stop("probe done")

    sup = Supervisor(cfg, [ProcessSpec("bridge", "modpack.bridge.bridge:Bridge")], on_tick=probe)
    report = sup.run(duration=30)
    assert report.ok, report.failures
    assert seen["moved"] == 0.0
    assert report.bridge["left_arm"]["rejected"] == 200
    assert report.bridge["left_arm"]["accepted"] == 0


def test_remote_bridge_over_explicit_endpoint(port):
    """The robot-PC split: `modpack bridge` listens, teleop connects to it with bus.connect."""
    bridge = subprocess.Popen(
        [sys.executable, "-m", "modpack.cli.main", "bridge", "robot=arx5", f"bus.listen=[tcp/127.0.0.1:{port}]"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        # teleop starts once the bridge runs (it publishes the follower's state)
        assert wait_for_stream("arx5", port, "state/left_arm", JointState), "the bridge never published"
        proc = subprocess.run(
            [sys.executable, "-m", "modpack.cli.main", "teleop", "robot=arx5", "operator=scripted", "duration=3",
             "robot.bridge.remote=true", "bus.listen=[tcp/127.0.0.1:0]", f"bus.connect=[tcp/127.0.0.1:{port}]"],
            capture_output=True, text=True, timeout=120,
        )
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "processes: operator" in proc.stdout
        state_rows = [line for line in proc.stdout.splitlines() if "state/left_arm " in line and "operator" in line]
        assert state_rows, proc.stdout
        received = int(state_rows[0].split("│")[5])
        assert received > 100
    finally:
        bridge.send_signal(2)
        out, _ = bridge.communicate(timeout=30)
    assert bridge.returncode == 0
    assert "cmd/left_arm" in out  # the bridge heard the remote operator
