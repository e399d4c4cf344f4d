"""One emulated X-series servo: its control table, the rules a real one applies to reads and
writes, its hardware alerts and bus watchdog.

The table is a bytearray addressed as on the real servo; `read`/`write` return a Protocol 2.0
error number (0 when fine). EEPROM (addresses < 64) is writable only with torque off;
read-only registers refuse writes with an access error; an address the model lacks (Current
Limit and Goal Current on a servo without current control) refuses reads and writes alike.
Physics reads `goal_current_ma()` and writes present position/velocity/current back.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from modpack.leader import dxl
from modpack.leader.catalog import Servo
from modpack.leader.emulator import protocol as p

TABLE_SIZE = 147
EEPROM_END = 64

# register (address, size) -> writable?
_WRITABLE = {
    dxl.ID, dxl.BAUD_RATE, dxl.RETURN_DELAY, dxl.DRIVE_MODE, dxl.OPERATING_MODE, dxl.HOMING_OFFSET,
    dxl.CURRENT_LIMIT, dxl.TORQUE_ENABLE, dxl.LED, dxl.STATUS_RETURN_LEVEL, dxl.BUS_WATCHDOG,
    dxl.GOAL_CURRENT, dxl.GOAL_POSITION,
}
_CURRENT_ONLY = {dxl.CURRENT_LIMIT[0], dxl.CURRENT_LIMIT[0] + 1, dxl.GOAL_CURRENT[0], dxl.GOAL_CURRENT[0] + 1}


def _writable_bytes() -> set[int]:
    out = set()
    for addr, size in _WRITABLE:
        out.update(range(addr, addr + size))
    return out


_WRITABLE_BYTES = _writable_bytes()

# Present Current (126, 2 bytes), Present Velocity (128, 4) and Present Position (132, 4) sit
# back to back, so one pack writes all three each physics step.
assert dxl.PRESENT_CURRENT[0] + 2 == dxl.PRESENT_VELOCITY[0] and dxl.PRESENT_VELOCITY[0] + 4 == dxl.PRESENT_POSITION[0]
_PRESENT = struct.Struct("<hii")
_MOTION = struct.Struct("<ii")
_I16 = struct.Struct("<h")
_U16 = struct.Struct("<H")


@dataclass
class Faults:
    """What an injected fault does to this servo."""

    silent: bool = False  # answers nothing at all
    hardware_error: int = 0  # bits of Hardware Error Status to raise at the next chance


class EmulatedServo:
    def __init__(self, dxl_id: int, servo: Servo, firmware: int = 52):
        self.id = dxl_id
        self.servo = servo
        self.table = bytearray(TABLE_SIZE)
        self.faults = Faults()
        self.torque_enables = 0  # writes of Torque Enable = 1 since power-up (tests: was torque ever on?)
        self.has_current = bool(servo.current_control)
        self._set(dxl.MODEL_NUMBER, servo.model_number)
        self._set(dxl.FIRMWARE_VERSION, firmware)
        self._set(dxl.ID, dxl_id)
        self._set(dxl.BAUD_RATE, 1)
        self._set(dxl.RETURN_DELAY, 250)  # factory default: 2 us steps, 500 us before each status packet (not timed here)
        self._set(dxl.OPERATING_MODE, 3)  # factory default: position control
        self._set(dxl.STATUS_RETURN_LEVEL, 2)
        if self.has_current:
            self._set(dxl.CURRENT_LIMIT, servo.max_current_register)
        self._set(dxl.PRESENT_INPUT_VOLTAGE, int(round(servo.rated_voltage * 10)))
        self._set(dxl.PRESENT_TEMPERATURE, 30)
        self.watchdog_last = None  # monotonic time of the last instruction addressed to us
        self.watchdog_tripped = False

    # -- raw access
    def _get(self, reg: tuple[int, int], signed: bool = False) -> int:
        addr, size = reg
        value = int.from_bytes(self.table[addr:addr + size], "little")
        return dxl.signed(value, size) if signed else value

    def _set(self, reg: tuple[int, int], value: int) -> None:
        addr, size = reg
        self.table[addr:addr + size] = (int(value) % (1 << (8 * size))).to_bytes(size, "little")

    # -- what the physics needs
    @property
    def torque_on(self) -> bool:
        return self._get(dxl.TORQUE_ENABLE) == 1

    @property
    def operating_mode(self) -> int:
        return self._get(dxl.OPERATING_MODE)

    def goal_current_ma(self) -> float:
        """The current the servo drives (mA): zero with torque off, clipped to Current Limit."""
        table = self.table
        if table[dxl.TORQUE_ENABLE[0]] != 1 or not self.has_current or self.watchdog_tripped:
            return 0.0
        goal = _I16.unpack_from(table, dxl.GOAL_CURRENT[0])[0]
        limit = _U16.unpack_from(table, dxl.CURRENT_LIMIT[0])[0]
        return max(-limit, min(limit, goal)) * self.servo.current_unit_ma

    def current_limit_ma(self) -> float:
        return self._get(dxl.CURRENT_LIMIT) * self.servo.current_unit_ma if self.has_current else 0.0

    def goal_position_rad(self) -> float:
        return self._get(dxl.GOAL_POSITION, signed=True) * dxl.POSITION_UNIT

    def set_present(self, position_rad: float, velocity_rad_s: float, current_ma: float) -> None:
        position = _wrap32(round(position_rad / dxl.POSITION_UNIT))
        velocity = _wrap32(round(velocity_rad_s / dxl.VELOCITY_UNIT))
        if self.has_current:
            current = max(-32768, min(32767, round(current_ma / self.servo.current_unit_ma)))
            _PRESENT.pack_into(self.table, dxl.PRESENT_CURRENT[0], current, velocity, position)
        else:
            _MOTION.pack_into(self.table, dxl.PRESENT_VELOCITY[0], velocity, position)

    def tick(self, now: float) -> None:
        """Time-driven behaviour: the bus watchdog, and a pending hardware alert."""
        table = self.table
        bits = self.faults.hardware_error
        if bits and not table[dxl.HARDWARE_ERROR_STATUS[0]]:
            table[dxl.HARDWARE_ERROR_STATUS[0]] = bits
            table[dxl.TORQUE_ENABLE[0]] = 0  # a real servo's shutdown drops torque on an alert
        wd = dxl.signed(table[dxl.BUS_WATCHDOG[0]], 1)
        if wd > 0 and table[dxl.TORQUE_ENABLE[0]] == 1 and self.watchdog_last is not None and not self.watchdog_tripped:
            if now - self.watchdog_last > wd * dxl.WATCHDOG_UNIT:
                self.watchdog_tripped = True
                self._set(dxl.BUS_WATCHDOG, -1)  # the servo says it stopped itself

    @property
    def alert(self) -> bool:
        return self._get(dxl.HARDWARE_ERROR_STATUS) != 0

    def error_byte(self, number: int = 0) -> int:
        return number | (dxl.ALERT_BIT if self.alert else 0)

    def heard(self, now: float) -> None:
        self.watchdog_last = now

    # -- instructions
    def read(self, addr: int, length: int) -> tuple[int, bytes]:
        if length <= 0 or addr + length > TABLE_SIZE:
            return p.ERR_ACCESS, b""
        if not self.has_current and _CURRENT_ONLY & set(range(addr, addr + length)) - {dxl.PRESENT_CURRENT[0]}:
            return p.ERR_ACCESS, b""
        return 0, bytes(self.table[addr:addr + length])

    def write(self, addr: int, data: bytes) -> int:
        span = range(addr, addr + len(data))
        if not data or addr + len(data) > TABLE_SIZE:
            return p.ERR_DATA_LENGTH
        if any(b not in _WRITABLE_BYTES for b in span):
            return p.ERR_ACCESS
        if not self.has_current and _CURRENT_ONLY & set(span):
            return p.ERR_ACCESS
        if addr < EEPROM_END and self.torque_on:
            return p.ERR_ACCESS  # EEPROM is locked while torque is on
        if self.alert and addr == dxl.TORQUE_ENABLE[0] and data[0] == 1:
            return p.ERR_RESULT_FAIL  # only a reboot clears an alert
        if addr == dxl.GOAL_CURRENT[0] and len(data) >= 2:
            goal = dxl.signed(int.from_bytes(data[:2], "little"), 2)
            if abs(goal) > self._get(dxl.CURRENT_LIMIT):
                return p.ERR_DATA_LIMIT
            if self.watchdog_tripped:
                return p.ERR_DATA_RANGE  # goals are refused until the watchdog is cleared
        if addr == dxl.CURRENT_LIMIT[0] and len(data) >= 2:
            if int.from_bytes(data[:2], "little") > self.servo.max_current_register:
                return p.ERR_DATA_RANGE
        self.table[addr:addr + len(data)] = data
        if addr == dxl.TORQUE_ENABLE[0] and data[0] == 1:
            self.torque_enables += 1
        if addr == dxl.BUS_WATCHDOG[0] and data[0] == 0:
            self.watchdog_tripped = False
        return 0

    def reboot(self) -> None:
        self._set(dxl.HARDWARE_ERROR_STATUS, 0)
        self.faults.hardware_error = 0
        self._set(dxl.TORQUE_ENABLE, 0)
        self._set(dxl.BUS_WATCHDOG, 0)
        self.watchdog_tripped = False


def _wrap32(value: int) -> int:
    """A register value as the signed 32-bit integer the servo stores (wraps like the firmware)."""
    return (value + (1 << 31)) % (1 << 32) - (1 << 31)


def current_to_torque(servo: Servo, current_ma: float) -> float:
    """N m from mA with the catalog's torque-per-current (linear, as the generator assumes)."""
    return servo.torque_per_current * current_ma / 1000.0


def wrap_turns(angle: float, turns: int) -> float:
    return angle + 2 * math.pi * turns
