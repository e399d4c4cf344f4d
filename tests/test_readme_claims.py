"""README claims that no other test checked (issue 18): the stop order, what
`modules.arms.current_limits=gains` and `gains=soft` change in the arms module, multicast
scouting off, a third-party module through the `modpack.modules` entry point, the scripted
headset replaying a Tracking Streamer recording, the base module's `pairing.png`, and the
live dashboard on a terminal.

In-process where the claim is about what a module computes or writes; real processes only
where it is about processes (the stop order, a third-party module's process, the terminal)."""

from __future__ import annotations

import os
import pty
import re
import struct
import subprocess
import sys
import threading
import time
from collections import defaultdict

import numpy as np
import pytest

from modpack.config import ConfigError, compose
from tests.conftest import free_port, wait_for, read_pty


class _Sub:
    def __init__(self, callback=None):
        self.latest = None
        self.callback = callback

    def age(self, now):
        return None


class FakeBus:
    """What a module's setup and step use of the bus: subscriptions whose `latest` the test
    sets (or whose callback it calls), publishers that keep what they are given."""

    def __init__(self):
        self.subs: dict[str, _Sub] = {}
        self.sent: dict[str, list] = defaultdict(list)

    def subscribe(self, stream, msg_type, callback=None, out_of_order=False):
        sub = self.subs[stream] = _Sub(callback)
        return sub

    def publisher(self, stream, msg_type):
        sent = self.sent[stream]

        class Pub:
            def put(self, msg):
                sent.append(msg)

        return Pub()


# ------------------------------------------------------------------ stop order
def _proc_state(pid: int) -> str:
    """A process's state letter from /proc (Z: exited, not yet reaped), or "gone" once reaped."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


@pytest.mark.slow
def test_the_bridge_stops_after_every_module(port):
    """The real bridge and two modules (one that takes 1.5 s to tear down, as the head module
    takes up to 2 s to join its scripted headset), stopped by `duration`: each process's exit
    is seen in /proc by a thread of this test while the supervisor stops them."""
    from modpack.runtime.plan import bridge_spec
    from modpack.runtime.supervisor import ProcessSpec, Supervisor

    cfg = compose(["robot=arx5", f"bus.listen=[tcp/127.0.0.1:{port}]", "dashboard=false"])
    specs = [bridge_spec(),
             ProcessSpec("slow_module", "tests.stop_order_procs:SlowTeardown", {"seconds": 1.5}),
             ProcessSpec("quick_module", "tests.stop_order_procs:SlowTeardown", {"seconds": 0.0})]
    sup = Supervisor(cfg, specs)
    exited: dict[str, float] = {}
    done = threading.Event()

    def watch() -> None:
        while not done.is_set():
            if sup.phase == "stopping":
                for name, proc in list(sup.processes.items()):
                    if name not in exited and proc.pid and _proc_state(proc.pid) in ("Z", "gone"):
                        exited[name] = time.monotonic()
            time.sleep(0.002)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        report = sup.run(duration=1.0)
    finally:
        done.set()
        watcher.join()
    assert report.ok and report.stopped_by == "duration reached", report.failures
    assert set(exited) == {"bridge", "slow_module", "quick_module"}, exited
    first = min(exited.values())
    order = sorted(exited, key=exited.get)
    assert order[-1] == "bridge", {name: round(t - first, 3) for name, t in exited.items()}


# ------------------------------------------------------------------ arms: current limits and gains
def _expected_limits(preset: str, source: str):
    """(per-joint gravity current limit in mA for the actuated joints, the gripper's limit, the
    preset's ema_alpha, gravity_scale and damping), read from the files themselves:
    leader_arms/arx5_6dof/motors.yaml and conf/gains/<preset>.yaml."""
    from omegaconf import OmegaConf

    from modpack.leader.dxl import load_motors
    from modpack.paths import conf_dir, leader_arms_dir

    motors = load_motors(leader_arms_dir() / "arx5_6dof")
    gains = OmegaConf.load(conf_dir() / "gains" / f"{preset}.yaml")
    table = gains.leader_arms.arx5_6dof
    n = motors.dof
    if source == "leader":
        limits = [j.current_limit_ma for j in motors.joints]
        gripper = motors.gripper.current_limit_ma
    else:
        limits = list(table.current_limit_ma)[:n]
        gripper = table.current_limit_ma[n]
    limits = {i: min(float(limits[i]), j.max_current_register * j.current_unit_ma)
              for i, j in enumerate(motors.joints) if j.actuated}
    damping = [float(d) for d in list(table.damping)[:n]]
    return motors, limits, float(gripper), float(gains.ema_alpha), float(gains.gravity_scale), damping


@pytest.mark.slow  # the leader emulator is a process
@pytest.mark.parametrize("preset,source", [("paper", "leader"), ("paper", "gains"), ("soft", "gains"), ("soft", "leader")])
def test_current_limits_and_gains_are_what_the_arms_module_uses(preset, source):
    """The arms module in this process, on the leader emulator (its own process) through the
    real driver: the limits its controllers clip to, the Current Limit registers the servos
    hold, the currents it writes, and the filter, gain and damping of its torque law."""
    from modpack.modules.arms.module import ArmsModule

    motors, limits, gripper, alpha, scale, damping = _expected_limits(preset, source)
    cfg = compose(["robot=arx5", "modules=[arms]", "operator=scripted", f"gains={preset}",
                   f"modules.arms.current_limits={source}", "modules.arms.comm_retries=20"])
    module = ArmsModule(cfg, FakeBus(), "arms")
    written: dict[str, list[np.ndarray]] = defaultdict(list)
    try:
        module.setup()
        for arm, driver in module.drivers.items():
            real = driver.write_currents
            driver.write_currents = lambda current, real=real, arm=arm: (written[arm].append(np.array(current)),
                                                                         real(current))[1]
        for _ in range(20):
            module.step(time.monotonic())
            time.sleep(0.002)
        actuated = sorted(limits)
        for arm in module.arms:
            ctl, driver = module.controllers[arm], module.drivers[arm]
            # the clip of the torque law
            np.testing.assert_allclose(ctl.limits.total_limit_ma[actuated], [limits[i] for i in actuated])
            assert not np.any(ctl.limits.gravity_limit_ma[~ctl.limits.actuated])  # passive joints: no current
            # the servos' Current Limit registers (whole register units), the gripper's too
            held = module.emulator.state(arm)["current_limit_ma"]
            for i in actuated:
                unit = motors.joints[i].current_unit_ma
                assert held[i] == pytest.approx((limits[i] // unit) * unit), (arm, i)
            g = motors.gripper
            assert driver.limit_register[g.bus_id] == int(gripper // g.current_unit_ma)
            # the currents written: never past the limit, and at it where gravity asks for more
            # (joint 3 holds the forearm: 585-625 mA at home, under 941 mA from motors.yaml and
            # over the paper's 200 and the soft preset's 160)
            assert len(written[arm]) >= 10  # a tick whose first arm reads late writes nothing to the second
            for current in written[arm]:
                assert np.all(np.abs(current) <= np.array([limits[i] for i in actuated]) + 1e-9)
            last = np.abs(written[arm][-1])
            if source == "gains":
                assert last[actuated.index(2)] == pytest.approx(limits[2]), last
            else:
                assert last[actuated.index(2)] > 300.0, last
            # the preset's torque law
            assert (ctl.alpha, ctl.gain) == (pytest.approx(alpha), pytest.approx(scale))
            np.testing.assert_allclose(ctl.limits.damping, damping)
    finally:
        module.teardown()
    if preset == "soft":  # and gains=soft is another torque law (and, with current_limits=gains, other limits)
        _, paper_limits, _, paper_alpha, paper_scale, paper_damping = _expected_limits("paper", source)
        assert alpha != paper_alpha and scale != paper_scale and damping != paper_damping
        assert (paper_limits != limits) == (source == "gains")


# ------------------------------------------------------------------ bus: multicast scouting off
def test_every_bus_session_has_multicast_scouting_off(monkeypatch):
    """The zenoh config the Bus opens its session with (bus=local, as every process gets it):
    multicast scouting off, and only the endpoints given. A second session with multicast on
    is not tried here: its scouting would send to 224.0.0.224 beyond loopback."""
    import zenoh

    from modpack.bus import Bus, BusSettings
    from modpack.bus import session as bus_session

    opened = []
    real_open = zenoh.open

    def spy(conf):
        opened.append(conf)
        if conf.get_json("scouting/multicast/enabled") != "false":  # never let it scout beyond loopback
            raise AssertionError("the bus asked for a session with multicast scouting on")
        return real_open(conf)

    monkeypatch.setattr(bus_session.zenoh, "open", spy)
    port = free_port()
    cfg = compose(["robot=arx5", f"bus.listen=[tcp/127.0.0.1:{port}]"])
    settings = BusSettings.from_config(cfg.bus, cfg.robot.name)
    with Bus(settings, "probe"):
        pass
    [conf] = opened
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert conf.get_json("listen/endpoints") == f'["tcp/127.0.0.1:{port}"]'
    assert conf.get_json("connect/endpoints") == "[]"


# ------------------------------------------------------------------ a third-party module
WAVE_MODULE = '''
"""A third-party modpack module (as another package would ship it)."""
import json
from dataclasses import dataclass
import os

from modpack.modules.module import Module


@dataclass
class WaveConfig:
    out: str = ""  # where the process writes what it did
    rate_hz: float = 50.0  # Hz, tick rate; [1, 1000]


class Wave(Module):
    SCHEMA = WaveConfig

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.rate_hz = float(cfg.modules.wave.get("rate_hz", 50.0))
        self.ticks = 0

    def setup(self):
        self.out = self.cfg.modules.wave.out

    def step(self, now):
        self.ticks += 1

    def teardown(self):
        with open(self.out, "w") as f:
            json.dump({"pid": os.getpid(), "ppid": os.getppid(), "name": self.name, "ticks": self.ticks}, f)

    def status(self):
        return f"waving {self.ticks}"
'''


@pytest.fixture
def wave_package(tmp_path, monkeypatch):
    """A package `acme_wave` with its .dist-info (entry point `wave` under modpack.modules) on
    sys.path, and the config folder it ships (conf/modules/wave.yaml, found through
    hydra.searchpath). Returns (site folder, config folder, where its process writes)."""
    site = tmp_path / "site"
    (site / "acme_wave").mkdir(parents=True)
    (site / "acme_wave" / "__init__.py").write_text(WAVE_MODULE)
    info = site / "acme_wave-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-wave\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[modpack.modules]\nwave = acme_wave:Wave\n")
    conf = tmp_path / "conf"
    (conf / "modules").mkdir(parents=True)
    out = tmp_path / "wave.json"
    (conf / "modules" / "wave.yaml").write_text(f"wave:\n  out: {out}\n")
    monkeypatch.syspath_prepend(str(site))
    return site, conf, out


def test_a_third_party_module_is_found_through_its_entry_point(wave_package):
    from typer.testing import CliRunner

    from modpack.cli.main import app
    from modpack.runtime.registry import Registry

    site, conf, out = wave_package
    modules = Registry("module", "modpack.modules", builtin_package="modpack.modules")  # no cached discovery
    assert "wave" in modules.names() and {"arms", "base", "head", "haptics"} <= set(modules.names())
    cls = modules.get("wave")
    assert (cls.__module__, cls.__name__) == ("acme_wave", "Wave")
    result = CliRunner().invoke(app, ["config", "show", "robot=arx5", "modules=[wave]",
                                      f"hydra.searchpath=[file://{conf}]", "--plain"])
    assert result.exit_code == 0, result.output
    assert re.search(rf"^modules:\n  wave:\n    out: {re.escape(str(out))}$", result.output, re.M), result.output


def test_an_entry_point_module_alone_can_be_selected(wave_package):
    """Without a YAML of its own (no hydra.searchpath), the module's class SCHEMA gives its
    config, typed and range-checked like a built-in module's."""
    cfg = compose(["robot=arx5", "modules=[wave]"])
    assert cfg.modules.wave.rate_hz == 50.0
    assert compose(["robot=arx5", "modules=[wave]", "modules.wave.rate_hz=20"]).modules.wave.rate_hz == 20.0
    with pytest.raises(ConfigError, match="modules.wave.rate_hz: 5000.0 is outside"):
        compose(["robot=arx5", "modules=[wave]", "modules.wave.rate_hz=5000"])
    with pytest.raises(ConfigError, match="available: arms, base, haptics, head, wave"):
        compose(["robot=arx5", "modules=[wavy_thing]"])


@pytest.mark.slow
def test_teleop_runs_a_third_party_modules_process(wave_package, port):
    site, conf, out = wave_package
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    proc = subprocess.Popen(
        [sys.executable, "-m", "modpack.cli.main", "teleop", "robot=arx5", "modules=[wave]",
         f"hydra.searchpath=[file://{conf}]", "duration=2", "dashboard=false", f"bus.listen=[tcp/127.0.0.1:{port}]"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stdout + stderr
    assert "processes: bridge, wave" in stdout, stdout
    assert re.search(r"^│ wave .*waving \d+", stdout, re.M), stdout  # its row in the summary
    import json

    ran = json.loads(out.read_text())
    assert ran["name"] == "wave" and ran["ticks"] > 20  # 2 s at 50 Hz, on a loaded machine
    assert ran["pid"] != proc.pid and ran["ppid"] == proc.pid  # its own process, the supervisor's child


# ------------------------------------------------------------------ head: a scripted recording
@pytest.mark.slow  # the scripted headset is a child process
def test_the_scripted_headset_replays_a_tracking_streamer_recording(tmp_path):
    """`modules.head.scripted_recording=tracking.jsonl`: the head module in this process, its
    scripted headset (a child process) replaying the file over gRPC. The recording holds the
    head still, then turned 0.08 rad and moved 1 cm for half a second each (looped: a step
    under the 0.1 rad and 5 cm a tracking jump needs, modules/head/head_jump.py); every
    target the module sends is the camera at engage moved by the recording's motion since
    engage: none, that turn, or its inverse."""
    import json

    import pinocchio as pin
    from scipy.spatial.transform import Rotation

    from modpack.bus.messages import BaseState, JointState
    from modpack.modules.head import avp
    from modpack.modules.head.mapping import DEFAULT_BASIS, headset_pose_for, pose_from_xyz_rot6d
    from modpack.modules.head.messages import TARGET_STREAM
    from modpack.modules.head.module import HeadModule

    cfg = compose(["robot=arx5", "modules=[head]", "operator=scripted", "modules.head.stream_video=false",
                   f"modules.head.scripted_recording={tmp_path / 'tracking.jsonl'}"])
    bus = FakeBus()
    module = HeadModule(cfg, bus, "head")
    home = np.asarray(module.group.home, float)
    C0 = module.solver.camera_pose(home)  # the camera at engage: the base at the origin, the neck at home
    turn = pin.SE3(Rotation.from_euler("z", 0.08).as_matrix(), np.array([0.01, 0.0, 0.0]))
    lines = []
    for i in range(30):
        motion = pin.SE3.Identity() if i < 15 else turn  # 0.5 s still, 0.5 s turned
        head = headset_pose_for(C0 * motion, np.asarray(DEFAULT_BASIS)).homogeneous
        raw = avp.raw_from_head(head)
        lines.append(json.dumps({"timestamp": 50.0 + i / 30.0, "headMatrix": raw.T.reshape(-1).tolist()}))
    (tmp_path / "tracking.jsonl").write_text("\n".join(lines) + "\n")
    expected = [C0, C0 * turn, C0 * turn.inverse()]
    targets = bus.sent[TARGET_STREAM]
    try:
        module.setup()
        states = {g: JointState(position=np.asarray(cfg.robot.groups[g].home, float),
                                velocity=np.zeros(len(cfg.robot.groups[g].home)),
                                effort=np.zeros(len(cfg.robot.groups[g].home)), gripper=np.zeros(0))
                  for g in module.state_subs}
        on_base = bus.subs["state/base"].callback
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and sum(not t.holding for t in targets) < 150:
            for g, sub in module.state_subs.items():
                sub.latest = states[g]
            on_base(BaseState(pose=np.zeros(3), velocity=np.zeros(3), stamp=time.monotonic()))
            module.step(time.monotonic())
            time.sleep(1 / 60)
    finally:
        module.teardown()
    followed = [pose_from_xyz_rot6d(t.target) for t in targets if not t.holding]
    assert len(followed) >= 150, f"{len(followed)} targets followed a pose in 30 s"

    def nearest(T) -> tuple[int, float]:
        errors = [np.linalg.norm(pin.log6(E.actInv(T)).vector) for E in expected]
        return int(np.argmin(errors)), float(min(errors))

    seen = [nearest(T) for T in followed]
    assert max(err for _, err in seen) < 1e-4, max(seen, key=lambda s: s[1])  # float32 on the wire
    kinds = {k for k, _ in seen}
    # still and turned (which way round: where in the loop it engaged, or re-engaged after a hold)
    assert 0 in kinds and kinds & {1, 2}, kinds


# ------------------------------------------------------------------ base: pairing.png
@pytest.mark.parametrize("live", [False, True], ids=["plain-terminal", "live-dashboard"])
def test_the_base_module_saves_the_pairing_qr_code(live, hermetic_home, monkeypatch, capsys):
    """With the real phone (operator=hardware) the module shows the page's address and its QR
    code on the terminal, or, while the live dashboard runs, only saves it as pairing.png in
    its state folder ($XDG_CONFIG_HOME/modpack/webxr) and puts the address in its status."""
    import cv2

    from modpack.bus.messages import BaseState
    from modpack.modules.base.module import BaseModule

    monkeypatch.setattr(sys.stdout, "isatty", lambda: live)
    port = free_port()
    cfg = compose(["robot=arx5", "modules=[base]", "modules.base.host=127.0.0.1", f"modules.base.port={port}"])
    bus = FakeBus()
    module = BaseModule(cfg, bus, "base")
    try:
        module.setup()
        bus.subs["state/base"].latest = BaseState(pose=np.zeros(3), velocity=np.zeros(3))
        module.step(time.monotonic())
        status = module.status()
    finally:
        module.teardown()
    url = module.url
    assert re.fullmatch(rf"https://127\.0\.0\.1:{port}/#pair={re.escape(module.pairing.token)}", url), url
    png = hermetic_home / ".config" / "modpack" / "webxr" / "pairing.png"
    assert png.is_file(), sorted(p.name for p in png.parent.iterdir())
    decoded, _, _ = cv2.QRCodeDetector().detectAndDecode(cv2.imread(str(png)))
    assert decoded == url
    assert status == f"waiting for phone: {url}"
    printed = capsys.readouterr().out
    if live:
        assert url not in printed and "█" not in printed
    else:
        assert f"base: on the phone, open {url}" in printed and "█" in printed


# ------------------------------------------------------------------ the live dashboard
ANSI = re.compile(rb"\x1b\[[0-9;?]*[ -/]*[@-~]|\x1b[()][0-9A-B]|\x1b[=>]")




@pytest.mark.slow
def test_teleop_shows_the_live_dashboard_on_a_terminal():
    """`modpack teleop robot=arx5 operator=scripted duration=4` on a pseudo-terminal (200 x 60):
    the live view (its header, the processes and streams tables with the live-only age
    column, the bridge's safety table) is drawn while it runs, then the summary."""
    import fcntl
    import termios

    fd, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 60, 200, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES", "NO_COLOR", "TERM")}
    env["TERM"] = "xterm-256color"
    child = subprocess.Popen([sys.executable, "-m", "modpack.cli.main", "teleop", "robot=arx5", "operator=scripted",
                              "duration=4", "bus.listen=[tcp/127.0.0.1:0]"],
                             stdin=slave, stdout=slave, stderr=slave, start_new_session=True, env=env)
    os.close(slave)
    screen = bytearray()
    code: list[int] = []

    def exited() -> bool:  # keep reading: a full terminal buffer would block the live view
        read_pty(fd, screen)
        if child.poll() is not None:
            read_pty(fd, screen)
            code.append(child.returncode)
        return bool(code)

    try:
        assert wait_for(exited, 180), ANSI.sub(b"", bytes(screen[-3000:])).decode(errors="replace")
    finally:
        if not code:
            child.kill()
            child.wait()
        os.close(fd)
    text = ANSI.sub(b"", bytes(screen)).decode(errors="replace")
    assert code[0] == 0, text[-3000:]
    live, _, summary = text.partition("stopped: duration reached")
    assert summary, text[-3000:]
    assert re.search(r"modpack arx5 \| running \| +\d+\.\d s \| Ctrl-C stops", live), live[-3000:]
    for title in ("processes", "streams", "bridge safety"):
        assert re.search(rf"^ *{title}\s*$", live, re.M), (title, live[-3000:])
    assert re.search(r"┃ stream .*┃ age ms ┃", live), live[-3000:]  # the live stream table (the summary has no age)
    assert re.search(r"^│ bridge +│ +\d+\.\d │ +500 │", live, re.M), live[-3000:]  # a process row: rate, target
    assert re.search(r"^│ operator +│ +\d+\.\d │ +100 │", live, re.M), live[-3000:]
    assert re.search(r"^│ cmd/left_arm +│ operator +│ bridge +│", live, re.M), live[-3000:]  # a stream row
    assert "processes (whole run)" in summary
