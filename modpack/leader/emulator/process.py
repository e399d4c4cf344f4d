"""The emulator in its own process: one pseudo-terminal per arm, serving Protocol 2.0 on the
master end while the arm's physics runs in real time.

`python -m modpack.leader.emulator.process` reads one JSON line of `EmulatorOptions` on stdin,
prints `{"ports": {arm: "/dev/pts/N"}}`, then answers JSON control lines (inject a fault,
report the true state, stop) until stdin closes or it is signalled; it also exits when its
parent dies. `EmulatorProcess` is the parent's handle.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import subprocess
import sys
import termios
import time
import tty
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional


@dataclass
class EmulatorOptions:
    leader: str  # folder of the generated leader arm (motors.yaml, leader.urdf)
    arms: list[str] = field(default_factory=lambda: ["left_arm", "right_arm"])
    q0: dict = field(default_factory=dict)  # arm -> start pose (rad, leader joints); default: zeros clipped to limits
    hand: bool = False  # a scripted operator's hand moves the arms
    hand_amplitude: float = 0.25  # rad, joint sweep of the scripted hand's target
    hand_period: float = 4.0  # s
    hand_waits: bool = False  # the scripted hand holds the arm until the "start_hand" command
    hand_stiffness: float = 400.0  # N/m of the hand spring
    seed: int = 0
    mounting: dict = field(default_factory=dict)  # arm -> {"direction": [...], "offset": [...], "turns": [...]}
    friction_scale: float = 1.0  # unitless, scales the estimated servo friction
    faults: dict = field(default_factory=dict)  # arm -> {"drop_probability": p} applied at start
    fast_sync_read: bool = True  # the emulated firmware answers Fast Sync Read (False: firmware too old for it)
    slice_us: Optional[int] = None  # us, scheduler slice the emulator asks for, as the loop it answers does (realtime.cpu_slice_us)
    fifo_priority: Optional[int] = None  # SCHED_FIFO priority the emulator's thread asks for, as the loop it answers does (realtime.cpu_fifo_priority): servos answer in their own time, not the PC's, so a busy PC should not make the emulated ones slow; None: the normal class
    wait_for_quiet_bus: bool = True  # False: the physics never waits for the bus (a reference: what the waiting costs)
    # the expert operator's hand (bus.follow): {"bus": child bus settings, "arms": {arm: {"stream": key,
    # "sign": [...], "offset": [...] (follower joint = sign * leader joint + offset), "gripper": [lower m,
    # upper m, trigger travel rad]}}}; empty: no expert
    follow: dict = field(default_factory=dict)


QUIET_S = 0.0002  # s without an instruction before the physics runs (a tick's reads and writes come closer)
RETURN_DELAY_UNIT = 2e-6  # s per step of Return Delay Time(9)
OVERDUE_S = 4 * 0.002  # s an arm may fall behind while instructions keep coming before it takes a step among them
READ_BYTES = 256  # read from a client at most per round (about 18 pings, 0.3 ms of answering): the rest waits
HUNG_UP_POLL_S = 0.002  # s between looks at a port no client holds open (is one back?)


def _make_pty() -> tuple[int, str]:
    """A pseudo-terminal in raw mode; only its master side stays open here, so the port looks
    like a free adapter (lsof/fuser find nobody on it, and a client's `fuser -k` kills nobody)."""
    master, slave = os.openpty()
    for fd in (master, slave):
        tty.setraw(fd, termios.TCSANOW)
    path = os.ttyname(slave)
    os.close(slave)
    return master, path


def _status_packets(reply: bytes) -> list[tuple[int, bytes]]:
    """The status packets in what an arm answered, each with the id of the servo whose Return
    Delay Time it waits (a Fast Sync/Bulk Read's one packet: the first block's servo)."""
    out = []
    k = 0
    while k + 7 <= len(reply):
        dxl_id = reply[k + 4]
        if dxl_id == 0xFE:  # fast status packet: the rest (it may stop short of its LEN)
            out.append((reply[k + 9] if k + 9 < len(reply) else dxl_id, reply[k:]))
            break
        end = k + 7 + (reply[k + 5] | reply[k + 6] << 8)
        out.append((dxl_id, reply[k:end]))
        k = end
    else:
        if k < len(reply):  # a fragment (not from this emulator): sent as it is
            out.append((-1, reply[k:]))
    return out


def _return_delay(arm, dxl_id: int) -> float:
    servo = arm.servos.get(dxl_id)
    return servo.table[9] * RETURN_DELAY_UNIT if servo is not None else 0.0


def serve(options: EmulatorOptions, control_in, control_out) -> None:
    """Run the emulator until stdin closes, a stop command, SIGINT/SIGTERM or the parent's death.

    The bus comes first and the physics waits for a quiet bus: real servos integrate nothing
    on the PC, so the emulator steps its physics once no instruction has arrived for
    `QUIET_S` (the loop has finished its tick's reads and writes) or once it has fallen a
    whole step behind. Each step is stamped with its own time (`advance(now)` integrates in
    fixed steps up to now), so the delay changes when the work is done, not the motion; it
    keeps the emulator from taking the CPU in the middle of the loop's tick. A step overdue is
    taken even while instructions wait (one at a time, the bus served between them), and the
    time an answer waits out its Return Delay Time is free for the physics.
    """
    from modpack.leader.dxl import load_motors
    from modpack.leader.emulator.bus import EmulatedArm, HandScript, Mounting

    motors = load_motors(Path(options.leader))
    if options.slice_us:
        from modpack.runtime.realtime import request_slice

        request_slice(options.slice_us)  # a refusal only costs steadiness; the loop reports its own
    if options.fifo_priority:
        from modpack.runtime.realtime import Realtime

        Realtime(None, None, options.fifo_priority).enter_fifo()  # likewise; threads it starts stay normal
    stop = {"flag": False}

    def on_signal(signum, frame):
        stop["flag"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    parent = os.getppid()
    now = time.monotonic()
    arms: dict[str, EmulatedArm] = {}
    fds: dict[int, str] = {}
    hung: dict[int, float] = {}  # master fd -> when to look again whether a client holds its port
    pending: dict[int, deque] = {}  # master fd -> (due, status packet) waiting out Return Delay Time
    ports: dict[str, str] = {}
    def build(k: int, name: str, now: float) -> EmulatedArm:
        mount = options.mounting.get(name)
        mounting = Mounting(**mount) if mount else None
        script = HandScript(enabled=options.hand, amplitude=options.hand_amplitude, period=options.hand_period,
                            seed=options.seed + k, wait_for_start=options.hand_waits)
        arm = EmulatedArm(motors, q0=options.q0.get(name), mounting=mounting, script=script,
                          friction_scale=options.friction_scale, start_time=now,
                          fast_sync_read=options.fast_sync_read)
        arm.body.hand.stiffness = options.hand_stiffness
        for kind, value in options.faults.get(name, {}).items():
            arm.inject(kind, probability=value) if kind == "drop_probability" else arm.inject(kind, count=int(value))
        return arm

    for k, name in enumerate(options.arms):
        arm = build(k, name, now)
        master, path = _make_pty()
        arms[name] = arm
        fds[master] = name
        hung[master] = now  # no client yet: the master reads EIO until one opens the port
        ports[name] = path
    follow = _follow(options.follow)
    for name, arm in arms.items():
        _attach_hand(arm, follow, options.follow.get("arms", {}).get(name))
    for arm in arms.values():  # the time building them took, integrated before a client can ask
        arm.advance(time.monotonic())
    control_out.write(json.dumps({"ports": ports, "pid": os.getpid()}) + "\n")
    control_out.flush()
    control_fd = control_in.fileno()
    next_check = now + 0.5
    last_input = now
    quiet_s = QUIET_S if options.wait_for_quiet_bus else 0.0

    def serve_bytes(fd: int, data: bytes, now: float) -> None:
        """Answer what a client wrote; each status packet waits its servo's Return Delay Time
        after the one before it in the same answer (a sync read's), the first after the
        instruction's arrival, and never goes out before an earlier answer."""
        nonlocal last_input
        last_input = now
        arm = arms[fds[fd]]
        reply = arm.handle(data, now)  # answered from the registers (two physics steps old at most)
        if not reply:
            return
        queue = pending.setdefault(fd, deque())
        at = now
        for dxl_id, packet in _status_packets(reply):
            at += _return_delay(arm, dxl_id)
            if queue:
                at = max(at, queue[-1][0])
            if at <= now and not queue:
                send(fd, packet)
            else:
                queue.append((at, packet))

    def send(fd: int, packet: bytes) -> None:
        try:
            os.write(fd, packet)
        except OSError:
            pass  # the client closed the port meanwhile: the answer is lost, as on a cut cable

    def hang_up(fd: int, now: float) -> None:
        hung[fd] = now + HUNG_UP_POLL_S
        pending.pop(fd, None)

    def read(fd: int, now: float) -> None:
        try:
            data = os.read(fd, READ_BYTES)
        except OSError:  # EIO: no client holds the port open
            hang_up(fd, now)
            return
        if not data:
            hang_up(fd, now)
            return
        serve_bytes(fd, data, now)

    def flush(now: float) -> None:
        nonlocal last_input
        for fd, queue in pending.items():
            while queue and queue[0][0] <= now:
                send(fd, queue.popleft()[1])
                last_input = now  # the bus is busy until the client has had its answer

    def next_due() -> float:  # the next answer to send, or the next look at a port no client holds
        times = [q[0][0] for q in pending.values() if q]
        return min(min(times, default=math.inf), min(hung.values(), default=math.inf))

    try:
        while not stop["flag"]:
            now = time.monotonic()
            due = min(arm.t for arm in arms.values()) + EmulatedArm.PHYSICS_DT
            quiet_at = last_input + quiet_s
            wake = min(max(due, min(quiet_at, due + EmulatedArm.PHYSICS_DT)), next_due())
            served = [fd for fd in fds if fd not in hung]
            ready, _, _ = select.select(served + [control_fd], [], [], max(0.0, wake - now))
            now = time.monotonic()
            flush(now)
            for fd in [fd for fd, at in hung.items() if at <= now]:
                # a hung-up port reads EIO at once; a port a client holds open (again) is quiet
                # or has its first instruction waiting
                if select.select([fd], [], [], 0)[0]:
                    del hung[fd]
                    read(fd, now)
                else:
                    del hung[fd]
            for fd in ready:
                if fd == control_fd:
                    line = control_in.readline()
                    if not line:
                        stop["flag"] = True
                        break
                    request = json.loads(line)
                    if request.get("cmd") == "reset":  # power-cycle every arm: fresh servos and pose
                        for k, name in enumerate(options.arms):
                            arms[name] = build(k, name, time.monotonic())
                            _attach_hand(arms[name], follow, options.follow.get("arms", {}).get(name))
                        for arm in arms.values():
                            arm.advance(time.monotonic())
                        reply = {"ok": True}
                    else:
                        reply = _control(arms, request, stop)
                    control_out.write(json.dumps(reply) + "\n")
                    control_out.flush()
                    continue
                if fd not in hung:
                    read(fd, now)
            flush(time.monotonic())
            if now >= next_check:
                next_check = now + 0.5
                if os.getppid() != parent:
                    break
            due = min(arm.t for arm in arms.values()) + EmulatedArm.PHYSICS_DT
            # The bus is busy while an instruction came in the last quiet_s. An answer that waits
            # out its Return Delay Time leaves the emulator idle till then: the physics may run
            # (flush() after each arm sends what fell due meanwhile, at most a step late).
            busy = options.wait_for_quiet_bus and now < last_input + quiet_s
            if now < due or (busy and now < due + EmulatedArm.PHYSICS_DT):
                continue  # nothing to integrate yet, or the bus is busy and we are less than a step behind
            # Physics one arm at a time, the one furthest behind first, up to now (or
            # EmulatedArm.MAX_BEHIND). An instruction that arrives meanwhile is answered first,
            # unless that arm is OVERDUE_S behind: then it catches up half of that all the same
            # before the bus is served again, or a client that never pauses, or writes faster
            # than this loop takes it in, would starve it (READ_BYTES keeps each round's share of
            # the bus short). An answer that falls due during a step goes out after it: late,
            # never early.
            served = [fd for fd in fds if fd not in hung]
            for arm in sorted(arms.values(), key=lambda a: a.t):
                t = time.monotonic()
                if t < arm.t + EmulatedArm.PHYSICS_DT:
                    continue
                if options.wait_for_quiet_bus and served and select.select(served, [], [], 0)[0]:
                    if t >= arm.t + OVERDUE_S:  # caught up to half of that, then the bus again
                        arm.advance(t - OVERDUE_S / 2)
                        flush(time.monotonic())
                    break
                arm.advance(t)
                flush(time.monotonic())
    finally:
        for fd in fds:
            try:
                os.close(fd)
            except OSError:
                pass
        if follow is not None:
            follow.close()


def _follow(spec: dict):
    """The bus connection the expert's hand targets come over (None without an expert)."""
    if not spec:
        return None
    from modpack.bus.follow import Follow
    from modpack.bus.messages import JointCommand

    return Follow(spec["bus"], "leader-emulator", {a["stream"]: JointCommand for a in spec["arms"].values()})


def _attach_hand(arm, follow, spec: Optional[dict]) -> None:
    """The expert's hand on `arm`: follower joint targets mapped to leader joints, the follower
    gripper opening to a trigger squeeze (the arms module's mapping, run backwards)."""
    if follow is None or spec is None:
        return
    import numpy as np

    sign, offset = np.asarray(spec["sign"], float), np.asarray(spec["offset"], float)
    lower, upper, travel = (float(v) for v in spec["gripper"])
    stream = spec["stream"]
    hold = arm.body.q.copy()  # before the expert's first target the hand holds the arm where it starts

    def target():
        msg = follow.latest(stream)
        if msg is None:
            return hold, 0.0
        q = sign * (np.asarray(msg.position, float) - offset)
        squeeze = 0.0
        if len(msg.gripper) and upper > lower:
            squeeze = travel * min(1.0, max(0.0, (upper - float(msg.gripper[0])) / (upper - lower)))
        return q, squeeze

    arm.follow = target


def _control(arms, request: dict, stop: dict) -> dict:
    cmd = request.get("cmd")
    try:
        if cmd == "state":
            return {"ok": True, "state": {name: arm.state() for name, arm in arms.items()}}
        if cmd == "inject":
            arm = arms[request["arm"]]
            arm.inject(request["kind"], servo_id=request.get("id"), count=int(request.get("count", 1)),
                       probability=float(request.get("probability", 0.0)), bits=int(request.get("bits", 0x20)))
            return {"ok": True}
        if cmd == "set_pose":
            import numpy as np

            arm = arms[request["arm"]]
            arm.body.q = np.clip(np.asarray(request["q"], float), arm.body.lower, arm.body.upper)
            arm.body.v[:] = 0.0
            return {"ok": True}
        if cmd == "start_hand":
            for arm in arms.values():
                arm.start_hand()
            return {"ok": True}
        if cmd == "stop":
            stop["flag"] = True
            return {"ok": True}
        return {"ok": False, "error": f"unknown command {cmd!r}"}
    except (KeyError, ValueError) as err:
        return {"ok": False, "error": str(err)}


class EmulatorError(RuntimeError):
    """The emulator did not start or stopped answering (one line)."""


class EmulatorProcess:
    """Starts the emulator as a child process and talks to it over its stdin/stdout."""

    def __init__(self, options: EmulatorOptions, start_timeout: float = 120.0):
        self.options = options
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "modpack.leader.emulator.process"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1,
        )
        self.proc.stdin.write(json.dumps(asdict(options)) + "\n")
        self.proc.stdin.flush()
        first = self._readline(start_timeout)
        if first is None:
            err = self._stderr_tail()
            self.stop()
            raise EmulatorError(f"leader emulator did not start: {err or 'no answer'}")
        self.ports: dict[str, str] = json.loads(first)["ports"]

    def _readline(self, timeout: float) -> Optional[str]:
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not ready:
            return None
        line = self.proc.stdout.readline()
        return line or None

    def _stderr_tail(self) -> str:
        if self.proc.poll() is None:
            return ""
        text = (self.proc.stderr.read() or "").strip().splitlines()
        return text[-1] if text else f"exit code {self.proc.returncode}"

    def request(self, payload: dict, timeout: float = 30.0) -> dict:
        """One control request (inject, state, set_pose: never a servo's own path) and its
        reply; a loaded host held a busy emulator's reply past 5 s."""
        if self.proc.poll() is not None:
            raise EmulatorError(f"leader emulator exited: {self._stderr_tail()}")
        self.proc.stdin.write(json.dumps(payload) + "\n")
        self.proc.stdin.flush()
        line = self._readline(timeout)
        if line is None:
            raise EmulatorError("leader emulator did not answer")
        reply = json.loads(line)
        if not reply.get("ok"):
            raise EmulatorError(reply.get("error", "request refused"))
        return reply

    def inject(self, arm: str, kind: str, **params) -> None:
        self.request({"cmd": "inject", "arm": arm, "kind": kind, **params})

    def state(self, arm: str) -> dict:
        return self.request({"cmd": "state"})["state"][arm]

    def set_pose(self, arm: str, q) -> None:
        self.request({"cmd": "set_pose", "arm": arm, "q": [float(x) for x in q]})

    def start_hand(self) -> None:
        """The scripted hands (EmulatorOptions.hand_waits) start their sweeps."""
        self.request({"cmd": "start_hand"})

    def reset(self) -> None:
        """Power-cycle the emulated arms: fresh control tables, no faults, start poses."""
        self.request({"cmd": "reset"})

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 5.0) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
            except OSError:
                pass
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
        for stream in (self.proc.stdout, self.proc.stderr):
            try:
                stream.close()
            except OSError:
                pass

    def __enter__(self) -> "EmulatorProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


EMULATOR_NICE = -10  # the servos are hardware with CPUs of their own: ahead of the host's other work where allowed


def _ahead_of_the_host() -> None:
    """Servos answer whatever the host is doing; an emulator starved by a loaded host answers
    after the driver's real packet timeout instead. Ask for a higher priority (CAP_SYS_NICE or
    root; otherwise it runs as it is: the timeouts are not loosened for it)."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, EMULATOR_NICE)
    except OSError:
        pass


def main() -> None:
    _ahead_of_the_host()
    line = sys.stdin.readline()
    if not line:
        return
    options = EmulatorOptions(**json.loads(line))
    serve(options, sys.stdin, sys.stdout)


if __name__ == "__main__":
    main()
