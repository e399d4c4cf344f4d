"""The base module in real processes (bridge + base under the supervisor), with the test as
the phone on the real websocket: driving, the stale-input hold and its dashboard status, the
deadman, and no jump when input resumes."""

from __future__ import annotations

import json
import ssl
import threading
import time

import numpy as np
import pytest

from modpack.bus import Bus, BusSettings
from modpack.bus.messages import BaseCommand, BaseState
from modpack.config import compose
from modpack.modules.base.calibration import load_geometry
from modpack.modules.base.frames import phone_pose, upright
from modpack.modules.base.phone_link import PhoneLink
from modpack.modules.base.messages import TELEOP_STREAM, BaseTeleop
from modpack.runtime.plan import plan_teleop
from modpack.runtime.supervisor import Supervisor
from tests.conftest import free_port

pytestmark = pytest.mark.slow
TOKEN = "m0dulet3st"


class Phone:
    """The test's phone: sends WebXR poses of an operator at x metres (heading 0) at 60 Hz."""

    def __init__(self, url, cafile, geometry):
        self.ws = PhoneLink(url, ssl.create_default_context(cafile=cafile), open_timeout=10)
        assert json.loads(self.ws.recv(timeout=5))["type"] == "paired"
        self.geometry = geometry
        self.seq = 0
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self):
        try:
            while True:
                self.ws.recv()
        except Exception:
            return

    def send_for(self, seconds, x_of_t, drive=True):
        t0 = time.monotonic()
        while (t := time.monotonic() - t0) < seconds:
            p, q = phone_pose(upright(x_of_t(t), 0.0, 0.0), self.geometry)
            self.seq += 1
            self.ws.send(json.dumps({"type": "pose", "seq": self.seq, "t": t * 1e3, "xr_t": t * 1e3,
                                     "p": p.tolist(), "q": q.tolist(), "drive": drive}))
            time.sleep(1 / 60)


def test_phone_drives_the_base_and_stale_input_holds_it(tmp_path, port):
    https_port = free_port()
    cfg = compose(["robot=arx5", "modules=[base]", f"bus.listen=[tcp/127.0.0.1:{port}]", "bus.ready_timeout=60",
                   f"modules.base.port={https_port}", "modules.base.host=127.0.0.1", f"modules.base.state_dir={tmp_path}",
                   "modules.base.calibration=null", f"modules.base.token={TOKEN}", "dashboard=false"])
    specs = plan_teleop(cfg)
    assert [s.name for s in specs] == ["bridge", "base"]  # operator=hardware: no scripted operator
    geometry = load_geometry(cfg.modules.base).geometry
    log: dict = {"cmd": [], "state": [], "velocity": [], "teleop": [], "status": [], "marks": {}}

    def scenario(sup: Supervisor) -> None:
        settings = BusSettings(robot="arx5", listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])
        try:
            with Bus(settings, "observer") as bus:
                bus.subscribe("cmd/base", BaseCommand, lambda m: log["cmd"].append((time.monotonic(), [m.x, m.y, m.yaw])))
                bus.subscribe("state/base", BaseState, lambda m: (log["state"].append((time.monotonic(), np.array(m.pose))),
                                                                  log["velocity"].append(np.array(m.velocity))))
                bus.subscribe(TELEOP_STREAM, BaseTeleop, lambda m: log["teleop"].append((time.monotonic(), m.state)))
                phone = Phone(f"wss://127.0.0.1:{https_port}/ws?token={TOKEN}", str(tmp_path / "cert.pem"), geometry)
                marks = log["marks"]
                phone.send_for(0.6, lambda t: 0.0)  # stand: reference taken
                marks["walk"] = time.monotonic()
                phone.send_for(2.0, lambda t: 0.2 * t)  # walk 0.4 m forward
                marks["drop"] = time.monotonic()
                time.sleep(1.5)  # Wi-Fi drop: no poses
                marks["resume"] = time.monotonic()
                phone.send_for(1.0, lambda t: 0.8 + 0.2 * t)  # the operator walked on meanwhile
                marks["release"] = time.monotonic()
                phone.send_for(1.0, lambda t: 1.0 + 0.2 * t, drive=False)
                marks["end"] = time.monotonic()
                phone.ws.close()
        except Exception as err:  # reported by the test below
            log["error"] = repr(err)
        finally:
            sup.request_stop("scenario done")

    started = {}

    def on_tick(sup: Supervisor) -> None:
        base = sup.stats.get("base")
        if base is not None:
            log["status"].append((time.monotonic(), base.status))
        if sup.phase == "running" and not started:
            started["at"] = time.monotonic()
            threading.Thread(target=scenario, args=(sup,), daemon=True).start()

    report = Supervisor(cfg, specs, on_tick=on_tick).run(duration=60)
    assert "error" not in log, log.get("error")
    assert report.ok, report.failures
    marks = log["marks"]
    states = np.array([p for _, p in log["state"]])
    state_t = np.array([t for t, _ in log["state"]])
    velocities = np.array(log["velocity"])

    def pose_at(t):
        return states[np.searchsorted(state_t, t) - 1]

    # Walking forward drove the base forward along +x (the robot's heading), not sideways, and
    # no farther than the operator walked (0.4 m). How far it got is only checked to an order
    # of magnitude: the simulated base advances by the bridge's nominal tick, so an overloaded
    # bridge moves it in slow motion.
    moved = pose_at(marks["drop"]) - pose_at(marks["walk"])
    assert 0.04 < moved[0] < 0.45 and abs(moved[1]) < 1e-6 and abs(moved[2]) < 1e-6, moved

    # Stale: once base.timeout has passed without poses, cmd/base is the base's current pose ...
    stale_cmds = [(t, c) for t, c in log["cmd"] if marks["drop"] + 0.3 < t < marks["resume"]]
    assert stale_cmds
    for t, c in stale_cmds:
        assert np.allclose(c, pose_at(t), atol=0.03)
    # ... and the base has stopped: it stood still for the drop's last 0.3 s, and from the
    # first holding command on it only braked (a loaded machine runs the simulated base in slow
    # motion, so how soon after the drop it stands is no property of the hold)
    held = pose_at(marks["resume"])
    assert np.allclose(pose_at(marks["resume"] - 0.3), held, atol=1e-4)
    assert np.linalg.norm(held[:2] - pose_at(stale_cmds[0][0])[:2]) < 0.1
    assert any(s == "stale: holding" for t, s in log["teleop"] if marks["drop"] < t < marks["resume"])
    # ... and the dashboard's status column says so.
    assert any(s.startswith("stale: holding") for t, s in log["status"] if marks["drop"] < t < marks["resume"] + 0.6)

    # Resuming re-references: the first targets start where the base stood (no jump to x = 0.8).
    resumed = [(t, c) for t, c in log["cmd"] if marks["resume"] < t < marks["release"]]
    assert resumed
    t_first, first = resumed[0]
    assert np.linalg.norm(np.array(first[:2]) - held[:2]) < 0.02 + 0.2 * (t_first - marks["resume"]), (first, held)
    for t, c in resumed:
        assert c[0] - held[0] < 0.2 * (t - marks["resume"]) + 0.05, (t - marks["resume"], c, held)
    # and drives on: 0.2 m walked; held, it would not move at all (1e-4 above). CI's loaded host
    # ran the simulated base in such slow motion that it got 18 mm, so only "it moves" is checked
    assert pose_at(marks["release"])[0] - held[0] > 0.005

    # Deadman released: hold where the base is: cmd/base is the base's current pose, and the base
    # only brakes, from the speed it had, while the operator walks on 0.2 m. Not "still for the
    # last 0.3 s": a loaded machine runs the simulated base in slow motion, so it may still be
    # braking then (CI saw it 0.8 mm, then 0.15 mm, short of standing).
    assert any(s.startswith("released: holding") for t, s in log["status"] if t > marks["release"])
    released = [(t, c) for t, c in log["cmd"] if marks["release"] + 0.3 < t < marks["end"]]
    assert released
    for t, c in released:
        assert np.allclose(c, pose_at(t), atol=0.03)
    late = pose_at(marks["end"])
    speed = float(np.linalg.norm(velocities[np.searchsorted(state_t, marks["release"]) - 1][:2]))
    braking = speed ** 2 / (2 * float(cfg.robot.base.max_linear_acceleration))
    assert np.linalg.norm(late[:2] - pose_at(marks["release"])[:2]) < braking + 0.02, (speed, braking)
