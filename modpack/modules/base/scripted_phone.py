"""The scripted phone (operator=scripted): a simulated person wearing the backpack phone.

It pairs with the backpack's real server over the real websocket (TLS checked against the
backpack's certificate) and sends what the page would send: WebXR viewer poses at the
display rate, with sequence numbers, timestamps and the deadman held. The poses are those of
a phone mounted off the operator's centre (p_d, R_m, p_u), while the operator walks a square
(mode "walk", once the backpack reports "driving") or turns in place (mode "turn", once it
reports "calibrating"). Reconnects like the page does.

Run by the base module (or `modpack calibrate webxr`) as a child process:
    python -m modpack.modules.base.scripted_phone '<json spec>'
"""

from __future__ import annotations

import asyncio
import json
import os
import ssl
import sys
import time
from urllib.parse import urlencode

import numpy as np

from modpack.bus import keys
from modpack.modules.base import walk as walks
from modpack.modules.base.frames import PhoneGeometry, phone_pose, upright

START_STATES = {"walk": "driving", "turn": "calibrating"}
RECONNECT_DELAY = 0.25  # s


FOLLOW_MARGIN = 0.8  # the scripted walk stays within this fraction of the base's speed limits


def build_spec(cfg, geometry: PhoneGeometry, url: str, cafile: str, token: str, mode: str,
               expert_bus: dict | None = None) -> dict:
    """What the scripted phone needs, from the composed config and the geometry the module
    uses. The simulated operator wears the phone like the real one (same p_d and R_m); its
    true p_u is modules.base.scripted.operator_offset, or the module's p_u when that is null.
    The walk is kept within the base's limits so the base can follow it. With `expert_bus`
    (child bus settings) the operator walks where the expert operator says (operator/walk)."""
    mcfg, script = cfg.modules.base, cfg.modules.base.scripted
    op = cfg.operator.scripted
    side = float(op.base_side) if op is not None else 0.5
    speed = float(op.base_speed) if op is not None else 0.2
    acceleration, turn_rate, turn_acceleration = (float(script.walk_acceleration), float(script.turn_rate),
                                                  float(script.turn_acceleration))
    base = cfg.robot.base
    if base is not None:
        speed = min(speed, FOLLOW_MARGIN * float(base.max_linear_velocity))
        acceleration = min(acceleration, FOLLOW_MARGIN * float(base.max_linear_acceleration))
        turn_rate = min(turn_rate, FOLLOW_MARGIN * float(base.max_angular_velocity))
        turn_acceleration = min(turn_acceleration, FOLLOW_MARGIN * float(base.max_angular_acceleration))
    true_offset = geometry.operator_offset if script.operator_offset is None else script.operator_offset
    return {
        "url": url, "cafile": cafile, "token": token, "mode": mode, "parent_pid": os.getpid(),
        "geometry": {"device_offset": [float(v) for v in geometry.device_offset],
                     "mount_rotation": [float(v) for v in mcfg.mount_rotation],
                     "operator_offset": [float(v) for v in true_offset]},
        "start_pose": [float(v) for v in script.start_pose], "side": side, "speed": speed,
        "acceleration": acceleration, "turn_rate": turn_rate, "turn_acceleration": turn_acceleration,
        "stand": float(script.stand), "corner_pause": float(script.corner_pause), "noise": float(script.noise), "calibration_turn": float(script.calibration_turn),
        "rate_hz": float(script.rate_hz), "seed": int(op.seed) if op is not None else 0,
        "follow": {"bus": expert_bus, "stream": keys.OPERATOR_WALK} if expert_bus is not None else None,
    }


def launch(spec: dict, log):
    """Start the scripted phone as a child process; its stderr goes to the file object `log`."""
    import subprocess

    return subprocess.Popen([sys.executable, "-m", "modpack.modules.base.scripted_phone", json.dumps(spec)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=log)


def make_walk(spec: dict) -> walks.Walk:
    start = spec["start_pose"]
    if spec["mode"] == "walk":
        return walks.square(start, spec["side"], spec["speed"], spec["acceleration"], spec["turn_rate"],
                            spec["turn_acceleration"], lead_in=spec["stand"], corner_pause=spec.get("corner_pause", 0.0))
    return walks.turn_in_place(start, spec["calibration_turn"], spec["turn_rate"], spec["turn_acceleration"],
                               lead_in=spec["stand"])


class ScriptedPhone:
    def __init__(self, spec: dict):
        self.spec = spec
        g = spec["geometry"]
        self.geometry = PhoneGeometry.make(g["device_offset"], g["mount_rotation"], g["operator_offset"])
        self.walk = make_walk(spec)
        self.period = 1.0 / float(spec.get("rate_hz", 60.0))
        self.rng = np.random.default_rng(int(spec.get("seed", 0)))
        self.noise = float(spec.get("noise", 0.0))
        self.token = spec.get("token")
        self.session = None
        self.started_at: float | None = None  # monotonic time the walk began
        self.seq = 0
        self.t0 = time.monotonic()
        self.parent = int(spec.get("parent_pid", os.getppid()))
        self.ssl = ssl.create_default_context(cafile=spec["cafile"]) if spec.get("cafile") else None
        self.follow = None  # the expert's walk targets (opened in run(), with spec["follow"])
        self._first: tuple[float, float, float] | None = None  # the expert's first target

    def operator_at(self, now: float):
        if self.spec.get("follow"):
            return self.followed()
        t = 0.0 if self.started_at is None else now - self.started_at
        x, y, yaw = self.walk.pose(t)
        return upright(x, y, yaw)

    def followed(self):
        """The operator where the expert wants the robot: the walk start moved by the expert's
        target relative to its first one (x, y, yaw in the robot's odometry frame), as a person
        walks the way they want the robot to go; the base module maps it back."""
        start = self.spec["start_pose"]
        msg = None if self.follow is None else self.follow.latest(self.spec["follow"]["stream"])
        if msg is None:
            return upright(*start)
        if self._first is None:
            self._first = (msg.x, msg.y, msg.yaw)
        x0, y0, yaw0 = self._first
        c, s = np.cos(yaw0), np.sin(yaw0)
        fwd, left = c * (msg.x - x0) + s * (msg.y - y0), -s * (msg.x - x0) + c * (msg.y - y0)
        cs, ss = np.cos(start[2]), np.sin(start[2])
        return upright(start[0] + cs * fwd - ss * left, start[1] + ss * fwd + cs * left, start[2] + (msg.yaw - yaw0))

    def pose_message(self, now: float) -> dict:
        p_xr, q_xr = phone_pose(self.operator_at(now), self.geometry)
        if self.noise > 0:
            p_xr = p_xr + self.rng.normal(0.0, self.noise, 3)
        self.seq += 1
        ms = (now - self.t0) * 1e3
        return {"type": "pose", "seq": self.seq, "t": ms, "xr_t": ms, "p": [float(v) for v in p_xr],
                "q": [float(v) for v in q_xr], "drive": True, "emulated": False, "rtt": None}

    def url(self) -> str:
        query = {"session": self.session} if self.session else {"token": self.token}
        return f"{self.spec['url']}?{urlencode(query)}"

    def parent_alive(self) -> bool:
        return os.getppid() == self.parent

    async def _receive(self, ws) -> None:
        trigger = START_STATES[self.spec["mode"]]
        async for text in ws:
            msg = json.loads(text)
            if msg.get("type") == "paired" and msg.get("session"):
                self.session = msg["session"]
            robot = msg.get("robot") if msg.get("type") == "paired" else msg if msg.get("type") == "robot" else None
            if robot and robot.get("state") == trigger and self.started_at is None:
                self.started_at = time.monotonic()

    def frame_due(self, now: float, last: int | None) -> int | None:
        """The XR frame to send at `now`: the newest on the period's grid, None when it was sent."""
        frame = int((now - self.t0) // self.period)
        return None if frame == last else frame

    def frame_time(self, frame: int) -> float:
        return self.t0 + frame * self.period

    async def _send(self, ws) -> None:
        """One pose an XR frame. Frames fall on the period's grid, as a WebXR session's fall on
        the display's refresh, each posed and stamped at its own frame time; a frame the loop
        was too late for is dropped, as a busy phone drops frames. Never sent late with a stamp
        of when it went, nor bunched: two poses a millisecond apart, the tracking noise between
        them, read as a walk faster than a person's (a tracking jump; seen on a loaded host)."""
        last = None
        while True:
            frame = self.frame_due(time.monotonic(), last)
            if frame is not None:
                last = frame
                await ws.send(json.dumps(self.pose_message(self.frame_time(frame))))
            await asyncio.sleep(max(0.0, self.frame_time(last + 1) - time.monotonic()))
            if not self.parent_alive():
                raise SystemExit(0)

    async def run(self) -> None:
        import websockets

        if self.spec.get("follow") and self.follow is None:
            from modpack.bus.follow import Follow
            from modpack.bus.messages import BaseCommand

            self.follow = Follow(self.spec["follow"]["bus"], "scripted-phone", {self.spec["follow"]["stream"]: BaseCommand})

        refusals = 0
        while self.parent_alive():
            try:
                async with websockets.connect(self.url(), ssl=self.ssl, open_timeout=5, max_size=2 ** 16) as ws:
                    refusals = 0
                    receiver = asyncio.ensure_future(self._receive(ws))
                    sender = asyncio.ensure_future(self._send(ws))
                    done, pending = await asyncio.wait({receiver, sender}, return_when=asyncio.FIRST_COMPLETED)
                    for task in pending:
                        task.cancel()
                    for task in done:
                        if isinstance(task.exception(), SystemExit):
                            return
            except websockets.exceptions.InvalidStatus as err:
                refusals += 1
                if refusals >= 3:
                    print(f"scripted phone: refused by the backpack (HTTP {err.response.status_code})", file=sys.stderr)
                    raise SystemExit(3)
            except (OSError, asyncio.TimeoutError, websockets.exceptions.WebSocketException):
                pass
            await asyncio.sleep(RECONNECT_DELAY)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m modpack.modules.base.scripted_phone '<json spec>'", file=sys.stderr)
        raise SystemExit(2)
    phone = ScriptedPhone(json.loads(argv[0]))
    try:
        asyncio.run(phone.run())
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
