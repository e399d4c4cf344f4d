"""End to end with real processes: `modpack teleop` on both robots, and bad commands sent
over the bus to a running bridge."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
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


def _client_settings(port: int) -> BusSettings:
    return BusSettings(robot="arx5", listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])


def _left_arm_link(bus: Bus):
    """(state subscription, command publisher) of the left arm, once the bridge is heard and hears."""
    state = bus.subscribe("state/left_arm", JointState)
    cmd = bus.publisher("cmd/left_arm", JointCommand)
    wait_for(lambda: state.latest is not None)
    wait_for(lambda: cmd._pub.matching_status.matching)  # the bridge's subscription is known here
    return state, cmd


def test_bad_commands_over_the_bus_never_move_the_follower(port):
    cfg = compose(["robot=arx5", f"bus.listen=[tcp/127.0.0.1:{port}]"])
    seen = {}

    def probe(sup: Supervisor) -> None:
        if sup.phase != "running" or seen.get("done"):
            return
        seen["done"] = True
        with Bus(_client_settings(port), "attacker") as bus:
            state, cmd = _left_arm_link(bus)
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


HOLD_GAP = 0.05  # s, the longest pause between the operator's commands for it to count as holding (bus.command_timeout: 0.1 s)


def test_replayed_stale_and_forged_commands_never_move_the_follower(port):
    """Issue 16: a command captured off cmd/left_arm and replayed 500 times during a run was
    accepted 500/500 and the follower went back to the replayed pose; stamps of 0 s and +1e6 s
    were accepted; forged sequence numbers pushed the dropped counter to 483,999,780,080.
    Here the operator (the test's own bus session) drives the arm to A, then to B and holds it
    there, while an attacker with a raw zenoh session replays the captured A command (its
    bytes and its sender's name), sends it under its own name, and forges stamps and numbers."""
    import zenoh

    from modpack.bus import codec
    from modpack.bus.session import zenoh_config

    cfg = compose(["robot=arx5", f"bus.listen=[tcp/127.0.0.1:{port}]"])
    seen: dict = {}

    def attack(sup: Supervisor) -> None:
        if sup.phase != "running" or seen.get("done"):
            return
        seen["done"] = True
        settings = _client_settings(port)
        with Bus(settings, "operator") as bus:
            raw = zenoh.open(zenoh_config(settings))
            captured = []
            key = bus.key("cmd/left_arm")
            tap = raw.declare_subscriber(key, lambda s: captured.append((s.payload.to_bytes(), s.attachment.to_bytes())))
            state, cmd = _left_arm_link(bus)
            home = np.asarray(state.latest.position).copy()
            a, b = home.copy(), home.copy()
            a[0] += 0.3
            b[0] -= 0.3

            def drive(target, seconds):
                until = time.monotonic() + seconds
                while time.monotonic() < until:
                    cmd.put(JointCommand(position=target, gripper=np.array([0.01])))
                    time.sleep(0.01)

            drive(a, 2.0)  # the operator drives to A (0.3 rad at the joint's speed limit) ...
            payload, source = captured[-1]  # ... and the attacker keeps a copy of a command to A
            forged = JointCommand(position=a, gripper=np.array([0.01]))
            pub = raw.declare_publisher(key)
            for attempt in range(1, 4):
                # A round counts only if the operator held B throughout: a host that stalls the
                # operator's sending past bus.command_timeout hands the stream to the next
                # sender by design (a restarted module takes over), and the attacker is one.
                drive(b, 2.5)  # then to B
                seen["at_b"], seen["b"] = float(np.asarray(state.latest.position)[0]), float(b[0])
                stop = threading.Event()
                worst = [0.0]

                def watch():
                    while not stop.is_set():
                        worst[0] = max(worst[0], abs(float(np.asarray(state.latest.position)[0]) - seen["at_b"]))
                        time.sleep(0.002)

                watcher = threading.Thread(target=watch, daemon=True)
                watcher.start()
                until = time.monotonic() + 2.0
                sent, held = 0, []
                while sent < 500 or time.monotonic() < until:  # the operator holds B meanwhile
                    cmd.put(JointCommand(position=b, gripper=np.array([0.01])))
                    held.append(time.monotonic())
                    if sent < 500:
                        pub.put(payload, attachment=source)  # the capture, replayed as it was
                        pub.put(payload, attachment=b"attacker@0000")  # the same under another name
                        for seq, stamp in ((cmd.seq + 1, 0.0), (cmd.seq + 1, time.monotonic() + 1e6), (483_999_780_080 + sent, time.monotonic())):
                            forged.seq, forged.stamp = seq, stamp
                            pub.put(codec.encode(forged), attachment=source)
                        sent += 1
                    time.sleep(0.004)
                stop.set()
                watcher.join(1)
                seen["worst"], seen["rounds"] = worst[0], attempt
                seen["operator_gap"] = float(np.diff(held).max())
                if seen["operator_gap"] < HOLD_GAP:
                    break
            wait_for(lambda: sup.bridge_report.get("left_arm", {}).get("rejected", 0) >= 500 * 3)
            tap.undeclare()
            pub.undeclare()
            raw.close()
        sup.request_stop("attack done")

    sup = Supervisor(cfg, [ProcessSpec("bridge", "modpack.bridge.bridge:Bridge")], on_tick=attack)
    report = sup.run(duration=60)
    assert report.ok, report.failures
    assert abs(seen["at_b"] - seen["b"]) < 0.02, seen  # the operator's commands got there ...
    assert seen["operator_gap"] < HOLD_GAP, seen  # the host let the operator hold B in one of three rounds
    assert seen["worst"] < 0.02, seen  # ... and nothing the attacker sent moved it back toward A (0.6 rad away)
    rejected = report.bridge["left_arm"]["rejected"]
    assert rejected >= 500 * 3, report.bridge  # replay, second sender, stamp 0 (the others may land as one of these)
    received = json.loads(report.stats["bridge"].streams)["received"]["cmd/left_arm"]
    print(f"follower moved {seen['worst']:.4f} rad toward the replayed pose (round {seen['rounds']}, the operator's "
          f"longest pause {seen['operator_gap'] * 1e3:.0f} ms); bridge: {report.bridge['left_arm']}; "
          f"cmd/left_arm dropped {received['dropped']}, out of order {received['out_of_order']}")
    assert received["dropped"] < 50, received  # no forged number shows as loss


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
            # 6 s: a loaded host's start-up ate 2 of a 3 s run (98 states received, make test-loaded run 3)
            [sys.executable, "-m", "modpack.cli.main", "teleop", "robot=arx5", "operator=scripted", "duration=6",
             "robot.bridge.remote=true", "bus.listen=[tcp/127.0.0.1:0]", f"bus.connect=[tcp/127.0.0.1:{port}]"],
            capture_output=True, text=True, timeout=120,
        )
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "processes: operator" in proc.stdout
        state_rows = [line for line in proc.stdout.splitlines() if "state/left_arm " in line and "operator" in line]
        assert state_rows, proc.stdout
        received = int(state_rows[0].split("│")[5])
        assert received > 100, state_rows[0]  # more than 1 s of the bridge's 100 Hz state: a stream, not a message
    finally:
        bridge.send_signal(2)
        out, _ = bridge.communicate(timeout=30)
    assert bridge.returncode == 0
    assert "cmd/left_arm" in out  # the bridge heard the remote operator
