"""The robot bridge: commands in, state out, safety in between.

It subscribes to `cmd/<group>` and `cmd/base`, passes every command through the safety
gates, steps the follower at `robot.bridge.rate_hz` and publishes `state/<group>`,
`state/base`, `state/<group>/wrench` (groups with an F/T sensor), `camera/<name>` (and
`camera/<name>/depth` for an RGB-D camera) and a
`bridge/status` report. The same loop serves every follower backend.
"""

from __future__ import annotations

import time

from modpack.bridge.follower import Follower
from modpack.bridge.safety import BaseCommandGate, JointCommandGate
from modpack.bus import keys
from modpack.bus.messages import BaseCommand, BaseState, BridgeStatus, CameraFrame, DepthFrame, JointCommand, JointState, Wrench
from modpack.robots.model import RobotModel
from modpack.runtime import registry
from modpack.runtime.process import LoopProcess
from modpack.bus.reports import to_json

STATUS_PERIOD = 0.1  # s between bridge/status reports


class Bridge(LoopProcess):
    kind = "bridge"
    realtime = True  # the follower's control loop: wake-up latency and slice requests (runtime/realtime.py)

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        robot = cfg.robot
        self.rate_hz = float(robot.bridge.rate_hz)
        self.dt = 1.0 / self.rate_hz  # s, the nominal tick
        self.max_lead = float(robot.bridge.max_lead)
        self._last_step: float | None = None
        # The loop's clock (the pacer's, time.monotonic): the set-up read and a command's arrival
        # are on the same clock as step()'s `now`. A follower that locks its time to the first
        # read (MuJoCo) would otherwise see a tick hours away and catch up at once. A test that
        # steps the bridge on its own clock sets this to that clock.
        self.clock = time.monotonic
        self.state_period = 1.0 / float(robot.bridge.state_rate_hz)
        self.timeout = float(cfg.bus.command_timeout)
        self.model = RobotModel(robot)
        backend = registry.followers.get(robot.bridge.backend)
        self.follower: Follower = backend(robot, self.model, cfg.get("task"))
        self._requests: list = []  # (key, message) from the bus, handled on the loop thread
        self._next_state = 0.0
        self._next_status = 0.0

    def setup(self) -> None:
        robot = self.cfg.robot
        self.gates = {name: JointCommandGate(g, self.timeout, self.max_lead) for name, g in self.model.groups.items()}
        self.base_gate = BaseCommandGate(robot.base, self.timeout, self.max_lead) if robot.base is not None else None
        self._last_step = None
        self.follower.start()
        self._start_from_measured()
        state = self.latest_state
        bus = self.bus
        self.follower_pubs = {key: bus.publisher(key, kind) for key, kind in self.follower.publishes.items()}
        for key, kind in self.follower.accepts.items():
            bus.subscribe(key, kind, self._request_callback(key))
        self.state_pubs = {name: bus.publisher(keys.state_stream(name), JointState) for name in self.model.groups}
        self.wrench_pubs = {name: bus.publisher(keys.wrench_stream(name), Wrench) for name in state.wrenches}
        self.base_pub = bus.publisher(keys.BASE_STATE, BaseState) if self.base_gate else None
        self.camera_pubs = {name: bus.publisher(keys.camera_stream(name), CameraFrame) for name in self.cfg.robot.cameras}
        self.depth_pubs = {name: bus.publisher(keys.depth_stream(name), DepthFrame)
                           for name, c in self.cfg.robot.cameras.items() if c.depth}
        self.status_pub = bus.publisher(keys.BRIDGE_STATUS, BridgeStatus)
        for name, gate in self.gates.items():
            # out of order too: the gate refuses it and counts it in the safety table
            bus.subscribe(keys.command_stream(name), JointCommand, self._joint_callback(gate), out_of_order=True)
        if self.base_gate is not None:
            bus.subscribe(keys.BASE_COMMAND, BaseCommand, self._on_base_command, out_of_order=True)

    def _start_from_measured(self) -> None:
        """Setpoints at the measured state, and no gate keeps a target or hold from before (after
        a simulated reset one drove the robot back toward its pre-reset pose): nothing moves
        until a command says so."""
        for gate in [*self.gates.values(), *([self.base_gate] if self.base_gate else [])]:
            gate.forget_targets()
        state = self.follower.read(self.clock())
        self.setpoints = {name: s.position.copy() for name, s in state.groups.items()}
        self.gripper_setpoints = {name: float(s.gripper[0]) for name, s in state.groups.items() if s.gripper.size}
        self.base_setpoint = None if state.base_pose is None else state.base_pose.copy()
        self.latest_state = state

    def _request_callback(self, key: str):
        def on_request(msg) -> None:
            self._requests.append((key, msg))  # list.append is atomic; step() drains it

        return on_request

    def _joint_callback(self, gate: JointCommandGate):
        def on_command(msg: JointCommand) -> None:
            gate.offer(msg, self.clock())

        return on_command

    def _on_base_command(self, msg: BaseCommand) -> None:
        pose = self.latest_state.base_pose
        self.base_gate.offer(msg, pose, self.clock())

    def step(self, now: float) -> None:
        while self._requests:
            key, msg = self._requests.pop(0)
            if self.follower.handle(key, msg):  # the follower's world moved (a simulated reset)
                self._start_from_measured()
        state = self.follower.read(now)
        self.latest_state = state
        dt = self.tick_dt(now)
        for name, gate in self.gates.items():
            measured = state.groups[name].position
            self.setpoints[name] = gate.setpoint(self.setpoints[name], measured, now, dt)
            if name in self.gripper_setpoints:
                self.gripper_setpoints[name] = gate.gripper_setpoint(self.gripper_setpoints[name], now, dt)
        if self.base_gate is not None:
            self.base_setpoint = self.base_gate.setpoint(self.base_setpoint, state.base_pose, now, dt)
        self.follower.write(self.setpoints, self.gripper_setpoints, self.base_setpoint, dt)
        if now >= self._next_state:
            self._publish_state(state)
            self._next_state = now + self.state_period
        for image in self.follower.camera_images(now):
            self.camera_pubs[image.camera].put(CameraFrame(capture_stamp=image.capture_stamp, image=image.image))
            if image.depth is not None and image.camera in self.depth_pubs:
                self.depth_pubs[image.camera].put(DepthFrame(capture_stamp=image.capture_stamp, depth=image.depth))
        for key, msg in self.follower.messages(now):
            self.follower_pubs[key].put(msg)
        if now >= self._next_status:
            self.status_pub.put(BridgeStatus(report=to_json(self.report())))
            self._next_status = now + STATUS_PERIOD

    def tick_dt(self, now: float) -> float:
        """The time this tick's setpoints step by: what passed since the last tick in the
        follower's time (Follower.tick_time: the wall clock for a robot), so a loop that runs
        late (a busy host, a slow follower read) moves the robot at the commanded speed rather
        than in slow motion; the nominal tick on the first one; never more than max_lead (after
        a stall the setpoint does not leap) nor less than a microsecond."""
        last, self._last_step = self._last_step, now
        elapsed = self.dt if last is None else now - last
        return min(max(self.follower.tick_time(elapsed), 1e-6), self.max_lead)

    def _publish_state(self, state) -> None:
        for name, s in state.groups.items():
            self.state_pubs[name].put(JointState(position=s.position, velocity=s.velocity, effort=s.effort, gripper=s.gripper))
        for name, w in state.wrenches.items():
            self.wrench_pubs[name].put(Wrench(force=w[:3], torque=w[3:]))
        if self.base_pub is not None:
            self.base_pub.put(BaseState(pose=state.base_pose, velocity=state.base_velocity))

    def stall_is_fault(self) -> bool:
        return not self.follower.simulated  # a real robot's loop; a simulation's stalls are the host's

    def report(self) -> dict:
        streams = {}
        gates = dict(self.gates)
        if self.base_gate is not None:
            gates["base"] = self.base_gate
        for name, gate in gates.items():
            c = gate.counters
            streams[name] = {"state": gate.state(), "accepted": c.accepted, "rejected": c.rejected,
                             "clamped": c.clamped, "last_reject": c.last_reject}
        return streams

    def status(self) -> str:
        holding = [name for name, s in self.report().items() if s["state"] == "holding"]
        rejected = sum(s["rejected"] for s in self.report().values())
        parts = [f"holding: {', '.join(holding)}" if holding else "tracking"]
        if rejected:
            parts.append(f"{rejected} commands rejected")
        return "; ".join(parts)

    def teardown(self) -> None:
        self.follower.stop()

