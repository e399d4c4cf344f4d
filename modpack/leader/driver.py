"""The leader-arm servo bus driver: dynamixel-sdk, Protocol 2.0, one bus per arm.

Per tick: one group sync read of Present Current, Velocity and Position (addresses 126..135)
from every servo, one group sync write of Goal Current to the actuated joints. The read is a
Fast Sync Read (one status packet for the whole bus, each servo appending its block) when
`sync_read` allows it and the servos answer it at start (firmware new enough: XL330 v46 and
later); otherwise the plain Sync Read, one status packet per servo. A failed read is retried
with the plain Sync Read, whose packet per servo names the servo that does not answer.

Before the first packet it checks the USB adapter's latency timer (`usb_adapter`). At start
it checks each servo's model number against motors.yaml, turns torque off, sets
Return Delay Time to 0 (the factory's 500 us before every status packet would add up to 3.5 ms
a plain Sync Read on seven servos), sets Operating Mode (0 current for actuated joints, 5
current-based position for the gripper trigger), writes the Current Limit register from the
configured limits and arms the Bus Watchdog, so a servo stops by itself when the PC stops
talking. Every status packet's error byte is checked: a hardware alert raises `ServoAlert`
naming the servo and the reason; a failed transaction is retried `retries` times, then
`BusLost` stops the run. `close()` (also from `with`) sets goal current to zero and torque off
on every servo, on every exit path.

The SDK's receive loop polls the port without sleeping; `_WaitingPort` waits in select()
instead, so the control process does not spin on the GIL while the servos answer.
"""

from __future__ import annotations

import math
import os
import select
import time
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from dynamixel_sdk import BROADCAST_ID, COMM_RX_CORRUPT, COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PortHandler
from dynamixel_sdk.protocol2_packet_handler import Protocol2PacketHandler

from modpack.leader import dxl, usb_adapter
from modpack.leader.dxl import LeaderMotors, ServoRow
from modpack.runtime.process import FatalError


class DriverError(FatalError):
    """The leader arm's bus cannot be used (str() is one line for the operator)."""


class ServoAlert(DriverError):
    """A servo raised a hardware alert (overload, overheating, voltage): torque is off."""


class BusLost(DriverError):
    """The bus stopped answering after the bounded retries."""


def reply_allowance_ms(latency_ms: float) -> float:
    """ms a status packet may take beyond its bytes' time: the USB latency both ways, plus 2 ms."""
    return 2.0 * latency_ms + 2.0


class _WaitingPort(PortHandler):
    """PortHandler with a configurable USB latency in its packet timeout, which waits in
    select() for bytes instead of polling, and reads and writes the (non-blocking) tty file
    descriptor directly: pyserial's read and write each add a select() and an ioctl a call,
    and the SDK reads twice per status packet, 14 packets a tick with two arms."""

    def __init__(self, port_name: str, latency_ms: float):
        super().__init__(port_name)
        self.latency_ms = float(latency_ms)

    def setPacketTimeout(self, packet_length):
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = (self.tx_time_per_byte * packet_length) + reply_allowance_ms(self.latency_ms)

    def _read_now(self, length: int) -> bytes:
        try:
            return os.read(self.ser.fd, length)
        except OSError:  # nothing yet (EAGAIN), or the adapter is gone (EIO): the SDK times out, we retry, then BusLost
            return b""

    def readPort(self, length):
        data = self._read_now(length)
        if not data:
            remaining_ms = self.packet_timeout - self.getTimeSinceStart()
            if remaining_ms > 0:
                select.select([self.ser.fd], [], [], min(remaining_ms, 100.0) / 1000.0)
                data = self._read_now(length)
        return data

    def writePort(self, packet):
        data = bytes(packet)
        view, fd = memoryview(data), self.ser.fd
        while view:
            try:
                view = view[os.write(fd, view):]
            except BlockingIOError:
                select.select([], [fd], [], 0.1)  # the adapter's buffer is full: wait until it drains
            except OSError:  # the adapter is gone: the SDK reports a failed transmit
                return len(data) - len(view)
        return len(data)


class _PacketHandler(Protocol2PacketHandler):
    """The SDK's Protocol 2.0 packet handler with its per-byte Python loops done natively:
    the packet CRC (the SDK rebuilds a 256-entry table and loops per byte, every packet; the
    same CRC-16/UMTS through fastcrc), and the stuffing and unstuffing passes when a packet
    holds no FF FF FD (FD) at all (nearly always; otherwise the SDK's own pass runs)."""

    def updateCRC(self, crc_accum, data_blk_ptr, data_blk_size):
        if crc_accum:
            return super().updateCRC(crc_accum, data_blk_ptr, data_blk_size)
        return dxl.crc16(data_blk_ptr[:data_blk_size])

    def removeStuffing(self, packet):
        if dxl.STUFFED_MARK in bytes(packet[5:]):
            return super().removeStuffing(packet)
        return packet  # what the SDK's pass returns when there is nothing to remove

    def addStuffing(self, packet):
        if dxl.HEADER_MARK in bytes(packet[5:]):
            return super().addStuffing(packet)
        return packet  # unchanged, as the SDK's pass leaves it when there is nothing to stuff


@dataclass
class BusReading:
    """One sync read, in servo units: angles (rad, servo frame, multi-turn), velocities (rad/s),
    currents (mA); joints in motors.yaml order, then the gripper trigger if there is one."""

    stamp: float  # monotonic s when the read finished
    position: np.ndarray
    velocity: np.ndarray
    current: np.ndarray
    bus_time: float  # s the transaction took


@dataclass
class DriverStats:
    reads: int = 0
    writes: int = 0
    retries: int = 0
    failures: int = 0  # transactions that failed (each retried)
    read_time: float = 0.0  # s, cumulated
    write_time: float = 0.0


FAST_TRIALS = 3  # Fast Sync Reads that must all succeed at start before the loop relies on it
FAST_GIVE_UP = 3  # ticks in a row whose Fast Sync Read failed while the plain retry worked: then plain only


class LeaderDriver:
    """One leader arm on one serial port."""

    def __init__(self, arm: str, port: str, motors: LeaderMotors, baudrate: int,
                 current_limits_ma: Sequence[Optional[float]], gripper_limit_ma: Optional[float] = None,
                 watchdog_s: float = 0.1, retries: int = 3, latency_ms: float = 4.0,
                 gripper_goal: Optional[float] = None, sync_read: str = "auto", return_delay: Optional[int] = 0):
        if sync_read not in dxl.SYNC_READ_MODES:
            raise DriverError(f"{arm} leader: sync_read must be one of {', '.join(dxl.SYNC_READ_MODES)}, not {sync_read!r}")
        self.sync_read = sync_read  # auto: Fast Sync Read if the servos answer it at start; fast: required; plain: never
        # Return Delay Time(9) set at open (2 us steps); None leaves the servos' own (the bench
        # measures the factory's 250 beside the 0 the arms module uses)
        self.return_delay = return_delay
        self.fast = False  # the loop reads with Fast Sync Read (decided in open())
        self.read_note = "Sync Read"  # how the loop reads, and why, for the operator
        self.adapter_note: Optional[str] = None  # what open() changed on the USB adapter (its latency timer)
        self._fast_misses = 0  # ticks in a row whose Fast Sync Read failed while a plain retry worked
        self.arm = arm
        self.port_name = port
        self.motors = motors
        self.baudrate = int(baudrate)
        self.retries = int(retries)
        self.watchdog_s = float(watchdog_s)
        self.latency_ms = latency_ms
        self.gripper_goal = gripper_goal  # rad, servo angle the trigger springs back to (None: where it is)
        self.rows: list[ServoRow] = list(motors.servos)
        self.ids = [r.bus_id for r in self.rows]
        # the first bytes of this bus's Fast Sync Read answer, which every block's CRC covers
        self._fast_head = dxl.fast_status_head(len(self.ids) * (dxl.STATE_BLOCK[1] + 4))
        self.actuated_rows = [r for r in motors.joints if r.actuated]
        limits = list(current_limits_ma)
        if len(limits) != motors.dof:
            raise DriverError(f"{arm} leader: {len(limits)} current limits for {motors.dof} joints")
        self.limit_register: dict[int, int] = {}
        for row, limit in zip(motors.joints, limits):
            if row.actuated:
                if limit is None or not math.isfinite(limit) or limit < 0:
                    raise DriverError(f"{arm} leader: joint {row.name} is actuated but has no current limit")
                self.limit_register[row.bus_id] = min(int(limit // row.current_unit_ma), row.max_current_register)
        if motors.gripper is not None and motors.gripper.operating_mode is not None:
            g = motors.gripper
            limit = gripper_limit_ma if gripper_limit_ma is not None else g.current_limit_ma
            self.limit_register[g.bus_id] = min(int((limit or 0) // g.current_unit_ma), g.max_current_register)
        self.stats = DriverStats()
        self.port: Optional[_WaitingPort] = None
        self.ph = _PacketHandler()
        self._reader: Optional[GroupSyncRead] = None
        self._writer: Optional[GroupSyncWrite] = None
        self._torque_on = False
        self._pending: Optional[tuple[float, Optional[str]]] = None  # (sent at, send failure) of request()

    # ------------------------------------------------------------------ helpers
    def _label(self, dxl_id: int) -> str:
        # joint number, not the leader URDF's joint name: one generated leader serves both arms,
        # so its names belong to the arm it was generated from
        k = next((k for k, r in enumerate(self.rows) if r.bus_id == dxl_id), None)
        return f"servo {dxl_id} (joint {k + 1}, {self.rows[k].servo})" if k is not None else f"servo {dxl_id}"

    def _where(self) -> str:
        return f"{self.port_name} at {self.baudrate} bit/s"

    def _check(self, dxl_id: int, what: str, result: int, error: int) -> None:
        if result != COMM_SUCCESS:
            raise BusLost(f"{self.arm} leader: {self._label(dxl_id)} did not answer ({what}) on {self._where()}: "
                          f"{self.ph.getTxRxResult(result)}")
        self._check_error(dxl_id, what, error)

    def _check_error(self, dxl_id: int, what: str, error: int) -> None:
        if error & dxl.ALERT_BIT:
            self._alert(dxl_id)
        number = error & 0x7F
        if number:
            raise DriverError(f"{self.arm} leader: {self._label(dxl_id)} refused {what}: "
                              f"{dxl.STATUS_ERRORS.get(number, f'error {number}')}")

    def _alert(self, dxl_id: int) -> None:
        bits, result, _ = self.ph.read1ByteTxRx(self.port, dxl_id, dxl.HARDWARE_ERROR_STATUS[0])
        why = dxl.describe_hardware_error(bits) if result == COMM_SUCCESS else "hardware alert (status unreadable)"
        self.torque_off()
        raise ServoAlert(f"{self.arm} leader: {self._label(dxl_id)} reports {why}; torque is off, "
                         f"the episode is unusable (power-cycle or reboot the servo)")

    def _write(self, dxl_id: int, reg: tuple[int, int], value: int, what: str) -> None:
        addr, size = reg
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx, 4: self.ph.write4ByteTxRx}[size]
        for attempt in range(self.retries + 1):
            result, error = fn(self.port, dxl_id, addr, int(value) % (1 << (8 * size)))
            if result == COMM_SUCCESS or attempt == self.retries:
                break
            self.stats.retries += 1
            self._let_late_replies_pass()
        self._check(dxl_id, what, result, error)

    def _read(self, dxl_id: int, reg: tuple[int, int], what: str) -> int:
        addr, size = reg
        for attempt in range(self.retries + 1):
            data, result, error = self.ph.readTxRx(self.port, dxl_id, addr, size)
            if result == COMM_SUCCESS and len(data) != size:
                # the status packet of an earlier instruction, answered after its timeout (the
                # SDK matches replies by ID only): not this read's answer
                result = COMM_RX_CORRUPT
            if result == COMM_SUCCESS or attempt == self.retries:
                break
            self.stats.retries += 1
            self._let_late_replies_pass()
        self._check(dxl_id, what, result, error)
        return int.from_bytes(bytes(data), "little")

    def _let_late_replies_pass(self) -> None:
        """After a failed transaction (set-up and configuration only, not the control loop's
        reads): a reply that comes after its timeout would otherwise be taken for the answer to
        the next instruction (same ID). Wait one packet timeout, then drop what came."""
        time.sleep(reply_allowance_ms(self.latency_ms) / 1000.0)
        self.port.clearPort()

    # ------------------------------------------------------------------ life cycle
    def open(self) -> "LeaderDriver":
        self.port = _WaitingPort(self.port_name, self.latency_ms)
        try:
            ok = self.port.openPort()
        except Exception as err:  # pyserial raises SerialException / OSError with a long text
            self.port = None
            raise DriverError(f"{self.arm} leader: cannot open {self.port_name}: {str(err).splitlines()[0]}") from None
        if not ok or not self.port.setBaudRate(self.baudrate):
            self.port = None
            raise DriverError(f"{self.arm} leader: {self.port_name} does not take {self.baudrate} bit/s")
        try:  # before the first packet: with a 16 ms FTDI timer every servo would look dead
            self.adapter_note = usb_adapter.ensure_latency(self.port_name, self.latency_ms,
                                                           lambda: self.port.ser.set_low_latency_mode(True))
        except usb_adapter.AdapterLatencyError as err:
            self.close()  # torque off by broadcast, which needs no answer: harmless, and safe if a crashed run left it on
            raise DriverError(f"{self.arm} leader: {err}") from None
        try:
            self._configure()
        except BaseException:
            self.close()
            raise
        return self

    def _configure(self) -> None:
        for row in self.rows:
            for attempt in range(self.retries + 1):
                model, result, error = self.ph.ping(self.port, row.bus_id)
                if result == COMM_SUCCESS or attempt == self.retries:
                    break
            if result != COMM_SUCCESS:
                raise BusLost(f"{self.arm} leader: {self._label(row.bus_id)} does not answer on {self._where()} "
                              f"(check power, cabling, id and baud rate)")
            if model != row.model_number:
                raise DriverError(f"{self.arm} leader: servo {row.bus_id} is model {model}, motors.yaml expects "
                                  f"{row.servo} ({row.model_number}) for {row.name}")
            if error & dxl.ALERT_BIT:
                self._alert(row.bus_id)
        for row in self.rows:
            self._write(row.bus_id, dxl.TORQUE_ENABLE, 0, "torque off")
        for row in self.rows:  # factory default 250 (500 us): seven servos' plain Sync Read would take 3.5 ms
            if self.return_delay is None:
                break
            if self._read(row.bus_id, dxl.RETURN_DELAY, "return delay time") != self.return_delay:
                # EEPROM: written only when it differs
                self._write(row.bus_id, dxl.RETURN_DELAY, self.return_delay, "return delay time")
        for row in self.rows:
            if row.operating_mode is None:
                continue  # passive: position sensing only, torque stays off
            self._write(row.bus_id, dxl.OPERATING_MODE, row.operating_mode, "operating mode")
            self._write(row.bus_id, dxl.CURRENT_LIMIT, self.limit_register[row.bus_id], "current limit")
            self._write(row.bus_id, dxl.BUS_WATCHDOG, 0, "bus watchdog reset")
        g = self.motors.gripper
        if g is not None and g.operating_mode is not None:
            raw = self._read(g.bus_id, dxl.PRESENT_POSITION, "gripper position")
            here = dxl.signed(raw, 4)
            goal = here if self.gripper_goal is None else int(round(self.gripper_goal / dxl.POSITION_UNIT))
            self._write(g.bus_id, dxl.GOAL_POSITION, goal, "gripper goal position")
        self._reader = GroupSyncRead(self.port, self.ph, dxl.STATE_BLOCK[0], dxl.STATE_BLOCK[1])
        for dxl_id in self.ids:
            self._reader.addParam(dxl_id)
        self.fast = self._choose_read()
        self._writer = GroupSyncWrite(self.port, self.ph, dxl.GOAL_CURRENT[0], dxl.GOAL_CURRENT[1])
        for row in self.actuated_rows:
            self._writer.addParam(row.bus_id, [0, 0])
        self._send_currents(np.zeros(len(self.actuated_rows)))
        steps = max(1, min(127, int(round(self.watchdog_s / dxl.WATCHDOG_UNIT)))) if self.watchdog_s > 0 else 0
        for row in self.rows:
            if row.operating_mode is None:
                continue
            self._write(row.bus_id, dxl.TORQUE_ENABLE, 1, "torque on")
            if steps:
                self._write(row.bus_id, dxl.BUS_WATCHDOG, steps, "bus watchdog")
        self._torque_on = True

    def close(self) -> None:
        """Goal current zero and torque off on every servo (broadcast, no reply needed), then
        release the port. Safe to call twice, and after any failure."""
        if self.port is None:
            return
        try:
            self.torque_off()
        finally:
            try:
                self.port.closePort()
            except Exception:
                pass
            self.port = None

    def _choose_read(self) -> bool:
        """Fast Sync Read when `sync_read` allows it and FAST_TRIALS of them in a row come back
        whole; a servo whose firmware predates it stays silent, and the plain Sync Read is used
        (or, with sync_read=fast, open() fails saying so)."""
        if self.sync_read == "plain":
            self.read_note = "Sync Read (sync_read=plain)"
            return False
        failure = ""
        for _ in range(FAST_TRIALS):
            out = self._send_read(fast=True) or self._collect_fast()
            if not isinstance(out, BusReading):
                failure = out
                break
        else:
            self.read_note = "Fast Sync Read"
            return True
        if self.sync_read == "fast":
            raise DriverError(f"{self.arm} leader: {failure} on {self._where()}: the servos' firmware may predate "
                              f"Fast Sync Read (XL330 needs v46 or later; update it with DYNAMIXEL Wizard), or set "
                              f"modules.arms.sync_read=plain")
        self.read_note = f"Sync Read (Fast Sync Read not answered: {failure})"
        return False

    def torque_off(self) -> None:
        if self.port is None:
            return
        self.port.is_using = False  # a transaction cut short by an exception leaves it set
        self._pending = None
        try:
            if self._writer is not None:
                self._send_currents(np.zeros(len(self.actuated_rows)))
        except Exception:
            pass
        for _ in range(2):  # broadcast twice: no status packet comes back to confirm it
            self.port.is_using = False
            self.ph.write1ByteTxOnly(self.port, 0xFE, dxl.TORQUE_ENABLE[0], 0)
        self._torque_on = False

    def __enter__(self) -> "LeaderDriver":
        return self.open() if self.port is None else self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ per tick
    def request(self) -> None:
        """Send this tick's sync read now; `read()` collects the replies. With both arms, each
        on its own adapter, the second request goes out before the first reply is read, so
        the two arms' round trips (USB latency included) overlap instead of adding up."""
        self._pending = (time.perf_counter(), self._send_read(self.fast))

    def read(self) -> BusReading:
        """One sync read of every servo (the one `request()` sent, if any); retried up to
        `retries` times with the plain Sync Read (its failure names the servo), then BusLost."""
        pending, self._pending = self._pending, None
        started = pending[0] if pending is not None else time.perf_counter()
        failure = ""
        for attempt in range(self.retries + 1):
            fast = self.fast and attempt == 0
            if attempt:
                self.stats.retries += 1  # the SDK clears what the adapter holds before it sends again
            sent = pending[1] if attempt == 0 and pending is not None else self._send_read(fast)
            out = sent if sent is not None else (self._collect_fast() if fast else self._collect())
            if isinstance(out, BusReading):
                if self.fast:
                    self._count_fast(attempt, failure)
                self.stats.reads += 1
                elapsed = time.perf_counter() - started
                self.stats.read_time += elapsed
                out.bus_time = elapsed
                return out
            failure = out
            self.stats.failures += 1
        raise BusLost(f"{self.arm} leader: {failure} on {self._where()}, {self.retries + 1} tries in "
                      f"{(time.perf_counter() - started) * 1e3:.0f} ms; stopping so the follower holds "
                      f"instead of following a frozen pose")

    def _count_fast(self, attempt: int, failure: str) -> None:
        """Servos that stop answering Fast Sync Read (and answer the plain one) would cost every
        tick a packet timeout: after FAST_GIVE_UP such ticks in a row, read plain from then on."""
        self._fast_misses = self._fast_misses + 1 if attempt else 0
        if self._fast_misses >= FAST_GIVE_UP:
            self.fast = False
            self.read_note = f"Sync Read (Fast Sync Read failed {FAST_GIVE_UP} ticks in a row: {failure})"

    def _send_read(self, fast: bool) -> Optional[str]:
        """Send the (fast) sync read instruction; None, or a string saying what failed."""
        result = self._reader.fastSyncReadTxPacket() if fast else self._reader.txPacket()
        if result != COMM_SUCCESS:
            self.port.is_using = False
            return f"sync read not sent ({self.ph.getTxRxResult(result)})"
        return None

    def _collect(self):
        """The replies to the sync read just sent: a BusReading, or a string saying what failed."""
        port, ph = self.port, self.ph
        length = dxl.STATE_BLOCK[1]
        blocks = []
        for dxl_id in self.ids:
            data, result, error = ph.readRx(port, dxl_id, length)
            if result != COMM_SUCCESS or len(data) != length:
                port.is_using = False
                return f"no valid reply from {self._label(dxl_id)} ({ph.getTxRxResult(result)})"
            blocks.append((dxl_id, error, bytes(data)))
        return self._reading(blocks)

    def _collect_fast(self):
        """The one packet answering the Fast Sync Read just sent: every block's id and CRC
        checked against the header this read expects (the SDK checks only the packet's CRC, over
        whatever LEN it was sent), then the same BusReading as `_collect`; or a string saying
        what failed."""
        port, ph = self.port, self.ph
        n, length = len(self.ids), dxl.STATE_BLOCK[1]
        size = length + 4  # ERR, ID, data, CRC
        data, result, _ = ph.fastSyncReadRx(port, BROADCAST_ID, n * size)
        port.is_using = False
        if result != COMM_SUCCESS:
            return f"no valid Fast Sync Read reply ({ph.getTxRxResult(result)})"
        if len(data) != n * size:
            return f"a Fast Sync Read reply of {len(data)} bytes, not {n * size} from the broadcast id"
        raw = bytes(data)
        blocks = []
        for k, dxl_id in enumerate(self.ids):
            at = k * size
            if raw[at + 1] != dxl_id:
                return f"Fast Sync Read block {k + 1} is from servo {raw[at + 1]}, expected {self._label(dxl_id)}"
            end = at + 2 + length
            if dxl.crc16(self._fast_head + raw[:end]) != int.from_bytes(raw[end:end + 2], "little"):  # LEN included
                return f"bad CRC in the Fast Sync Read block of {self._label(dxl_id)}"
            blocks.append((dxl_id, raw[at], raw[at + 2:end]))
        return self._reading(blocks)

    def _reading(self, blocks: list[tuple[int, int, bytes]]):
        """Every servo's (id, status error byte, STATE_BLOCK bytes), in `ids` order, as one
        BusReading in servo units; an error number fails the read (a string saying so), a
        hardware alert raises ServoAlert once every servo has been seen."""
        n = len(blocks)
        position, velocity, current = np.empty(n), np.empty(n), np.empty(n)
        alerts = []
        for k, (dxl_id, error, raw) in enumerate(blocks):
            if error & dxl.ALERT_BIT:
                alerts.append(dxl_id)
            elif error & 0x7F:
                return f"{self._label(dxl_id)} answered with {dxl.STATUS_ERRORS.get(error & 0x7F, 'an error')}"
            current[k] = dxl.signed(int.from_bytes(raw[0:2], "little"), 2) * self.rows[k].current_unit_ma
            velocity[k] = dxl.signed(int.from_bytes(raw[2:6], "little"), 4) * dxl.VELOCITY_UNIT
            position[k] = dxl.signed(int.from_bytes(raw[6:10], "little"), 4) * dxl.POSITION_UNIT
        if alerts:
            self._alert(alerts[0])
        return BusReading(stamp=time.monotonic(), position=position, velocity=velocity, current=current, bus_time=0.0)

    def write_currents(self, current_ma: np.ndarray) -> None:
        """Goal Current for the actuated joints (mA, servo frame, motors.yaml order of the
        actuated joints). Non-finite values are refused; each is clipped to its register."""
        current_ma = np.asarray(current_ma, float)
        if current_ma.shape != (len(self.actuated_rows),) or not np.all(np.isfinite(current_ma)):
            raise DriverError(f"{self.arm} leader: refusing a goal current that is not {len(self.actuated_rows)} "
                              f"finite values: {current_ma}")
        started = time.perf_counter()
        self._send_currents(current_ma)
        self.stats.writes += 1
        self.stats.write_time += time.perf_counter() - started

    def _send_currents(self, current_ma: np.ndarray) -> None:
        for row, ma in zip(self.actuated_rows, current_ma):
            limit = self.limit_register[row.bus_id]
            reg = int(max(-limit, min(limit, round(ma / row.current_unit_ma))))
            value = reg & 0xFFFF
            self._writer.changeParam(row.bus_id, [value & 0xFF, value >> 8])
        result = self._writer.txPacket()
        self.port.is_using = False
        if result != COMM_SUCCESS:
            raise BusLost(f"{self.arm} leader: goal current not sent on {self._where()} ({self.ph.getTxRxResult(result)})")

    def register_limits_ma(self) -> dict[int, float]:
        """The Current Limit written to each servo, in mA (register x unit)."""
        units = {r.bus_id: r.current_unit_ma for r in self.rows}
        return {i: reg * units[i] for i, reg in self.limit_register.items()}
