"""One emulated X-series servo: its control table, the rules a real one applies to reads and
writes, its hardware alerts and bus watchdog.

The table is a bytearray addressed as on the real servo, holding the model's factory values
from power-up (FACTORY_COMMON, FACTORY_BY_MODEL); `read`/`write` return a Protocol 2.0
error number (0 when fine). EEPROM (addresses < 64) is writable only with torque off;
read-only registers and addresses of no register refuse writes with an access error, a write
of part of a register with a data length error; Goal Current beyond Current Limit is refused
with a data limit error; an address the model lacks (Current Limit and Goal Current on a
servo without current control) refuses reads and writes alike. A Reg Write waits in
`registered` for an Action.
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

# The X-series control table up to Present Temperature (XM430-W210/W350, XC330 e-manual
# pages, "Control Table of EEPROM Area" / "of RAM Area"): address -> (size, writable). A
# write must cover whole registers: part of one (2 of Goal Position's 4 bytes) is a Data
# Length Error; a byte of no register (a gap, or past the table) an Access Error, as is a
# read-only one (Protocol 2.0 e-manual, "Error": 0x05 "Attempt to write Data that is shorter
# than the data length of the corresponding Address", 0x07 "Attempt to write a value in an
# Address that is Read Only or has not been defined").
REGISTERS = {
    0: (2, False), 2: (4, False), 6: (1, False),  # Model Number, Model Information, Firmware Version
    7: (1, True), 8: (1, True), 9: (1, True), 10: (1, True), 11: (1, True),  # ID .. Operating Mode
    12: (1, True), 13: (1, True), 20: (4, True), 24: (4, True),  # Secondary ID, Protocol Type, Homing Offset, Moving Threshold
    31: (1, True), 32: (2, True), 34: (2, True), 36: (2, True), 38: (2, True),  # Temperature .. Current Limit
    40: (4, True), 44: (4, True), 48: (4, True), 52: (4, True), 60: (1, True), 63: (1, True),  # Accel .. Shutdown
    64: (1, True), 65: (1, True), 68: (1, True), 69: (1, False), 70: (1, False),  # Torque Enable .. Hardware Error Status
    76: (2, True), 78: (2, True), 80: (2, True), 82: (2, True), 84: (2, True), 88: (2, True), 90: (2, True),  # gains
    98: (1, True), 100: (2, True), 102: (2, True), 104: (4, True), 108: (4, True), 112: (4, True), 116: (4, True),
    120: (2, False), 122: (1, False), 123: (1, False), 124: (2, False), 126: (2, False), 128: (4, False),
    132: (4, False), 136: (4, False), 140: (4, False), 144: (2, False), 146: (1, False),
}
REGISTERED_INSTRUCTION = (69, 1)
# Registers of the X series that dxl does not name (the driver never touches them)
SECONDARY_ID, PROTOCOL_TYPE, MOVING_THRESHOLD = (12, 1), (13, 1), (24, 4)
TEMPERATURE_LIMIT, MAX_VOLTAGE_LIMIT, MIN_VOLTAGE_LIMIT, PWM_LIMIT = (31, 1), (32, 2), (34, 2), (36, 2)
VELOCITY_LIMIT, MAX_POSITION_LIMIT, MIN_POSITION_LIMIT, SHUTDOWN = (44, 4), (48, 4), (52, 4), (63, 1)
VELOCITY_I_GAIN, VELOCITY_P_GAIN = (76, 2), (78, 2)
POSITION_D_GAIN, POSITION_I_GAIN, POSITION_P_GAIN = (80, 2), (82, 2), (84, 2)
GOAL_PWM = (100, 2)

# What a servo holds when it leaves the factory (and after a Factory Reset): the "Default" /
# "Initial Value" column of each model's control table in the X-series e-manual (XL330-M288,
# XC330-T288, XL430-W250, XM430-W210, XM430-W350, XM540-W270 pages). Registers the table leaves
# at 0 (Drive Mode, Homing Offset, Torque Enable, LED, Feedforward Gains, Bus Watchdog, Profile,
# the goals) are not listed. Current Limit(38) is the catalog's max_current_register.
FACTORY_COMMON = {
    dxl.ID: 1, dxl.BAUD_RATE: 1, dxl.RETURN_DELAY: 250, dxl.OPERATING_MODE: 3, SECONDARY_ID: 255,
    PROTOCOL_TYPE: 2, MOVING_THRESHOLD: 10, PWM_LIMIT: 885, MAX_POSITION_LIMIT: 4095, dxl.STATUS_RETURN_LEVEL: 2,
}
_BY_MODEL = (TEMPERATURE_LIMIT, MAX_VOLTAGE_LIMIT, MIN_VOLTAGE_LIMIT, VELOCITY_LIMIT, SHUTDOWN,
             VELOCITY_I_GAIN, VELOCITY_P_GAIN, POSITION_D_GAIN, POSITION_I_GAIN, POSITION_P_GAIN)
FACTORY_BY_MODEL = {name: dict(zip(_BY_MODEL, values)) for name, values in {
    "XL330-M288-T": (70, 70, 35, 445, 53, 1600, 180, 0, 0, 400),
    "XC330-T288-T": (70, 140, 55, 320, 52, 1200, 40, 0, 0, 900),
    "XL430-W250-T": (72, 140, 60, 415, 52, 1000, 100, 4000, 0, 640),
    "XM430-W210-T": (80, 160, 95, 330, 52, 1920, 100, 0, 0, 800),
    "XM430-W350-T": (80, 160, 95, 200, 52, 1920, 100, 0, 0, 800),
    "XM540-W270-T": (80, 160, 95, 128, 52, 1920, 100, 0, 0, 800),
}.items()}
# Goal PWM, Current, Velocity, Position: read-only while the bus watchdog is tripped, a write
# answered with a range error (X-series e-manual, Bus Watchdog(98))
_GOALS = (100, 102, 104, 116)
_CURRENT_ONLY = {dxl.CURRENT_LIMIT[0], dxl.CURRENT_LIMIT[0] + 1, dxl.GOAL_CURRENT[0], dxl.GOAL_CURRENT[0] + 1}
_OWNER = {}  # byte address -> start of the register it belongs to
for _addr, (_size, _) in REGISTERS.items():
    for _b in range(_addr, _addr + _size):
        _OWNER[_b] = _addr
assert all(REGISTERS[r[0]] == (r[1], True) for r in (dxl.ID, dxl.BAUD_RATE, dxl.RETURN_DELAY, dxl.DRIVE_MODE,
           dxl.OPERATING_MODE, dxl.HOMING_OFFSET, dxl.CURRENT_LIMIT, dxl.TORQUE_ENABLE, dxl.LED,
           dxl.STATUS_RETURN_LEVEL, dxl.BUS_WATCHDOG, dxl.GOAL_CURRENT, dxl.GOAL_POSITION))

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
        self.servo = servo
        self.table = bytearray(TABLE_SIZE)
        self.faults = Faults()
        self.torque_enables = 0  # writes of Torque Enable = 1 since power-up (tests: was torque ever on?)
        self.has_current = bool(servo.current_control)
        self._set(dxl.MODEL_NUMBER, servo.model_number)
        self._set(dxl.FIRMWARE_VERSION, firmware)
        self.factory_defaults()
        self._set(dxl.ID, dxl_id)  # as the arm was assembled (the factory ships id 1)
        self._set(dxl.PRESENT_INPUT_VOLTAGE, int(round(servo.rated_voltage * 10)))
        self._set(dxl.PRESENT_TEMPERATURE, 30)
        self.watchdog_last = None  # monotonic time of the last instruction addressed to us
        self.watchdog_tripped = False
        self.registered = None  # (addr, data) a Reg Write left for the next Action

    def factory_defaults(self, keep=()) -> None:
        """Every register the control table stores (EEPROM and RAM, not the read-only ones) as
        the factory sets it, but those in `keep` ((address, size) registers)."""
        kept = {reg: self._get(reg) for reg in keep}
        for addr, (size, writable) in REGISTERS.items():
            if writable:
                self.table[addr:addr + size] = bytes(size)
        for reg, value in {**FACTORY_COMMON, **FACTORY_BY_MODEL.get(self.servo.name, {})}.items():
            self._set(reg, value)
        if self.has_current:
            self._set(dxl.CURRENT_LIMIT, self.servo.max_current_register)
        for reg, value in kept.items():
            self._set(reg, value)

    @property
    def id(self) -> int:
        """The id the servo answers to: its ID(7) register."""
        return self.table[dxl.ID[0]]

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

    def check_write(self, addr: int, data: bytes) -> int:
        """The error number a write of `data` at `addr` gets (0: it would be applied), in the
        order the e-manual's errors are tried here: undefined or read-only -> Access (0x07),
        part of a register -> Data Length (0x05), EEPROM under torque -> Access, a value out
        of range / beyond its limit -> Data Range (0x04) / Data Limit (0x06)."""
        data = bytes(data)
        span = range(addr, addr + len(data))
        if not data:
            return p.ERR_DATA_LENGTH
        if any(b not in _OWNER for b in span):
            return p.ERR_ACCESS  # no such address (a gap, or past the table)
        if not self.has_current and _CURRENT_ONLY & set(span):
            return p.ERR_ACCESS  # the model lacks current control: no Current Limit / Goal Current
        if _OWNER[addr] != addr or _OWNER[span[-1]] + REGISTERS[_OWNER[span[-1]]][0] != span[-1] + 1:
            return p.ERR_DATA_LENGTH  # a register written only in part
        if any(not REGISTERS[_OWNER[b]][1] for b in span):
            return p.ERR_ACCESS  # read-only
        if addr < EEPROM_END and self.torque_on:
            return p.ERR_ACCESS  # EEPROM is locked while torque is on
        regs = {a: data[a - addr:a - addr + REGISTERS[a][0]] for a in sorted({_OWNER[b] for b in span})}
        if dxl.TORQUE_ENABLE[0] in regs and self.alert and regs[dxl.TORQUE_ENABLE[0]][0] == 1:
            return p.ERR_RESULT_FAIL  # only a reboot clears an alert
        if dxl.CURRENT_LIMIT[0] in regs:
            limit = int.from_bytes(regs[dxl.CURRENT_LIMIT[0]], "little")
            if limit > self.servo.max_current_register:
                return p.ERR_DATA_RANGE
        else:
            limit = self._get(dxl.CURRENT_LIMIT)
        if dxl.GOAL_CURRENT[0] in regs:
            # X-series e-manual, Current Limit(38): "Goal Current(102) can't be configured with
            # any values exceeding Current Limit(38)" (XM430-W210 page, 2.4.15); the PRO/P pages
            # say what the attempt returns: "will fail and set the Limit Error Bit" -- the
            # Protocol 2.0 Data Limit Error 0x06, "outside of the Limit value". So the write is
            # refused and Goal Current keeps its old value (clipped by nobody).
            goal = dxl.signed(int.from_bytes(regs[dxl.GOAL_CURRENT[0]], "little"), 2)
            if abs(goal) > limit:
                return p.ERR_DATA_LIMIT
        if self.watchdog_tripped and any(a in regs for a in _GOALS):
            return p.ERR_DATA_RANGE  # goals are refused until the watchdog is cleared
        return 0

    def write(self, addr: int, data: bytes) -> int:
        err = self.check_write(addr, data)
        if err:
            return err
        self.table[addr:addr + len(data)] = data
        span = range(addr, addr + len(data))
        if dxl.TORQUE_ENABLE[0] in span and self.table[dxl.TORQUE_ENABLE[0]] == 1:
            self.torque_enables += 1
        if dxl.BUS_WATCHDOG[0] in span and self.table[dxl.BUS_WATCHDOG[0]] == 0:
            self.watchdog_tripped = False
        return 0

    # -- Reg Write / Action (Protocol 2.0 e-manual, "Reg Write": the packet waits, Registered
    #    Instruction(69) = 1, until an Action executes it and sets it back to 0)
    def reg_write(self, addr: int, data: bytes) -> int:
        err = self.check_write(addr, data)
        if err:
            return err
        self.registered = (addr, bytes(data))
        self._set(REGISTERED_INSTRUCTION, 1)
        return 0

    def action(self) -> int:
        if self.registered is None:
            return p.ERR_INSTRUCTION  # "Action has been used without Reg Write"
        addr, data = self.registered
        self.registered = None
        self._set(REGISTERED_INSTRUCTION, 0)
        return self.write(addr, data)

    def factory_reset(self, keep=()) -> None:
        """Factory Reset: the table as shipped but `keep`; torque off, nothing registered, the
        watchdog cleared (an alert stays: only a reboot clears Hardware Error Status)."""
        alert = self.table[dxl.HARDWARE_ERROR_STATUS[0]]
        self.factory_defaults(keep)
        self.table[dxl.HARDWARE_ERROR_STATUS[0]] = alert
        self.watchdog_tripped = False
        self.registered = None

    def reboot(self) -> None:
        self._set(dxl.HARDWARE_ERROR_STATUS, 0)
        self.faults.hardware_error = 0
        self._set(dxl.TORQUE_ENABLE, 0)
        self._set(dxl.BUS_WATCHDOG, 0)
        self.watchdog_tripped = False
        self.registered = None
        self._set(REGISTERED_INSTRUCTION, 0)


def _wrap32(value: int) -> int:
    """A register value as the signed 32-bit integer the servo stores (wraps like the firmware)."""
    return (value + (1 << 31)) % (1 << 32) - (1 << 31)


def current_to_torque(servo: Servo, current_ma: float) -> float:
    """N m from mA with the catalog's torque-per-current (linear, as the generator assumes)."""
    return servo.torque_per_current * current_ma / 1000.0


def wrap_turns(angle: float, turns: int) -> float:
    return angle + 2 * math.pi * turns
