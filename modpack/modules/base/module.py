"""The base module: the backpack phone's WebXR pose -> absolute base targets (paper 3.2.2).

Serves the phone page over HTTPS (a thread of this process), takes the poses the page
streams, maps them to x, y, yaw targets in the base's odometry frame and publishes them on
cmd/base at `rate_hz`. With operator=scripted it also runs the scripted phone (a child
process) that pairs with this server and walks a square.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path
from typing import Optional

import numpy as np

from modpack.bus import keys
from modpack.bus.messages import BaseCommand, BaseState
from modpack.modules.base import scripted_phone, tracker as tracking
from modpack.modules.base.calibration import CalibrationError, calibration_file, load_geometry
from modpack.modules.base.certs import CertificateError, ensure_certificate, machine_addresses
from modpack.modules.base.config import validate
from modpack.modules.base.frames import heading
from modpack.modules.base.messages import TELEOP_STREAM, BaseTeleop
from modpack.modules.base.pairing import Pairing
from modpack.modules.base.protocol import PoseInbox
from modpack.modules.base.server import PhoneServer, ServerError
from modpack.modules.module import Module
from modpack.paths import configured_dir
from modpack.runtime.process import FatalError

EMPTY = np.zeros(0)
# What the page shows for each tracker state (keyword for styling, words for the operator).
ROBOT_STATES = {
    tracking.DRIVING: ("driving", "driving"),
    tracking.RELEASED: ("released", "holding (deadman released)"),
    tracking.STALE: ("stale", "holding (no pose)"),
    tracking.WAITING: ("waiting", "holding (waiting for poses)"),
    tracking.JUMP: ("stale", "holding (tracking jumped)"),
    tracking.NO_BASE: ("waiting", "waiting for the robot"),
}


def announce(url: str, qr_path: Optional[Path], to_terminal: bool, out=None) -> None:
    """Show the page's address and its QR code on the terminal; save the QR code as a PNG."""
    import segno

    qr = segno.make(url, error="m")
    if qr_path is not None:
        try:
            qr.save(str(qr_path), kind="png", scale=8, border=2)
        except OSError:
            pass
    if to_terminal:
        out = out or sys.stdout
        out.write(f"\nbase: on the phone, open {url}\n")
        qr.terminal(out=out, compact=True, border=2)
        out.flush()


class BaseModule(Module):
    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        self.mcfg = cfg.modules.base
        self.rate_hz = float(self.mcfg.rate_hz)
        self.scripted = cfg.operator.kind == "scripted"
        self.server: Optional[PhoneServer] = None
        self.phone = None
        self._phone_log = None
        self.url = ""
        self._last = None
        self._last_step: Optional[float] = None
        self.late_ticks = 0  # ticks that came more than base.timeout late (this process was not running)
        self._skipped = False

    @classmethod
    def drives(cls, cfg) -> list[str]:
        return ["base"] if cfg.robot.base is not None else []

    @classmethod
    def calibration_files(cls, cfg) -> list[Path]:
        # the file this run reads: the real phone's, or the scripted phone's (operator=scripted)
        path = calibration_file(cfg.modules.base, emulated=cfg.operator.kind == "scripted")
        return [path] if path is not None else []

    # ------------------------------------------------------------------ life cycle
    def setup(self) -> None:
        cfg, mcfg = self.cfg, self.mcfg
        if cfg.robot.base is None:
            raise FatalError(f"robot '{cfg.robot.name}' has no base (robot.base is null): drop base from modules")
        try:
            validate(mcfg)
            self.loaded = load_geometry(mcfg, emulated=self.scripted)
        except (ValueError, CalibrationError) as err:
            raise FatalError(str(err)) from None
        # the scripted phone's certificate and pairing are kept apart from the real phone's
        state_dir = configured_dir(mcfg.state_dir, "webxr", emulated=self.scripted)
        addresses = machine_addresses(str(mcfg.host))
        try:
            cert = ensure_certificate(state_dir, addresses, mcfg.certfile, mcfg.keyfile)
        except CertificateError as err:
            raise FatalError(str(err)) from None
        self.inbox = PoseInbox()
        self.pairing = Pairing(state_dir / "pairing.json", token=mcfg.token)
        self.server = PhoneServer(str(mcfg.host), int(mcfg.port), cert, self.pairing, self.inbox,
                                  float(mcfg.ping_interval))
        try:
            self.server.start()
        except ServerError as err:
            raise FatalError(str(err)) from None
        self.url = self.server.url(addresses[0])
        live_dashboard = bool(cfg.dashboard) and sys.stdout.isatty()
        if not self.scripted:
            announce(self.url, state_dir / "pairing.png", to_terminal=not live_dashboard)

        self.base_sub = self.bus.subscribe(keys.BASE_STATE, BaseState)
        self.cmd_pub = self.bus.publisher(keys.BASE_COMMAND, BaseCommand)
        self.teleop_pub = self.bus.publisher(TELEOP_STREAM, BaseTeleop)
        self.tracker = tracking.OperatorTracker(self.loaded.geometry, float(mcfg.timeout),
                                                float(mcfg.max_operator_speed), float(mcfg.max_operator_turn_rate))

        if self.scripted:
            local = f"wss://127.0.0.1:{int(mcfg.port)}/ws"
            from modpack.bus.follow import child_settings

            spec = scripted_phone.build_spec(cfg, self.loaded.geometry, local, str(cert.certfile), self.pairing.token,
                                             "walk", child_settings(self.bus) if self.options.get("expert") else None)
            self._phone_log = tempfile.TemporaryFile()
            self.phone = scripted_phone.launch(spec, self._phone_log)

    def step(self, now: float) -> None:
        base = self.base_sub.latest
        base_pose = None if base is None else np.asarray(base.pose, float)
        sample = self.inbox.latest
        late = self._last_step is not None and now - self._last_step > self.tracker.timeout + 1.0 / self.rate_hz
        self._last_step = now
        if late and self._last is not None and not self._skipped:
            # This process itself was not running for longer than the timeout (a loaded
            # machine): the phone's poses may be queued on the socket rather than missing, so
            # this tick decides nothing; it repeats the last target and lets the server drain.
            self.late_ticks += 1
            self._skipped = True
            out = self._last[0]
            if out.target is not None:
                x, y, yaw = (float(v) for v in out.target)
                self.cmd_pub.put(BaseCommand(x=x, y=y, yaw=yaw))
            return
        self._skipped = False
        out = self.tracker.update(now, sample, base_pose, None if base is None else float(base.stamp))
        if out.target is not None and np.all(np.isfinite(out.target)):
            x, y, yaw = (float(v) for v in out.target)
            self.cmd_pub.put(BaseCommand(x=x, y=y, yaw=yaw))
        keyword, text = ROBOT_STATES.get(out.state, ("waiting", out.state))
        self.server.set_robot_status(keyword, text)
        rtt = sample.rtt_ms if sample is not None and sample.rtt_ms is not None else -1.0
        operator = EMPTY if out.operator is None else np.array(
            [out.operator.p[0], out.operator.p[1], heading(out.operator.R)])
        self.teleop_pub.put(BaseTeleop(
            state=out.state, drive=bool(sample is not None and sample.drive and out.state == tracking.DRIVING),
            target=EMPTY if out.target is None else np.asarray(out.target, float), operator=operator,
            pose_age=-1.0 if out.age is None else float(out.age), pose_rate_hz=self.inbox.rate(now),
            phone_rtt_ms=float(rtt), references=self.tracker.references, jumps=self.tracker.jumps))
        self._last = (out, now)
        if self.phone is not None and self.phone.poll() is not None:
            raise FatalError(f"the scripted phone exited (code {self.phone.returncode}): {self._phone_error()}")

    def _phone_error(self) -> str:
        if self._phone_log is None:
            return "no output"
        self._phone_log.seek(0)
        lines = [line for line in self._phone_log.read().decode(errors="replace").splitlines() if line.strip()]
        return lines[-1].strip() if lines else "no output"

    def teardown(self) -> None:
        if self.phone is not None and self.phone.poll() is None:
            self.phone.terminate()
            try:
                self.phone.wait(3.0)
            except Exception:
                self.phone.kill()
                self.phone.wait(2.0)
        if self.server is not None:
            self.server.stop()
        if self._phone_log is not None:
            self._phone_log.close()

    def status(self) -> str:
        if self._last is None:
            return "starting"
        jumps = self.tracker.jumps
        return self._state_status() + (f"; {jumps} tracking jump{'s' if jumps != 1 else ''} held" if jumps else "")

    def _state_status(self) -> str:
        out, now = self._last
        if out.state == tracking.DRIVING:
            rate = self.inbox.rate(now)
            sample = self.inbox.latest
            rtt = "" if sample is None or sample.rtt_ms is None else f", rtt {sample.rtt_ms:.0f} ms"
            return f"driving (phone {rate:.0f} Hz{rtt}; {self.loaded.source})"
        if out.state == tracking.STALE:
            return f"stale: holding (no pose for {out.age:.1f} s)" if out.age is not None else "stale: holding"
        if out.state == tracking.RELEASED:
            return "released: holding (deadman up)"
        if out.state == tracking.WAITING:
            if self.server is not None and self.server.connected:
                return "waiting for phone: connected, no AR poses yet"
            return f"waiting for phone: {self.url}"
        return out.state


MODULE = BaseModule
