"""An emulated Dynamixel bus: the servos of one leader arm behind one pseudo-terminal, with
the arm's physics, a scripted operator's hand, and injected faults.

`EmulatedArm.handle(bytes)` takes what the driver wrote and returns what the servos answer;
`advance(now)` integrates the physics up to `now`. Both are plain methods, so the physics can
also be stepped in simulated time (tests) without a pty.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
import pinocchio as pin

from modpack.leader import dxl
from modpack.leader.catalog import load_catalog
from modpack.leader.dxl import LeaderMotors
from modpack.leader.emulator import protocol as p
from modpack.leader.emulator.modes import ServoModes
from modpack.leader.emulator.physics import ArmBody
from modpack.leader.emulator.servo import MOVING_THRESHOLD, EmulatedServo

READS = (p.READ, p.SYNC_READ, p.FAST_SYNC_READ, p.BULK_READ, p.FAST_BULK_READ)  # answered at Status Return Level 1
CHANGE_IDS = (p.WRITE, p.ACTION, p.SYNC_WRITE, p.BULK_WRITE, p.FACTORY_RESET)  # may write ID(7)
FACTORY_RESET_KEEPS = {0xFF: (), 0x01: (dxl.ID,), 0x02: (dxl.ID, dxl.BAUD_RATE)}  # P1 -> registers kept
CLEAR_MULTI_TURN = bytes([0x01, 0x44, 0x58, 0x4C, 0x22])
PULSES_PER_TURN = 4096


@dataclass
class Mounting:
    """How each servo's horn sits on its joint: servo angle = direction * q + offset + 2 pi turns."""

    direction: list[int]
    offset: list[float]  # rad
    turns: list[int]  # multi-turn count the servo reports after power-up (0 normally)


@dataclass
class HandScript:
    """The scripted operator: the hand grabs the tip and moves its target along a joint sweep."""

    enabled: bool = False
    amplitude: float = 0.25  # rad per joint
    period: float = 4.0  # s
    seed: int = 0
    fade_in: float = 1.0  # s, the sweep's amplitude grows from 0 over this time
    # True: the hand holds the arm where it starts until start_hand() (an operator holds the
    # leader at the follower's pose until the robot has engaged, then moves)
    wait_for_start: bool = False


@dataclass
class FaultPlan:
    drop_replies: int = 0  # the next n status packets are not sent
    drop_probability: float = 0.0  # each status packet is lost with this probability
    crc_errors: int = 0  # the next n status packets carry a bad CRC
    rng: random.Random = field(default_factory=lambda: random.Random(0))


class EmulatedArm:
    PHYSICS_DT = 0.002  # s (implicit springs and damping keep the light wrist stable at this step)
    # s the physics catches up at most in one call (10 steps, 3-8 ms of work): behind that, time
    # is dropped (the arm slows, the bus stays answered)
    MAX_BEHIND = 0.02
    TARGET_PERIOD = 0.01  # s between updates of the scripted hand's target

    def __init__(self, motors: LeaderMotors, q0=None, mounting: Optional[Mounting] = None,
                 script: Optional[HandScript] = None, friction_scale: float = 1.0, start_time: float = 0.0,
                 fast_sync_read: bool = True):
        catalog = load_catalog()
        self.fast_sync_read = fast_sync_read  # False: firmware older than Fast Sync Read (the servos ignore 0x8A)
        self._firmware_fast = fast_sync_read
        self.motors = motors
        n = motors.dof
        self.body = ArmBody.from_urdf(motors.urdf, [j.servo for j in motors.joints], q0=q0,
                                      lower=[j.lower for j in motors.joints] if all(j.lower is not None for j in motors.joints) else None,
                                      upper=[j.upper for j in motors.joints] if all(j.upper is not None for j in motors.joints) else None,
                                      friction_scale=friction_scale)
        self.mounting = mounting or Mounting([1] * n, [0.0] * n, [0] * n)
        self.servos: dict[int, EmulatedServo] = {}
        self.joint_servos: list[EmulatedServo] = []
        self.kt: list[float] = []
        for row in motors.joints:
            servo = EmulatedServo(row.bus_id, catalog[row.servo])
            self.servos[row.bus_id] = servo
            self.joint_servos.append(servo)
            self.kt.append(row.torque_per_current or catalog[row.servo].torque_per_current)
        # N m per mA at each joint, signed by how the horn is mounted
        self._torque_per_ma = np.array(self.mounting.direction, float) * np.array(self.kt) / 1000.0
        self.gripper_servo = None
        self.gripper_q = 0.0  # rad, trigger angle (servo frame); the spring of mode 5 holds it at its goal
        if motors.gripper is not None:
            self.gripper_servo = EmulatedServo(motors.gripper.bus_id, catalog[motors.gripper.servo])
            self.servos[motors.gripper.bus_id] = self.gripper_servo
        self.script = script or HandScript()
        # the expert operator's hand (when set): a callable -> (leader joint target rad, trigger
        # squeeze rad), or None for no hand on the arm; used when the script is off
        self.follow: Optional[Callable[[], Optional[tuple[np.ndarray, float]]]] = None
        self.faults = FaultPlan()
        self.parser = p.PacketParser()
        self.t = start_time
        self.t0 = start_time
        self.grip_squeeze = 0.0  # rad the scripted hand squeezes the trigger
        self._script_center = self.body.q.copy()
        rng = np.random.default_rng(self.script.seed)
        self._script_phase = rng.uniform(0, 2 * np.pi, n)
        self.dropped_time = 0.0  # s of physics skipped because the emulator fell behind
        self._next_target = start_time
        self.hand_started = not self.script.wait_for_start
        # refused_writes: Sync/Bulk Write data a servo refused (no status packet tells the client)
        self.counters = {"packets": 0, "crc_rejected": 0, "dropped": 0, "corrupted": 0, "refused_writes": 0}
        # servos whose ID a write or a Factory Reset made one that another servo already has:
        # id -> the ones not in `servos` (they hear that id too; their answers collide)
        self._doubles: dict[int, list[EmulatedServo]] = {}
        self._answering = p.PING  # the instruction being answered (Status Return Level decides who answers it)
        self.modes = ServoModes(self)  # the servos' drives per Operating Mode (position PID, PWM)
        self._publish_present()

    # ---------------------------------------------------------------- physics
    def servo_angle(self, i: int, q: float) -> float:
        m = self.mounting
        return m.direction[i] * q + m.offset[i] + 2 * math.pi * m.turns[i]

    def motor_torques(self) -> np.ndarray:
        """N m at each joint from the currents the servos drive now (mA x torque constant)."""
        return self._torque_per_ma * np.array([servo.goal_current_ma() for servo in self.joint_servos])

    def _script_target(self, t: float) -> Optional[pin.SE3]:
        s = self.script
        if not s.enabled:
            return None
        if not self.hand_started:
            ramp = 0.0  # the sweep's start: the arm held where it started
        else:
            ramp = min(1.0, max(0.0, (t - self.t0) / s.fade_in)) if s.fade_in > 0 else 1.0
        w = 2 * math.pi / s.period
        q = self._script_center + ramp * s.amplitude * np.sin(w * (t - self.t0) + self._script_phase) \
            - ramp * s.amplitude * np.sin(self._script_phase)
        q = np.clip(q, self.body.lower + 0.05, self.body.upper - 0.05)
        self.grip_squeeze = 0.4 * ramp * (0.5 - 0.5 * math.cos(w * (t - self.t0)))
        self.body.hand.posture = q
        return self.body.tip_pose(q)

    def start_hand(self) -> None:
        """The held hand starts its sweep now (physics time), fading in from where it held the arm."""
        if not self.hand_started:
            self.hand_started = True
            self.t0 = self.t

    def _follow_target(self) -> None:
        """The hand takes the expert's latest target: the tip pose of that posture, held by the
        hand spring (and the posture spring), and the trigger squeezed as the expert asks."""
        target = self.follow()
        if target is None:
            return
        q, squeeze = target
        q = np.clip(np.asarray(q, float), self.body.lower, self.body.upper)
        if self.body.hand.posture is not None and np.array_equal(q, self.body.hand.posture):
            self.grip_squeeze = float(squeeze)
            return  # the same target: the arm may rest (ArmBody.step skips a step that changes nothing)
        self.body.hand.posture = q
        self.body.hand.target = self.body.tip_pose(q)
        self.grip_squeeze = float(squeeze)

    def advance(self, now: float) -> None:
        """Integrate the physics up to `now` (s, same clock as start_time)."""
        behind = now - self.t
        if behind > self.MAX_BEHIND:
            self.dropped_time += behind - self.MAX_BEHIND
            self.t = now - self.MAX_BEHIND
        stepped = False
        modes = self.modes
        while self.t + self.PHYSICS_DT <= now + 1e-12:
            stepped = True
            self.t += self.PHYSICS_DT
            for servo in self.servos.values():
                servo.tick(self.t)
            if self.script.enabled and self.t >= self._next_target:
                self._next_target = self.t + self.TARGET_PERIOD
                self.body.hand.target = self._script_target(self.t)
            elif self.follow is not None and self.t >= self._next_target:
                self._next_target = self.t + self.TARGET_PERIOD
                self._follow_target()
            tau, damping = modes.drive(self.PHYSICS_DT)
            self.body.step(tau, self.PHYSICS_DT, damping)
        if stepped:
            self._publish_present()
            modes.publish_current()

    def _publish_present(self) -> None:
        q, v = self.body.q.tolist(), self.body.v.tolist()
        for i, servo in enumerate(self.joint_servos):
            servo.set_present(self.servo_angle(i, q[i]), self.mounting.direction[i] * v[i], servo.goal_current_ma())
        g = self.gripper_servo
        if g is not None:
            rest = g.goal_position_rad() if g.torque_on else self.gripper_q
            self.gripper_q = rest + self.grip_squeeze
            g.set_present(self.gripper_q, 0.0, 0.0)

    # ---------------------------------------------------------------- faults
    def inject(self, kind: str, servo_id: Optional[int] = None, count: int = 1, probability: float = 0.0,
               bits: int = 0x20) -> None:
        if kind == "drop":
            self.faults.drop_replies += count
        elif kind == "drop_probability":
            self.faults.drop_probability = probability
        elif kind == "crc":
            self.faults.crc_errors += count
        elif kind in ("overload", "hardware_error"):
            self._servo(servo_id).faults.hardware_error = bits if kind == "hardware_error" else 0x20
        elif kind == "silent":
            self._servo(servo_id).faults.silent = True
        elif kind == "no_fast_sync_read":  # the servos stop answering Fast Sync Read (the plain one still works)
            self.fast_sync_read = False
        elif kind == "clear":
            self.faults = FaultPlan()
            self.fast_sync_read = self._firmware_fast
            for servo in self.servos.values():
                servo.faults.silent = False
        else:
            raise ValueError(f"unknown fault '{kind}' (drop, drop_probability, crc, overload, hardware_error, silent, "
                             "no_fast_sync_read, clear)")

    def _servo(self, servo_id: Optional[int]) -> EmulatedServo:
        if servo_id not in self.servos:
            raise ValueError(f"no servo with id {servo_id} (ids: {sorted(self.servos)})")
        return self.servos[servo_id]

    # ---------------------------------------------------------------- protocol
    def handle(self, data: bytes, now: float) -> bytes:
        """`now`: when `data` arrived (s); a partial packet is dropped after the parser's
        inter-byte timeout."""
        out = bytearray()
        for packet in self.parser.feed(data, now):
            self.counters["packets"] += 1
            out += self._answer(packet, now)
        return bytes(out)

    def _at(self, dxl_id: int) -> list[EmulatedServo]:
        """The servos that take `dxl_id` as theirs (more than one after an ID clash)."""
        s = self.servos.get(dxl_id)
        return ([s] if s is not None else []) + self._doubles.get(dxl_id, [])

    def _every(self) -> list[EmulatedServo]:
        return list(self.servos.values()) + [s for extra in self._doubles.values() for s in extra]

    def _rekey(self) -> None:
        """After a write of ID(7) or a Factory Reset: each servo answers at the id its table holds."""
        if not self._doubles and all(k == s.id for k, s in self.servos.items()):
            return
        every, self.servos, self._doubles = self._every(), {}, {}
        for servo in every:
            if servo.id in self.servos:
                self._doubles.setdefault(servo.id, []).append(servo)
            else:
                self.servos[servo.id] = servo

    def _speaks(self, servo: EmulatedServo) -> bool:
        """Whether the servo sends a status packet for the instruction being answered: never
        when silent; else as its Status Return Level(68) says (X-series e-manual, "Status
        Return Level(68)": 0 answers PING only, 1 PING and READ, 2 every instruction; the read
        instructions are taken to be Read and its Sync, Bulk and Fast forms)."""
        if servo.faults.silent:
            return False
        level = servo.table[dxl.STATUS_RETURN_LEVEL[0]]
        return level >= 2 or self._answering == p.PING or (level == 1 and self._answering in READS)

    def _reply(self, servo: EmulatedServo, error: int, params: bytes = b"", as_id: Optional[int] = None) -> bytes:
        """The servo's status packet, from `as_id` (default: its id; a write of ID(7) is
        answered from the id it was sent to, which the e-manual leaves unsaid: a client that
        matches answers to ids, as the SDK does, then sees its write succeed)."""
        if not self._speaks(servo):
            return b""
        dxl_id = servo.id if as_id is None else as_id
        collided = dxl_id in self._doubles
        if collided and servo is not self.servos[dxl_id]:
            return b""  # the clash is answered once, below
        corrupt = self._packet_fault()
        if corrupt is None:
            return b""
        # servos sharing an id answer at once: their packets collide on the wire and what the
        # client reads fails its CRC
        return p.status_packet(dxl_id, servo.error_byte(error), params, corrupt=corrupt or collided)

    def _packet_fault(self) -> Optional[bool]:
        """The injected fault for the next status packet: None drops it, True corrupts its CRC."""
        f = self.faults
        if f.drop_replies > 0:
            f.drop_replies -= 1
            self.counters["dropped"] += 1
            return None
        if f.drop_probability > 0 and f.rng.random() < f.drop_probability:
            self.counters["dropped"] += 1
            return None
        if f.crc_errors > 0:
            f.crc_errors -= 1
            self.counters["corrupted"] += 1
            return True
        return False

    def _fast_sync_read(self, prm: bytes) -> bytes:
        """One packet for every servo named; a silent servo cuts it short there, as the servos
        after it wait for its block on the wire (the client times out on the short packet)."""
        if len(prm) < 5:
            return b""
        addr, length = prm[0] | prm[1] << 8, prm[2] | prm[3] << 8
        return self._fast_read([(dxl_id, addr, length) for dxl_id in prm[4:]], named=len(prm) - 4)

    def _fast_read(self, entries: list[tuple[int, int, int]], **packet) -> bytes:
        """The one status packet of Fast Sync Read and Fast Bulk Read: a block (ERR ID data CRC)
        per servo of `entries` (id, address, length) in order, up to the first absent or silent
        one; `packet` is fast_status_packet's LEN (named= or block_bytes=)."""
        blocks = []
        for dxl_id, addr, length in entries:
            s = self.servos.get(dxl_id)
            if s is None or not self._speaks(s) or dxl_id in self._doubles:
                break
            err, data = s.read(addr, length)
            blocks.append((s.id, s.error_byte(err), data if len(data) == length else bytes(length)))
        if not blocks:
            return b""
        corrupt = self._packet_fault()
        if corrupt is None:
            return b""
        return p.fast_status_packet(blocks, corrupt=corrupt, **packet)

    @staticmethod
    def _bulk_entries(prm: bytes) -> Optional[list[tuple[int, int, int]]]:
        """(id, address, length) of each servo a Bulk Read / Fast Bulk Read names (5 bytes
        each), None when the parameters are malformed."""
        if not prm or len(prm) % 5:
            return None
        return [(prm[k], prm[k + 1] | prm[k + 2] << 8, prm[k + 3] | prm[k + 4] << 8) for k in range(0, len(prm), 5)]

    def _bulk_read(self, prm: bytes) -> bytes:
        """Bulk Read (0x92): one status packet per servo named, in the order named (a servo
        that is absent or silent leaves a gap, as for Sync Read)."""
        entries = self._bulk_entries(prm)
        out = b""
        for dxl_id, addr, length in entries or []:
            for s in self._at(dxl_id):
                err, data = s.read(addr, length)
                out += self._reply(s, err, data)
        return out

    def _fast_bulk_read(self, prm: bytes) -> bytes:
        """Fast Bulk Read (0x9A): as Fast Sync Read, one packet from the broadcast id with a
        block (ERR ID data CRC) per servo, each its own length; LEN counts every named block,
        so a silent servo cuts the packet short there."""
        entries = self._bulk_entries(prm)
        if not entries:
            return b""
        return self._fast_read(entries, block_bytes=sum(4 + e[2] for e in entries))

    def _bulk_write(self, prm: bytes) -> bytes:
        """Bulk Write (0x93): id, address, length, data for each servo; no status packet."""
        k = 0
        while k + 5 <= len(prm):
            dxl_id, addr, length = prm[k], prm[k + 1] | prm[k + 2] << 8, prm[k + 3] | prm[k + 4] << 8
            data = prm[k + 5:k + 5 + length]
            if len(data) < length:
                break  # a truncated entry is not applied
            k += 5 + length
            for s in self._at(dxl_id):
                if not s.faults.silent and s.write(addr, data):
                    self.counters["refused_writes"] += 1
        return b""

    def _answer(self, pk: p.Instruction, now: float) -> bytes:
        targets = self._every() if pk.dxl_id == p.BROADCAST_ID else self._at(pk.dxl_id)
        self._answering = pk.instruction
        if not pk.crc_ok:
            self.counters["crc_rejected"] += 1
            # a real servo answers a bad CRC with a CRC error (unicast only)
            return b"".join(self._reply(s, p.ERR_CRC) for s in targets) if pk.dxl_id != p.BROADCAST_ID else b""
        ins = pk.instruction
        if ins == p.STATUS:
            return b""  # a status packet is no instruction: servos ignore it (another device's answer)
        for s in targets:
            if not s.faults.silent:
                s.heard(now)
        if ins in (p.SYNC_READ, p.SYNC_WRITE, p.BULK_READ, p.BULK_WRITE) or (
                ins in (p.FAST_SYNC_READ, p.FAST_BULK_READ) and self.fast_sync_read):
            for s in self._every():
                if not s.faults.silent:
                    s.heard(now)
        out = self._execute(pk, targets)
        if ins in CHANGE_IDS:
            self._rekey()
        return out

    def _execute(self, pk: p.Instruction, targets: list[EmulatedServo]) -> bytes:
        ins, prm = pk.instruction, pk.params
        if ins == p.PING:
            out = b""
            for s in targets:
                out += self._reply(s, 0, bytes(s.table[0:2]) + bytes([s.table[6]]))
            return out
        if ins == p.READ and pk.dxl_id != p.BROADCAST_ID and targets:
            if len(prm) != 4:
                return self._reply(targets[0], p.ERR_DATA_LENGTH)
            addr, length = prm[0] | prm[1] << 8, prm[2] | prm[3] << 8
            err, data = targets[0].read(addr, length)
            return self._reply(targets[0], err, data)
        if ins in (p.WRITE, p.REG_WRITE) and targets:  # Reg Write: the same, held until Action
            if len(prm) < 3:
                return b"" if pk.dxl_id == p.BROADCAST_ID else self._reply(targets[0], p.ERR_DATA_LENGTH)
            addr = prm[0] | prm[1] << 8
            out = b""
            for s in targets:
                err = (s.write if ins == p.WRITE else s.reg_write)(addr, prm[2:])
                if pk.dxl_id != p.BROADCAST_ID:
                    out += self._reply(s, err, as_id=pk.dxl_id)
            return out
        if ins == p.ACTION and targets:
            out = b""
            for s in targets:
                err = s.action()
                if pk.dxl_id != p.BROADCAST_ID:
                    out += self._reply(s, err, as_id=pk.dxl_id)
            return out
        if ins == p.BULK_READ:
            return self._bulk_read(prm)
        if ins == p.FAST_BULK_READ and self.fast_sync_read:
            return self._fast_bulk_read(prm)
        if ins == p.BULK_WRITE:
            return self._bulk_write(prm)
        if ins == p.REBOOT and targets:
            out = b""
            for s in targets:
                if pk.dxl_id != p.BROADCAST_ID:
                    out += self._reply(s, 0)
                s.reboot()
            return out
        if ins == p.SYNC_READ:
            if len(prm) < 5:
                return b""
            addr, length = prm[0] | prm[1] << 8, prm[2] | prm[3] << 8
            out = b""
            for dxl_id in prm[4:]:
                for s in self._at(dxl_id):
                    err, data = s.read(addr, length)
                    out += self._reply(s, err, data)
            return out
        if ins == p.FAST_SYNC_READ and self.fast_sync_read:
            return self._fast_sync_read(prm)
        if ins == p.SYNC_WRITE:
            if len(prm) < 4:
                return b""
            addr, length = prm[0] | prm[1] << 8, prm[2] | prm[3] << 8
            body = prm[4:]
            step = 1 + length
            for k in range(0, len(body) - step + 1, step):
                for s in self._at(body[k]):
                    if not s.faults.silent and s.write(addr, body[k + 1:k + step]):
                        self.counters["refused_writes"] += 1
            return b""
        if ins == p.FACTORY_RESET and targets:
            return self._factory_reset(pk, targets)
        if ins == p.CLEAR and targets:
            return self._clear(pk, targets)
        if targets and pk.dxl_id != p.BROADCAST_ID:
            return self._reply(targets[0], p.ERR_INSTRUCTION)
        return b""

    def _factory_reset(self, pk: p.Instruction, targets: list[EmulatedServo]) -> bytes:
        """Factory Reset (0x06), Protocol 2.0 e-manual: the control table back to the factory's
        values, all of it (P1 0xFF), all but ID (0x01), or all but ID and Baud Rate (0x02); to
        the broadcast id with 0xFF it is not carried out (X-series firmware 42 and later). The
        servo answers first (from the id it had), then resets. A parameter the e-manual does not
        list is refused with Result Fail (the e-manual names no error for it). Baud Rate(8) is
        reset in the table only: the pty carries any baud rate, so the servo still hears the
        client at its old one."""
        broadcast = pk.dxl_id == p.BROADCAST_ID
        option = pk.params[0] if len(pk.params) == 1 else None
        keep = FACTORY_RESET_KEEPS.get(option)
        out = b""
        for s in targets:
            if broadcast and option == 0xFF and s.table[dxl.FIRMWARE_VERSION[0]] >= 42:
                continue
            if not broadcast:
                out += self._reply(s, 0 if keep is not None else p.ERR_RESULT_FAIL)
            if keep is not None:
                s.factory_reset(keep)
        return out

    def _clear(self, pk: p.Instruction, targets: list[EmulatedServo]) -> bytes:
        """Clear (0x10), Protocol 2.0 e-manual (X series, firmware 42 and later): P1 0x01 with
        the fixed bytes 44 58 4C 22 brings Present Position back within one turn (0-4095), the
        multi-turn count dropped; refused with Result Fail while the servo moves (Present
        Velocity above Moving Threshold(24)). Other parameters (0x02-0xFF are reserved) get
        Result Fail too; firmware before 42 knows no Clear (Instruction Error)."""
        out = b""
        for s in targets:
            if s.table[dxl.FIRMWARE_VERSION[0]] < 42:
                err = p.ERR_INSTRUCTION
            elif pk.params != CLEAR_MULTI_TURN:
                err = p.ERR_RESULT_FAIL
            elif abs(s._get(dxl.PRESENT_VELOCITY, signed=True)) > s._get(MOVING_THRESHOLD):
                err = p.ERR_RESULT_FAIL
            else:
                err = 0
                self._clear_turns(s)
            if pk.dxl_id != p.BROADCAST_ID:
                out += self._reply(s, err)
        return out

    def _clear_turns(self, servo: EmulatedServo) -> None:
        turns = dxl.signed(servo._get(dxl.PRESENT_POSITION), 4) // PULSES_PER_TURN
        if servo in self.joint_servos:
            self.mounting.turns[self.joint_servos.index(servo)] -= turns
        elif servo is self.gripper_servo:
            self.gripper_q -= 2 * math.pi * turns
        self._publish_present()

    def state(self) -> dict:
        return {"t": self.t, "q": self.body.q.tolist(), "v": self.body.v.tolist(),
                "tau": self.motor_torques().tolist(), "counters": dict(self.counters),
                "torque_on": [s.torque_on for s in self.joint_servos],
                "torque_enables": [s.torque_enables for s in self.joint_servos],
                "current_ma": [s.goal_current_ma() for s in self.joint_servos],
                "current_limit_ma": [s.current_limit_ma() for s in self.joint_servos],
                "watchdog_tripped": [s.watchdog_tripped for s in self.joint_servos],
                "gripper_q": self.gripper_q, "dropped_time": self.dropped_time}
