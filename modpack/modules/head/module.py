"""The head module (paper 3.2.3): Vision Pro head pose -> neck command, base motion
decoupled, head camera streamed back to the headset.

Per tick (head.rate_hz): the newest headset pose (headset.py) and the base pose at its
arrival (state/base) go through the paper's mapping (mapping.py) and the robot's neck
solver (neck_solvers.py, chosen by the robot's head action representation); the command is
published on cmd/<head group> and, with what it reaches, on head/target (the head action
for the recorder). No pose for head.timeout: the neck holds; poses back within
head.reengage_after carry on through the same reference, the first after a longer gap, a
reconnect or a tracking jump of the headset re-references. With operator=scripted the
module starts a scripted headset (a child process serving avp-stream's gRPC protocol,
fake_headset.py) and connects to it like to the real one.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import queue
import time

import numpy as np
import pinocchio as pin

from modpack.bus import keys
from modpack.bus.messages import BaseState, JointCommand, JointState
from modpack.modules.head.controller import BaseHistory, HeadController, planar, planar_velocity
from modpack.modules.head.head_jump import HeadJumps
from modpack.modules.head.fake_headset import BODY_FIELDS, FakeHeadsetError, pick_loopback_address, run_scripted_headset
from modpack.modules.head.headset import HeadsetClient
from modpack.modules.head.mapping import HeadMapping, MappingError, xyz_rot6d
from modpack.modules.head.messages import STATUS_STREAM, TARGET_STREAM, HeadStatus, HeadTarget
from modpack.modules.head.neck_solvers import SolverError, head_action_segment, make_solver
from modpack.modules.head.video import HeadVideo, VideoError, head_cameras
from modpack.modules.module import Module
from modpack.robots.odometry_jump import OdometryJumps
from modpack.robots.model import RobotModel, RobotModelError
from modpack.runtime.process import FatalError
from modpack.bus.reports import to_json

STATUS_PERIOD = 0.5  # s between head/status reports
SCRIPTED_START_TIMEOUT = 30.0  # s for the scripted headset to listen, at least (bus.ready_timeout if longer)


def no_pose_reason(headset: dict) -> str:
    """Why the neck holds before any pose was accepted (from HeadsetClient.summary): no headset
    answers, or one streams but every pose it sends is refused."""
    if headset["rejected"]:
        return (f"holding: every headset pose rejected ({headset['rejected']} so far: not finite or not a "
                f"rotation) from {headset['address']}")
    return f"holding: no headset at {headset['address']}" + (f" ({headset['last_error']})" if headset["last_error"] else "")


class HeadModule(Module):
    @classmethod
    def drives(cls, cfg) -> list[str]:
        group = cfg.robot.head_group
        return [group] if group else []

    @classmethod
    def outputs(cls, cfg) -> dict[str, type]:
        return {TARGET_STREAM: HeadTarget}

    @classmethod
    def missing_devices(cls, cfg) -> list[str]:
        if cfg.operator.kind == "scripted" or cfg.modules.head.headset_ip:
            return []
        return ["modules.head.headset_ip is not set: the Vision Pro's address, which the Tracking Streamer "
                "app shows (e.g. modules.head.headset_ip=192.168.1.30)"]

    def __init__(self, cfg, bus, name, options=None):
        super().__init__(cfg, bus, name, options)
        head = cfg.modules.head
        self.head_cfg = head
        self.rate_hz = float(head.rate_hz)
        self.group_name = cfg.robot.head_group
        if not self.group_name:
            raise FatalError(f"robot {cfg.robot.name} has no head group (robot.head_group): nothing for the head module to move")
        try:
            self.model = RobotModel(cfg.robot)
            self.solver = make_solver(cfg, self.model)
            self.mapping = HeadMapping(head.basis)
        except (SolverError, MappingError, RobotModelError) as err:
            raise FatalError(str(err)) from None
        self.group = self.model.groups[self.group_name]
        self.controller = HeadController(self.solver, self.mapping, float(head.timeout), self.group.max_acceleration,
                                         reengage_after=float(head.reengage_after))
        self.segment = head_action_segment(cfg.robot)
        self.representation = self.segment.representation if self.segment is not None else self.solver.name
        if self.representation not in (self.solver.name, "xyz_rot6d"):
            raise FatalError(f"the {self.solver.name} neck solver cannot fill a {self.representation} head action")
        try:
            self.video_cameras = head_cameras(cfg.robot, head) if head.stream_video else []
        except VideoError as err:
            raise FatalError(str(err)) from None
        self.scripted = cfg.operator.kind == "scripted"
        # the neck itself, and the groups whose joints carry it (rby1m: the torso), whose
        # measured joints place the neck's root; the arms on the same model do not
        self.model_groups = [self.group_name] + self._carrying_groups()
        self.client: HeadsetClient | None = None
        self.video: HeadVideo | None = None
        self.child = None
        self.body = None  # operator=scripted: the scripted body, shared with the child (fake_headset.BODY_FIELDS)
        self.headset_ip = str(head.headset_ip or "")  # operator=scripted: the fake headset's, once it runs
        self.ready_at: float | None = None
        self._next_status = 0.0
        self._announced = 0
        self._next_child_check = 0.0
        self.command_count = 0
        self.stopped = False

    # -- life cycle
    def _carrying_groups(self) -> list[str]:
        pm = self.group.instance.model
        carriers, j = set(), pm.parents[pm.getJointId(self.group.joint_names[0])]
        while j > 0:
            carriers.add(pm.names[j])
            j = pm.parents[j]
        return [n for n, g in self.model.groups.items()
                if n != self.group_name and g.instance is self.group.instance and carriers & set(g.joint_names)]

    def setup(self) -> None:
        bus = self.bus
        self.state_subs = {g: bus.subscribe(keys.state_stream(g), JointState) for g in self.model_groups}
        self.has_base = self.cfg.robot.base is not None
        self.base_history = BaseHistory()
        self._odometry_jumped = False  # set by the bus's thread, acted on by the loop
        if self.has_base:
            b = self.cfg.robot.base
            # twice the base's own limits: a state faster than that is a jump, not a drive
            self.odometry = OdometryJumps(2 * float(b.max_linear_velocity), 2 * float(b.max_angular_velocity))
        if self.scripted:
            self.body = mp.get_context("spawn").Array("d", len(BODY_FIELDS))
        if self.has_base:
            bus.subscribe(keys.BASE_STATE, BaseState, self._on_base_state)
        self.cmd_pub = bus.publisher(keys.command_stream(self.group_name), JointCommand)
        self.target_pub = bus.publisher(TARGET_STREAM, HeadTarget)
        self.status_pub = bus.publisher(STATUS_STREAM, HeadStatus)
        if self.scripted:
            self._start_scripted_headset()
        elif not self.headset_ip:
            raise FatalError(self.missing_devices(self.cfg)[0])
        if self.video_cameras:
            port = 0 if self.scripted else int(self.head_cfg.video_port)
            try:
                self.video = HeadVideo(bus, self.cfg.robot, self.head_cfg, self.headset_ip, port).start()
            except VideoError as err:
                raise FatalError(str(err)) from None
        jumps = HeadJumps(float(self.head_cfg.max_head_speed), float(self.head_cfg.max_head_turn_rate),
                          longest_dt=float(self.head_cfg.timeout))
        self.client = HeadsetClient(self.headset_ip, reconnect_interval=float(self.head_cfg.reconnect_interval),
                                    metadata=self.video.metadata if self.video is not None else None,
                                    jumps=jumps).start()

    def _on_base_state(self, msg: BaseState) -> None:
        if self.odometry.jumped(msg.pose, msg.stamp):
            self.base_history = BaseHistory()  # (no base pose interpolated across the jump)
            self._odometry_jumped = True
        self.base_history.add(time.monotonic(), msg.stamp, msg.pose, msg.velocity)
        pose = planar(msg.pose)
        if self.body is not None and pose is not None:  # the scripted operator's body is where the base is
            velocity = planar_velocity(msg.velocity)
            with self.body.get_lock():
                self.body[:] = [1.0, *pose.tolist(), *velocity.tolist(), time.monotonic()]

    def _start_scripted_headset(self) -> None:
        ctx = mp.get_context("spawn")
        self.child_stats = ctx.Array("d", 4)
        # a pipe, not an Event: an Event's set() waits for every waiter to wake, forever for one
        # that died in its wait (a SIGTERM to the whole process group left the module hung)
        stop_end, self.child_stop = ctx.Pipe(duplex=False)
        ready = ctx.Queue()
        script = self.cfg.operator.scripted
        try:
            host = pick_loopback_address()
        except FakeHeadsetError as err:
            raise FatalError(str(err)) from None
        spec = {
            "host": host, "rate_hz": float(self.head_cfg.scripted_rate_hz), "basis": np.asarray(self.mapping.B).tolist(),
            "T_b_c0": self.solver.camera_pose(self.group.home).homogeneous.tolist(),
            "amplitude": float(script.head_amplitude), "period": float(script.head_period),
            "recording": self.head_cfg.scripted_recording,
            "receive_video": bool(self.head_cfg.scripted_receive_video and self.video_cameras),
        }
        if self.options.get("expert"):  # the expert operator moves the head (operator/head)
            from modpack.bus.follow import child_settings

            spec["follow"] = {"bus": child_settings(self.bus), "stream": keys.OPERATOR_HEAD}
        child = ctx.Process(target=run_scripted_headset, name="modpack-scripted-headset",
                            args=(spec, self.body, self.child_stats, ready, stop_end), daemon=True)
        child.start()
        self.child = child  # only a started child is joined at teardown
        start_timeout = max(SCRIPTED_START_TIMEOUT, float(self.cfg.bus.ready_timeout))
        deadline = time.monotonic() + start_timeout
        while True:
            try:
                error = ready.get(timeout=0.2)
                break
            except queue.Empty:
                if not self.child.is_alive():
                    raise FatalError(f"the scripted headset exited during start-up (code {self.child.exitcode})") from None
                if time.monotonic() > deadline:
                    raise FatalError(f"the scripted headset did not start within {start_timeout:.0f} s") from None
        if error:
            raise FatalError(error)
        self.headset_ip = host

    def teardown(self) -> None:
        """Stop the scripted headset, the pose client and the video side by side (the
        supervisor allows 5 s in all)."""
        self.stopped = True
        if self.child is not None:
            try:
                self.child_stop.send_bytes(b"stop")
            except OSError:  # it is gone already
                pass
        if self.client is not None:
            self.client.close(timeout=1.0)
        if self.video is not None:
            self.video.stop()
        if self.child is not None:
            self.child.join(2.0)
            if self.child.is_alive():
                self.child.terminate()
                self.child.join(1.0)
            if self.child.is_alive():
                self.child.kill()

    # -- the loop
    def _measured(self):
        for g, sub in self.state_subs.items():
            if sub.latest is None:
                return None
        for g, sub in self.state_subs.items():
            if g != self.group_name:
                self.model.set_positions(g, np.asarray(sub.latest.position, float))
        neck = self.state_subs[self.group_name].latest
        return np.asarray(neck.position, float), np.asarray(neck.velocity, float)

    def step(self, now: float) -> None:
        if self.child is not None and now >= self._next_child_check:
            self._next_child_check = now + 1.0
            if not self.child.is_alive():
                raise FatalError(f"the scripted headset exited (code {self.child.exitcode})")
        measured = self._measured()
        if measured is None or (self.has_base and not len(self.base_history)):
            return
        if self.ready_at is None:
            self.ready_at = now
        q, dq = measured
        if self._odometry_jumped:
            self._odometry_jumped = False
            self.controller.rereference()
        pose = self.client.latest()
        T_base = self.base_history.se3_at(pose.arrival if pose is not None else now) if self.has_base else pin.SE3.Identity()
        cmd = self.controller.step(now, pose, T_base, q, dq)
        if self.video is not None and self.client.connects > self._announced:
            if self._announced:  # the first connect is announced by start_webrtc itself
                self.video.announce()
            self._announced = self.client.connects
        self.cmd_pub.put(JointCommand(position=cmd.q, gripper=np.zeros(0)))
        self.command_count += 1
        self.target_pub.put(HeadTarget(
            action=self._action(cmd.solution), representation=self.representation,
            segment=self.segment.name if self.segment is not None else "",
            position=cmd.q, target=xyz_rot6d(cmd.target),
            position_error=cmd.solution.position_error, rotation_error=cmd.solution.rotation_error,
            clamped=cmd.solution.clamped, holding=cmd.holding, pose_age=cmd.pose_age,
        ))
        if now >= self._next_status:
            self._next_status = now + STATUS_PERIOD
            self.status_pub.put(HeadStatus(report=to_json(self.report(now))))

    def _action(self, solution) -> np.ndarray:
        if self.representation == self.solver.name:
            return self.solver.action(solution)
        return xyz_rot6d(solution.achieved)

    # -- figures
    def report(self, now: float) -> dict:
        c = self.controller
        solve = c.solve_ms()
        last = c.last
        out = {
            "headset": None if self.client is None else self.client.summary(now),
            "neck": {
                "solver": self.solver.name, "commands": self.command_count, "engagements": c.engagements,
                "holding": None if last is None else last.holding,
                "clamped": None if last is None else last.solution.clamped,
                "clamped_ticks": c.clamped_ticks,
                "position_error_mm": None if last is None else round(last.solution.position_error * 1e3, 2),
                "rotation_error_deg": None if last is None else round(math.degrees(last.solution.rotation_error), 2),
                "solve_p50_ms": None if solve is None else round(solve[0], 3),
                "solve_p99_ms": None if solve is None else round(solve[1], 3),
                "solve_max_ms": None if solve is None else round(solve[2], 3),
            },
            "video": None if self.video is None else self.video.summary(now),
        }
        if self.child is not None:
            s = list(self.child_stats[:])
            out["scripted_headset"] = {"address": self.headset_ip, "poses_sent": int(s[0]), "streams": int(s[1]),
                                       "video_frames_received": int(s[2]), "video_rate_hz": s[3]}
        return out

    def status(self) -> str:
        now = time.monotonic()
        if self.client is None:
            return "starting"
        if self.ready_at is None:
            return "waiting for robot state"
        c = self.controller
        last = c.last
        h = self.client.summary(now)
        parts = []
        if last is None or last.holding:
            if h["poses"] == 0:
                parts.append(no_pose_reason(h))
            elif not self.stopped:
                parts.append(f"stale: holding (last pose {h['age_ms']:.0f} ms ago)")
            else:
                parts.append("holding")
        elif last.solution.clamped:
            parts.append(f"clamped: {last.solution.position_error * 1e3:.0f} mm / "
                         f"{math.degrees(last.solution.rotation_error):.1f} deg out of reach")
        else:
            parts.append("tracking")
        if h["poses"] and self.stopped:  # the summary: whole-run figures
            mean = h["mean_rate_hz"]
            parts.append(f"{h['poses']} poses" + (f" at {mean:.0f} Hz, max gap {h['gap_max_ms']:.0f} ms" if mean else ""))
        elif h["poses"]:
            parts.append(f"pose {h['rate_hz']:.0f} Hz age {h['age_ms']:.0f} ms")
        if h["poses"] and h["rejected"]:
            parts.append(f"{h['rejected']} poses rejected (not finite or not a rotation)")
        if h["jumps"]:
            parts.append(f"{h['jumps']} tracking jump{'s' if h['jumps'] != 1 else ''} re-referenced")
        solve = c.solve_ms()
        if solve is not None:
            parts.append(f"{self.solver.name} {solve[0]:.2f} ms" + (f" (p99 {solve[1]:.2f})" if self.stopped else ""))
        if c.clamped_ticks and self.stopped:
            parts.append(f"clamped {c.clamped_ticks} ticks")
        if self.video is not None:
            v = self.video.summary(now)
            if v["frames_sent"]:
                rate = "" if self.stopped else f" {v['rate_hz']:.0f} fps"
                parts.append(f"video {v['frames_sent']} frames{rate} latency p50 {v['latency_p50_ms']:.0f} "
                             f"p99 {v['latency_p99_ms']:.0f} ms")
            else:
                parts.append(f"video {v['state']}" + (f" ({v['error']})" if v["error"] else ""))
        return " | ".join(parts)


MODULE = HeadModule
