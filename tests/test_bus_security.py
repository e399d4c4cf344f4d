"""A bus only the operator's side can command (issue 16): the robot's bridge listens on TLS with
client certificates and zenoh's access control names the one machine that may publish cmd/*.
A peer without a certificate cannot join; one with a certificate of the same CA that is not a
commander joins (it sees the robot's state) but its commands never reach the bridge; the
backpack's move the arm."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest
import zenoh

from modpack.bus import Bus, BusSettings
from modpack.bus.messages import JointCommand, JointState
from modpack.config import compose
from modpack.runtime.plan import BRIDGE_TARGET
from modpack.runtime.supervisor import ProcessSpec, Supervisor
from tests.conftest import wait_for

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    out = tmp_path_factory.mktemp("certs")
    proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", "bus", "certs", "--out", str(out),
                           "--robot", "robot=127.0.0.1", "--backpack", "backpack", "--observer", "observer"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "bus.commanders=[backpack]" in proc.stdout
    return out


def _files(certs, name: str) -> dict:
    return {"ca": str(certs / "ca.pem"), "cert": str(certs / f"{name}.pem"), "key": str(certs / f"{name}.key")}


def _push(bus: Bus, seconds: float = 1.5) -> tuple[float, object]:
    """Command the left arm 0.3 rad away on joint 0 for `seconds`; how far it moved, and the state sub."""
    state = bus.subscribe("state/left_arm", JointState)
    cmd = bus.publisher("cmd/left_arm", JointCommand)
    if not wait_for(lambda: state.latest is not None, 10):
        return 0.0, state
    start = np.asarray(state.latest.position).copy()
    target = start.copy()
    target[0] += 0.3
    until = time.monotonic() + seconds
    while time.monotonic() < until:
        cmd.put(JointCommand(position=target, gripper=np.array([0.01])))
        time.sleep(0.01)
    time.sleep(0.2)
    return float(np.max(np.abs(np.asarray(state.latest.position) - start))), state


def test_only_the_named_commander_moves_the_robot(certs, port):
    cfg = compose(["robot=arx5", f"bus.listen=[tls/127.0.0.1:{port}]", *(f"bus.tls.{k}={v}" for k, v in _files(certs, "robot").items()),
                   "bus.commanders=[backpack]"])
    seen: dict = {}

    def client(name: str) -> BusSettings:
        return BusSettings(robot="arx5", listen=["tls/127.0.0.1:0"], connect=[f"tls/127.0.0.1:{port}"],
                           tls=_files(certs, name))

    def scenario(sup: Supervisor) -> None:
        if sup.phase != "running" or seen.get("done"):
            return
        seen["done"] = True
        try:
            with Bus(client("observer"), "observer") as bus:  # a certificate of the CA, not a commander
                seen["observer_moved"], state = _push(bus)
                seen["observer_saw_state"] = state.latest is not None
            # no client certificate: only the CA, to check the robot's
            conf = zenoh.Config()
            conf.insert_json5("mode", '"peer"')
            conf.insert_json5("scouting/multicast/enabled", "false")
            conf.insert_json5("listen/endpoints", "[]")
            conf.insert_json5("connect/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
            conf.insert_json5("transport/link/tls", json.dumps({"root_ca_certificate": str(certs / "ca.pem")}))
            anonymous = zenoh.open(conf)
            time.sleep(1.0)
            seen["anonymous_peers"] = len(list(anonymous.info.peers_zid()))
            pub = anonymous.declare_publisher("modpack/arx5/cmd/left_arm")
            for _ in range(100):
                pub.put(b"\x00" * 16)
                time.sleep(0.005)
            anonymous.close()
            seen["accepted_before_backpack"] = sup.bridge_report.get("left_arm", {}).get("accepted", 0)
            seen["rejected_before_backpack"] = sup.bridge_report.get("left_arm", {}).get("rejected", 0)
            with Bus(client("backpack"), "backpack") as bus:
                seen["backpack_moved"], _ = _push(bus)
        except Exception as err:  # reported by the test
            seen["error"] = repr(err)
        sup.request_stop("scenario done")

    report = Supervisor(cfg, [ProcessSpec("bridge", BRIDGE_TARGET)], on_tick=scenario).run(duration=90)
    assert "error" not in seen, seen["error"]
    assert report.ok, report.failures
    assert seen["observer_saw_state"]  # it joined the bus ...
    assert seen["observer_moved"] == 0.0  # ... but its commands never reached the bridge
    assert seen["anonymous_peers"] == 0  # no certificate: no link at all
    assert seen["accepted_before_backpack"] == 0 and seen["rejected_before_backpack"] == 0
    assert seen["backpack_moved"] > 0.05, seen  # the commander's commands move the arm
    assert report.bridge["left_arm"]["accepted"] > 50


def test_a_tls_bus_refuses_a_plain_endpoint_and_a_commander_list_without_tls(certs):
    from modpack.config.compose import ConfigError

    files = [f"bus.tls.{k}={v}" for k, v in _files(certs, "robot").items()]
    with pytest.raises(ConfigError, match="is not TLS"):
        compose(["robot=arx5", "bus.listen=[tcp/127.0.0.1:7447]", *files])
    with pytest.raises(ConfigError, match="bus.commanders: needs bus.tls"):
        compose(["robot=arx5", "bus.commanders=[backpack]"])
    with pytest.raises(ConfigError, match=r"bus.tls.key: is not set"):
        compose(["robot=arx5", "bus.listen=[tls/127.0.0.1:7447]", *files[:2]])


def test_bus_certs_never_overwrites_a_ca(certs):
    proc = subprocess.run([sys.executable, "-m", "modpack.cli.main", "bus", "certs", "--out", str(certs)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "already holds a CA" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
