"""Issue 17: what a third-party client (dynamixel-sdk) found wrong with `modpack leader emulate`.

- framing: a truncated packet poisoned the next one, a header claiming 1000 bytes swallowed the
  PINGs after it (the parser now drops a partial packet after an inter-byte timeout, and at a
  header that cannot be inside it);
- Bulk Read (0x92), Fast Bulk Read (0x9A), Bulk Write (0x93), Reg Write (0x04) and Action
  (0x05) were not answered;
- writes of part of a register were taken, an undefined address got Data Length Error instead
  of Access Error, a status packet (0x55) from the client got an Instruction Error;
- Goal Current beyond Current Limit;
- the control table started with zeros where a servo holds its factory values (Position P
  Gain, Velocity PI Gains, PWM Limit, the voltage and temperature limits, ...);
- Status Return Level(68) was stored but not obeyed; Factory Reset (0x06) and Clear (0x10)
  were answered with an Instruction Error.

The instruction and status packets are the byte-exact examples of the DYNAMIXEL Protocol 2.0
page of the ROBOTIS e-manual, https://emanual.robotis.com/docs/en/dxl/protocol2/ (page source:
docs/en/dxl/protocol2.md of ROBOTIS-GIT/emanual; the Fast Bulk Read section is in its fork
Jonathon-RINC/RINC-eManual at 40a1ffe5503f24766caadf08968cea4f90c6a120, as cited by
tests/test_dxl_emanual_packets.py): "Reg Write", "Action", "Factory Reset", "Clear", "Bulk
Read", "Bulk Write" and "Fast Bulk Read (0x9A)", each with the servos set up as its conditions
say. The factory values are the "Default Value" columns of the models' control tables
(docs/en/dxl/x/<model>.md of the same repository). The error numbers
are that page's "Error" table: Result Fail 0x01, Instruction Error 0x02, CRC Error 0x03, Data
Range Error 0x04, Data Length Error 0x05, Data Limit Error 0x06, Access Error 0x07.
"""

from __future__ import annotations

import math

import pytest
from dynamixel_sdk import COMM_SUCCESS, GroupBulkRead, GroupBulkWrite, PacketHandler

from tests.sdk_ports import PatientPortHandler

from modpack.leader import dxl
from modpack.leader.catalog import load_catalog
from modpack.leader.dxl import load_motors
from modpack.leader.emulator import protocol as p
from modpack.leader.emulator.bus import EmulatedArm
from modpack.leader.emulator.servo import REGISTERED_INSTRUCTION, EmulatedServo
from modpack.paths import leader_arms_dir

ARX = leader_arms_dir() / "arx5_6dof"


def _hex(text: str) -> bytes:
    return bytes.fromhex(text.replace("0x", "").replace("|", " "))


# ---- the e-manual's examples (H1 H2 H3 RSRV ID LEN1 LEN2 INST ... CRC1 CRC2)

OK_STATUS_ID1 = _hex("FF FF FD 00 01 04 00 55 00 A1 0C")  # ID 1, no error, no parameters
# Reg Write: ID1 (XM430-W210), 200 (0x000000C8) to Goal Velocity (104, 0x0068, 4 bytes).
REG_WRITE_INSTRUCTION = _hex("FF FF FD 00 01 09 00 04 68 00 C8 00 00 00 AE 8E")
REG_WRITE_STATUS = OK_STATUS_ID1
# Action: ID1, an instruction already registered by Reg Write.
ACTION_INSTRUCTION = _hex("FF FF FD 00 01 03 00 05 02 CE")
ACTION_STATUS = OK_STATUS_ID1
# Bulk Read: ID1 (XM430-W210) Present Voltage (144, 0x0090, 2 bytes) = 119 (0x0077), ID2
# (XM430-W210) Present Temperature (146, 0x0092, 1 byte) = 36 (0x24).
BULK_READ_INSTRUCTION = _hex("FF FF FD 00 FE 0D 00 92 01 90 00 02 00 | 02 92 00 01 00 1A 05")
BULK_READ_STATUS = (_hex("FF FF FD 00 01 06 00 55 00 77 00 C3 69")
                    + _hex("FF FF FD 00 02 05 00 55 00 24 8B A9"))
# Bulk Write: ID1 (XM430-W210) Max Voltage Limit (32, 0x0020, 2 bytes) = 160 (0x00A0), ID2
# (XM430-W210) Temperature Limit (31, 0x001F, 1 byte) = 80 (0x50). No status packet.
BULK_WRITE_INSTRUCTION = _hex("FF FF FD 00 FE 10 00 93 01 20 00 02 00 A0 00 | 02 1F 00 01 00 50 B7 68")
# Fast Bulk Read: ID3 (XC330-T288) Present Position (132, 4 bytes) = 166 (0xA6), ID7 Present
# PWM (124, 0x007C, 2 bytes) = 421 (0x01A5), ID4 Present Temperature (146, 1 byte) = 31 (0x1F).
# One status packet from the broadcast id, LEN 0x14 = 20 = INST + blocks of 8, 6 and 5 bytes;
# the e-manual prints it as the "ID 3", "ID 7" and "ID 4 Status Packet" tables.
FAST_BULK_READ_PARAMS = _hex("03 84 00 04 00 | 07 7C 00 02 00 | 04 92 00 01 00")
FAST_BULK_READ_INSTRUCTION_AS_PRINTED = _hex("FF FF FD 00 FE 12 00 9A") + FAST_BULK_READ_PARAMS + _hex("20 F2")
FAST_BULK_READ_STATUS = _hex("FF FF FD 00 FE 14 00 55"
                             "| 00 03 A6 00 00 00 67 A4"  # ID 3 block
                             "| 00 07 A5 01 24 74"        # ID 7 block
                             "| 00 04 1F D9 C1")          # ID 4 block (its CRC is the packet's)
# Factory Reset: ID1 (XM430-W210), option 0x01 (reset all except ID).
FACTORY_RESET_INSTRUCTION = _hex("FF FF FD 00 01 04 00 06 01 A1 E6")
FACTORY_RESET_STATUS = OK_STATUS_ID1
# Clear: ID1 (XM430-W210), reset the multi-turn revolution information (P1 0x01 and the fixed
# bytes 44 58 4C 22).
CLEAR_INSTRUCTION = _hex("FF FF FD 00 01 08 00 10 01 44 58 4C 22 B1 DC")
CLEAR_STATUS = OK_STATUS_ID1
# The issue's own packet: Bulk Read of Present Position (132, 4 bytes) from ID1 and ID2.
ISSUE_BULK_READ = _hex("ff ff fd 00 fe 0d 00 92 01 84 00 04 00 02 84 00 04 00 fc 5a")

PING_1 = p.build_packet(1, p.PING, b"")


def _crc_ok(packet: bytes) -> bool:
    return dxl.crc16(packet[:-2]) == int.from_bytes(packet[-2:], "little")


@pytest.mark.parametrize("packet", [REG_WRITE_INSTRUCTION, OK_STATUS_ID1, ACTION_INSTRUCTION, BULK_READ_INSTRUCTION,
                                    BULK_READ_STATUS[:13], BULK_READ_STATUS[13:], BULK_WRITE_INSTRUCTION,
                                    FAST_BULK_READ_STATUS, ISSUE_BULK_READ, FACTORY_RESET_INSTRUCTION,
                                    CLEAR_INSTRUCTION],
                         ids=["reg write", "status", "action", "bulk read", "bulk read status 1", "bulk read status 2",
                              "bulk write", "fast bulk read status", "issue bulk read", "factory reset", "clear"])
def test_crc16_of_the_emanual_packets(packet):
    assert _crc_ok(packet)


def test_fast_bulk_read_example_crcs():
    """The status packet's block CRCs cover the packet from its header to each block's data.
    The instruction's printed CRC (20 F2) is the Fast Sync Read example's, pasted: the real CRC
    of those bytes is what `build_packet` gives, and the SDK sends that."""
    s = FAST_BULK_READ_STATUS
    assert dxl.crc16(s[:14]) == 0xA467 and dxl.crc16(s[:20]) == 0x7424 and dxl.crc16(s[:25]) == 0xC1D9
    assert not _crc_ok(FAST_BULK_READ_INSTRUCTION_AS_PRINTED)
    built = p.build_packet(p.BROADCAST_ID, p.FAST_BULK_READ, FAST_BULK_READ_PARAMS)
    assert built[:-2] == FAST_BULK_READ_INSTRUCTION_AS_PRINTED[:-2]


# ---------------------------------------------------------------------------- e-manual examples, in process

@pytest.fixture
def arm():
    """An emulated bus whose servos are swapped for each example's (`_servos`)."""
    return EmulatedArm(load_motors(ARX))


def _servos(arm: EmulatedArm, model: str, firmware: int, ids) -> dict[int, EmulatedServo]:
    servo_type = load_catalog()[model]
    arm.servos = {i: EmulatedServo(i, servo_type, firmware=firmware) for i in ids}
    return arm.servos


def test_bulk_read_answers_the_emanual_example(arm):
    servos = _servos(arm, "XM430-W210-T", 38, [1, 2])
    servos[1].table[144:146] = (119).to_bytes(2, "little")  # Present Voltage 11.9 V
    servos[2].table[146] = 36  # Present Temperature
    assert arm.handle(BULK_READ_INSTRUCTION, 0.0) == BULK_READ_STATUS


def test_bulk_read_answers_the_issue_packet(arm):
    servos = _servos(arm, "XM430-W210-T", 38, [1, 2])
    servos[1].set_present(166 * dxl.POSITION_UNIT, 0.0, 0.0)
    servos[2].set_present(2079 * dxl.POSITION_UNIT, 0.0, 0.0)
    assert arm.handle(ISSUE_BULK_READ, 0.0) == (p.status_packet(1, 0, _hex("A6 00 00 00"))
                                                + p.status_packet(2, 0, _hex("1F 08 00 00")))


def test_fast_bulk_read_answers_the_emanual_example(arm):
    servos = _servos(arm, "XC330-T288-T", 52, [3, 7, 4])
    servos[3].set_present(166 * dxl.POSITION_UNIT, 0.0, 0.0)
    servos[7].table[124:126] = (421).to_bytes(2, "little")  # Present PWM
    servos[4].table[146] = 31  # Present Temperature
    instruction = p.build_packet(p.BROADCAST_ID, p.FAST_BULK_READ, FAST_BULK_READ_PARAMS)
    assert arm.handle(instruction, 0.0) == FAST_BULK_READ_STATUS
    # firmware too old for Fast Sync Read is too old for Fast Bulk Read (X430 FW45, X330 FW46)
    arm.inject("no_fast_sync_read")
    assert arm.handle(instruction, 0.0) == b""


def test_fast_bulk_read_stops_short_at_a_silent_servo(arm):
    servos = _servos(arm, "XC330-T288-T", 52, [3, 7, 4])
    servos[7].faults.silent = True
    instruction = p.build_packet(p.BROADCAST_ID, p.FAST_BULK_READ, FAST_BULK_READ_PARAMS)
    reply = arm.handle(instruction, 0.0)
    assert reply[:8] == FAST_BULK_READ_STATUS[:8]  # LEN still counts all three blocks
    assert len(reply) == 8 + 8  # only ID 3's block came


def test_bulk_write_applies_the_emanual_example_without_a_status_packet(arm):
    servos = _servos(arm, "XM430-W210-T", 38, [1, 2])
    servos[1].table[32:34] = (150).to_bytes(2, "little")  # the example writes the factory's values:
    servos[2].table[31] = 70  # start from others, or nothing shows it was written
    assert arm.handle(BULK_WRITE_INSTRUCTION, 0.0) == b""
    assert bytes(servos[1].table[32:34]) == _hex("A0 00")  # Max Voltage Limit 160
    assert servos[2].table[31] == 0x50  # Temperature Limit 80
    assert arm.counters["refused_writes"] == 0


def test_reg_write_waits_for_action_as_the_emanual(arm):
    servos = _servos(arm, "XM430-W210-T", 38, [1])
    assert arm.handle(REG_WRITE_INSTRUCTION, 0.0) == REG_WRITE_STATUS
    assert bytes(servos[1].table[104:108]) == bytes(4)  # Goal Velocity not yet written
    assert servos[1].table[69] == 1  # Registered Instruction
    assert arm.handle(ACTION_INSTRUCTION, 0.0) == ACTION_STATUS
    assert bytes(servos[1].table[104:108]) == _hex("C8 00 00 00")  # Goal Velocity 200
    assert servos[1].table[69] == 0
    # "Action has been used without Reg Write": Instruction Error
    assert arm.handle(ACTION_INSTRUCTION, 0.0) == p.status_packet(1, p.ERR_INSTRUCTION)


def test_broadcast_action_runs_every_registered_write_silently(arm):
    servos = _servos(arm, "XM430-W210-T", 38, [1, 2])
    for i in (1, 2):
        goal = (1000 + i).to_bytes(4, "little")
        assert arm.handle(p.build_packet(i, p.REG_WRITE, _hex("74 00") + goal), 0.0) == p.status_packet(i, 0)
    assert arm.handle(p.build_packet(p.BROADCAST_ID, p.ACTION, b""), 0.0) == b""
    assert [int.from_bytes(servos[i].table[116:120], "little") for i in (1, 2)] == [1001, 1002]


def test_reg_write_is_checked_when_registered(arm):
    _servos(arm, "XM430-W210-T", 38, [1])
    # 2 of Goal Position's 4 bytes
    assert arm.handle(p.build_packet(1, p.REG_WRITE, _hex("74 00 00 02")), 0.0) == p.status_packet(1, p.ERR_DATA_LENGTH)
    assert arm.handle(ACTION_INSTRUCTION, 0.0) == p.status_packet(1, p.ERR_INSTRUCTION)  # nothing registered


# ---------------------------------------------------------------------------- factory values

# (Temperature Limit, Max / Min Voltage Limit, PWM Limit, Current Limit, Velocity Limit, Shutdown,
# Velocity I / P Gain, Position D / I / P Gain), each model's e-manual control table
EMANUAL_DEFAULTS = {
    "XL330-M288-T": (70, 70, 35, 885, 1750, 445, 53, 1600, 180, 0, 0, 400),
    "XC330-T288-T": (70, 140, 55, 885, 910, 320, 52, 1200, 40, 0, 0, 900),
    "XL430-W250-T": (72, 140, 60, 885, None, 415, 52, 1000, 100, 4000, 0, 640),
    "XM430-W210-T": (80, 160, 95, 885, 1193, 330, 52, 1920, 100, 0, 0, 800),
    "XM430-W350-T": (80, 160, 95, 885, 1193, 200, 52, 1920, 100, 0, 0, 800),
    "XM540-W270-T": (80, 160, 95, 885, 2047, 128, 52, 1920, 100, 0, 0, 800),
}
DEFAULT_REGISTERS = ((31, 1), (32, 2), (34, 2), (36, 2), (38, 2), (44, 4), (63, 1),
                     (76, 2), (78, 2), (80, 2), (82, 2), (84, 2))
# shared by every X-series model: ID, Baud Rate, Return Delay Time, Operating Mode, Secondary ID,
# Protocol Type, Moving Threshold, Max / Min Position Limit, Status Return Level
COMMON_DEFAULTS = {(7, 1): 1, (8, 1): 1, (9, 1): 250, (11, 1): 3, (12, 1): 255, (13, 1): 2, (24, 4): 10,
                   (48, 4): 4095, (52, 4): 0, (68, 1): 2}


def _table(servo: EmulatedServo, regs) -> tuple:
    return tuple(int.from_bytes(servo.table[a:a + n], "little") for a, n in regs)


@pytest.mark.parametrize("model", sorted(EMANUAL_DEFAULTS))
def test_a_servo_powers_up_with_its_factory_values(model):
    """Before: zeros everywhere but ID, Baud Rate, Return Delay Time, Operating Mode, Status
    Return Level and Current Limit (a position-mode client got P Gain 0 and a limp servo until
    the emulator's first physics step wrote some; XC330 got 400 for its 900)."""
    servo = EmulatedServo(1, load_catalog()[model])
    want = EMANUAL_DEFAULTS[model]
    regs = [r for r, w in zip(DEFAULT_REGISTERS, want) if w is not None]
    assert _table(servo, regs) == tuple(w for w in want if w is not None)
    assert _table(servo, COMMON_DEFAULTS) == tuple(COMMON_DEFAULTS.values())
    if want[4] is None:  # XL430: no Current Limit / Goal Current at all
        assert servo.read(38, 2)[0] == p.ERR_ACCESS


def test_the_driver_leaves_the_factory_gains_and_pwm_limit(sdk_port):
    """The driver configures Return Delay Time, Operating Mode, Current Limit and the watchdog,
    nothing else: gains and PWM Limit read over the bus after open() are the factory's."""
    from modpack.leader.driver import LeaderDriver

    emu, port, ph = sdk_port
    motors = load_motors(ARX)
    limits = [j.current_limit_ma if j.actuated else None for j in motors.joints]
    port.closePort()  # the driver opens the port itself
    try:
        with LeaderDriver("left_arm", emu.ports["left_arm"], motors, 4_000_000, limits, latency_ms=16.0, retries=5):
            pass
    finally:
        assert port.openPort() and port.setBaudRate(4_000_000)
    gains = ((36, 2), (76, 2), (78, 2), (80, 2), (82, 2), (84, 2))
    for row in motors.servos:
        want = EMANUAL_DEFAULTS[row.servo]
        got = tuple(ph.readTxRx(port, row.bus_id, a, n)[0] for a, n in gains)
        assert tuple(int.from_bytes(bytes(g), "little") for g in got) == (want[3],) + want[7:], row.servo


# ---------------------------------------------------------------------------- Status Return Level

def _srl_arm(level: int) -> tuple[EmulatedArm, EmulatedServo]:
    arm = EmulatedArm(load_motors(ARX))
    servo = _servos(arm, "XM430-W210-T", 52, [1])[1]
    assert servo.write(dxl.STATUS_RETURN_LEVEL[0], bytes([level])) == 0
    return arm, servo


@pytest.mark.parametrize("level", [0, 1, 2])
def test_status_return_level_decides_what_is_answered(level):
    """X-series e-manual, Status Return Level(68): 0 answers PING only, 1 PING and READ, 2
    every instruction. Before: every instruction was answered at every level."""
    arm, servo = _srl_arm(level)
    read = p.build_packet(1, p.READ, _hex("84 00 04 00"))
    reads = {
        "read": read,
        "sync read": p.build_packet(p.BROADCAST_ID, p.SYNC_READ, _hex("84 00 04 00 01")),
        "fast sync read": p.build_packet(p.BROADCAST_ID, p.FAST_SYNC_READ, _hex("84 00 04 00 01")),
        "bulk read": p.build_packet(p.BROADCAST_ID, p.BULK_READ, _hex("01 84 00 04 00")),
        "fast bulk read": p.build_packet(p.BROADCAST_ID, p.FAST_BULK_READ, _hex("01 84 00 04 00")),
    }
    led_on = p.build_packet(1, p.WRITE, _hex("41 00 01"))
    others = {
        "write": p.build_packet(1, p.WRITE, _hex("41 00 00")),  # LED off (it is off)
        "reg write": p.build_packet(1, p.REG_WRITE, _hex("41 00 00")),
        "action": p.build_packet(1, p.ACTION, b""),
        "write error": p.build_packet(1, p.WRITE, _hex("74 00 00 02")),  # Data Length Error, unsaid below 2
        "bad crc": led_on[:-1] + bytes([led_on[-1] ^ 0xFF]),  # (a READ with a bad CRC is answered at level 1)
        "unknown instruction": p.build_packet(1, 0x7F, b""),
        "reboot": p.build_packet(1, p.REBOOT, b""),
    }
    assert arm.handle(PING_1, 0.0) == _ping_status(servo)  # every level
    for name, packet in reads.items():
        assert bool(arm.handle(packet, 0.0)) == (level >= 1), name
    for name, packet in others.items():
        assert bool(arm.handle(packet, 0.0)) == (level == 2), name
    # unanswered is not ignored: the write, the Reg Write and its Action were carried out
    assert servo.table[dxl.LED[0]] == 0 and servo.table[REGISTERED_INSTRUCTION[0]] == 0
    answer = arm.handle(p.build_packet(1, p.WRITE, _hex("41 00 01")), 0.0)
    assert answer == (p.status_packet(1, 0) if level == 2 else b"")
    assert servo.table[dxl.LED[0]] == 1


def test_status_return_level_cuts_a_fast_sync_read_short():
    """A servo that does not answer reads (level 0) leaves no block: the packet stops there, as
    with a silent servo."""
    arm = EmulatedArm(load_motors(ARX))
    servos = _servos(arm, "XC330-T288-T", 52, [1, 2, 3])
    assert servos[2].write(dxl.STATUS_RETURN_LEVEL[0], b"\x00") == 0
    reply = arm.handle(p.build_packet(p.BROADCAST_ID, p.FAST_SYNC_READ, _hex("84 00 04 00 01 02 03")), 0.0)
    assert reply[:8] == dxl.fast_status_head(3 * 8) and len(reply) == 8 + 8  # servo 1's block only


# ---------------------------------------------------------------------------- Factory Reset, Clear

def _configured(arm: EmulatedArm, servo: EmulatedServo, new_id: int) -> None:
    """Set as a leader arm's driver leaves it, and renumbered over the wire: none of it the
    factory's."""
    for reg, value in ((dxl.BAUD_RATE, 6), (dxl.RETURN_DELAY, 0), (dxl.OPERATING_MODE, 0), (dxl.CURRENT_LIMIT, 350),
                       (dxl.HOMING_OFFSET, 100)):
        assert servo.write(reg[0], value.to_bytes(reg[1], "little")) == 0, reg
    old_id = servo.id
    assert arm.handle(p.build_packet(old_id, p.WRITE, bytes([dxl.ID[0], 0, new_id])), 0.0) == p.status_packet(old_id, 0)
    assert arm.handle(p.build_packet(new_id, p.PING, b""), 0.0) == _ping_status(servo)  # answers at its new id
    assert arm.handle(p.build_packet(old_id, p.PING, b""), 0.0) == b""


def test_factory_reset_answers_the_emanual_example_and_keeps_the_id(arm):
    """The e-manual's example, option 0x01 (reset all except ID) to ID1: its status packet,
    then the table as shipped but the ID."""
    servo = _servos(arm, "XM430-W210-T", 52, [7])[7]
    _configured(arm, servo, 1)
    assert arm.handle(FACTORY_RESET_INSTRUCTION, 0.0) == FACTORY_RESET_STATUS
    fresh = EmulatedServo(1, load_catalog()["XM430-W210-T"], firmware=52)
    assert bytes(servo.table[:120]) == bytes(fresh.table[:120])  # Baud Rate 1, Return Delay 250, mode 3, ...


@pytest.mark.parametrize("option, kept_id, kept_baud", [(0xFF, False, False), (0x01, True, False), (0x02, True, True)],
                         ids=["0xFF all", "0x01 all but ID", "0x02 all but ID and baud"])
def test_factory_reset_options_keep_what_the_emanual_says(arm, option, kept_id, kept_baud):
    servo = _servos(arm, "XM430-W210-T", 52, [3])[3]
    _configured(arm, servo, 5)
    # the servo answers first, from the id it has, then resets
    assert arm.handle(p.build_packet(5, p.FACTORY_RESET, bytes([option])), 0.0) == p.status_packet(5, 0)
    assert servo.table[dxl.ID[0]] == (5 if kept_id else 1)
    assert servo.table[dxl.BAUD_RATE[0]] == (6 if kept_baud else 1)
    assert (servo.table[dxl.RETURN_DELAY[0]], servo.table[dxl.OPERATING_MODE[0]]) == (250, 3)
    assert servo._get(dxl.CURRENT_LIMIT) == 1193 and servo._get(dxl.HOMING_OFFSET) == 0
    now_id = 5 if kept_id else 1
    assert arm.handle(p.build_packet(now_id, p.PING, b""), 0.0) == _ping_status(servo)
    if not kept_id:
        assert arm.handle(p.build_packet(5, p.PING, b""), 0.0) == b""


def test_factory_reset_to_the_broadcast_id():
    """0xFF to the broadcast id is not carried out (X-series firmware 42 and later); 0x02 is,
    with no status packet."""
    arm = EmulatedArm(load_motors(ARX))
    servos = _servos(arm, "XM430-W210-T", 52, [1, 2])
    for servo in servos.values():
        assert servo.write(dxl.RETURN_DELAY[0], b"\x00") == 0
    assert arm.handle(p.build_packet(p.BROADCAST_ID, p.FACTORY_RESET, b"\xff"), 0.0) == b""
    assert [servo.table[dxl.RETURN_DELAY[0]] for servo in servos.values()] == [0, 0]
    assert arm.handle(p.build_packet(p.BROADCAST_ID, p.FACTORY_RESET, b"\x02"), 0.0) == b""
    assert [servo.table[dxl.RETURN_DELAY[0]] for servo in servos.values()] == [250, 250]
    assert [servo.id for servo in servos.values()] == [1, 2]


def test_factory_reset_refuses_an_option_the_emanual_does_not_list(arm):
    servo = _servos(arm, "XM430-W210-T", 52, [1])[1]
    assert servo.write(dxl.RETURN_DELAY[0], b"\x00") == 0
    for params in (b"\x03", b"", b"\x01\x01"):
        assert arm.handle(p.build_packet(1, p.FACTORY_RESET, params), 0.0) == p.status_packet(1, p.ERR_RESULT_FAIL)
    assert servo.table[dxl.RETURN_DELAY[0]] == 0


def test_a_factory_reset_that_clashes_ids_garbles_their_answers():
    """0xFF makes servo 4 an ID 1 beside the real ID 1: both hear that id and carry out what is
    sent to it, and their status packets collide (the client reads one that fails its CRC)."""
    arm = EmulatedArm(load_motors(ARX))
    servos = _servos(arm, "XM430-W210-T", 52, [1, 4])
    assert arm.handle(p.build_packet(4, p.FACTORY_RESET, b"\xff"), 0.0) == p.status_packet(4, 0)
    reply = arm.handle(PING_1, 0.0)
    assert len(reply) == 14 and not _crc_ok(reply)
    arm.handle(p.build_packet(1, p.WRITE, _hex("41 00 01")), 0.0)  # LED on, to "ID 1"
    assert servos[1].table[dxl.LED[0]] == servos[4].table[dxl.LED[0]] == 1
    assert arm.handle(p.build_packet(4, p.PING, b""), 0.0) == b""  # nobody is ID 4 any more


def test_clear_answers_the_emanual_example_and_drops_the_turn_count():
    """Clear, P1 0x01 and 44 58 4C 22: Present Position back within one turn (0-4095).
    The arm's joint 1 reports two turns and a bit (the servo's count after power-up)."""
    from modpack.leader.emulator.bus import Mounting

    motors = load_motors(ARX)
    n = motors.dof
    arm = EmulatedArm(motors, q0=[0.5, 0, 0, -1.5708, 0, 0], mounting=Mounting([1] * n, [0.0] * n, [2] + [0] * (n - 1)))
    servo = arm.servos[1]
    before = dxl.signed(servo._get(dxl.PRESENT_POSITION), 4)
    assert before == 2 * 4096 + round(0.5 / dxl.POSITION_UNIT)
    assert arm.handle(CLEAR_INSTRUCTION, 0.0) == CLEAR_STATUS
    after = dxl.signed(servo._get(dxl.PRESENT_POSITION), 4)
    assert after == before - 2 * 4096
    arm.advance(0.1)  # and it stays so as the physics runs
    assert 0 <= dxl.signed(servo._get(dxl.PRESENT_POSITION), 4) < 4096


def test_clear_is_refused_while_moving_with_other_parameters_or_old_firmware(arm):
    servo = _servos(arm, "XM430-W210-T", 52, [1])[1]
    servo.set_present(3 * 2 * math.pi, 0.5, 0.0)  # three turns, turning at 0.5 rad/s (above Moving Threshold 10)
    assert arm.handle(CLEAR_INSTRUCTION, 0.0) == p.status_packet(1, p.ERR_RESULT_FAIL)
    servo.set_present(3 * 2 * math.pi, 0.0, 0.0)
    for params in (_hex("02 44 58 4C 22"), _hex("01 44 58 4C 23"), _hex("01")):
        assert arm.handle(p.build_packet(1, p.CLEAR, params), 0.0) == p.status_packet(1, p.ERR_RESULT_FAIL)
    old = _servos(arm, "XM430-W210-T", 38, [1])[1]  # firmware 38: Clear came with 42
    assert arm.handle(CLEAR_INSTRUCTION, 0.0) == p.status_packet(1, p.ERR_INSTRUCTION)
    assert old.id == 1


# ---------------------------------------------------------------------------- framing, with times

def _ping_status(servo: EmulatedServo) -> bytes:
    return p.status_packet(servo.id, 0, bytes(servo.table[0:2]) + bytes([servo.table[6]]))


def test_truncated_packet_is_dropped_after_the_inter_byte_timeout(arm):
    """10 of a Write's 14 bytes, then a valid PING 0.3 s later: the PING is answered as a
    PING (before: the 10 bytes took the PING's first 4 as their own, a CRC error 0x03)."""
    servo = arm.servos[1]
    write = p.build_packet(1, p.WRITE, _hex("74 00 00 02 00 00"))[:10]
    assert arm.handle(write, 10.0) == b""
    assert arm.handle(PING_1, 10.3) == _ping_status(servo)
    assert arm.counters["crc_rejected"] == 0


def test_header_claiming_1000_bytes_does_not_swallow_the_pings_after_it(arm):
    """`ff ff fd 00 01 e8 03 02` (LEN 1000), then PINGs as the SDK sends them after each
    timeout (about 34 ms at 4 Mbit/s with a 16 ms latency timer) and back to back: every one is
    answered (before: the next 99 were taken as that packet's body)."""
    servo = arm.servos[1]
    bogus = _hex("ff ff fd 00 01 e8 03 02")
    t = 20.0
    assert arm.handle(bogus, t) == b""
    for k in range(100):
        t += 0.034
        assert arm.handle(PING_1, t) == _ping_status(servo), k
    # back to back, no time between: the PING's header cannot be inside the 1000-byte packet
    # (it would have been stuffed), so the bogus packet is dropped there
    assert arm.handle(bogus + PING_1 + PING_1, t) == 2 * _ping_status(servo)


def test_parser_is_a_function_of_bytes_and_arrival_times():
    packet = p.build_packet(3, p.WRITE, _hex("40 00 01"))
    # split within the timeout: one packet
    parser = p.PacketParser()
    assert parser.feed(packet[:6], 1.0) == []
    [got] = parser.feed(packet[6:], 1.0 + 0.9 * p.PacketParser.INTER_BYTE_TIMEOUT)
    assert (got.dxl_id, got.instruction, got.params, got.crc_ok) == (3, p.WRITE, _hex("40 00 01"), True)
    # split beyond it: the first part is dropped, the rest is garbage
    parser = p.PacketParser()
    assert parser.feed(packet[:6], 1.0) == []
    assert parser.feed(packet[6:], 1.0 + 1.1 * p.PacketParser.INTER_BYTE_TIMEOUT) == []
    assert parser.dropped == 1
    assert [i.dxl_id for i in parser.feed(packet, 5.0)] == [3]
    # without times (callers that never pass one) the old behaviour: bytes wait for their rest
    parser = p.PacketParser()
    assert parser.feed(packet[:6]) == [] and len(parser.feed(packet[6:])) == 1
    # a header inside the INST/params of the packet being collected ends it
    parser = p.PacketParser()
    got = parser.feed(_hex("ff ff fd 00 01 e8 03 02 01 02") + packet)
    assert [(i.dxl_id, i.crc_ok) for i in got] == [(3, True)] and parser.dropped == 1


def test_stuffed_header_inside_a_packet_is_still_its_own():
    """FF FF FD FD in the params is the sender's stuffing, not a new header."""
    params = _hex("74 00 ff ff fd 01 ff ff fd")
    [got] = p.PacketParser().feed(p.build_packet(1, p.WRITE, params), 0.0)
    assert got.params == params and got.crc_ok


# ---------------------------------------------------------------------------- control table errors

def test_partial_register_writes_are_data_length_errors(arm):
    servo = arm.servos[2]  # XM430-W350, Current Limit 1193
    before = bytes(servo.table)
    assert servo.write(dxl.GOAL_POSITION[0], _hex("00 02")) == p.ERR_DATA_LENGTH  # 2 of 4 bytes
    assert servo.write(dxl.GOAL_CURRENT[0], _hex("ff")) == p.ERR_DATA_LENGTH  # 1 of 2 (before: no limit check)
    assert servo.write(dxl.GOAL_POSITION[0] + 2, _hex("00 00")) == p.ERR_DATA_LENGTH  # the upper half
    assert servo.write(dxl.GOAL_CURRENT[0], _hex("00 00 00")) == p.ERR_DATA_LENGTH  # 1 byte into Goal Velocity
    assert bytes(servo.table) == before
    # over the wire, as the client sees it
    assert arm.handle(p.build_packet(2, p.WRITE, _hex("74 00 00 02")), 0.0) == p.status_packet(2, p.ERR_DATA_LENGTH)
    # whole registers, several at once, are fine: Goal Current and Goal Velocity
    assert servo.write(dxl.GOAL_CURRENT[0], _hex("10 00 20 00 00 00")) == 0


def test_undefined_addresses_are_access_errors(arm):
    servo = arm.servos[2]
    assert servo.write(14, _hex("01")) == p.ERR_ACCESS  # a gap of the EEPROM area
    assert servo.write(200, _hex("01")) == p.ERR_ACCESS  # past the table (before: 0x05)
    assert servo.write(146, _hex("01 02")) == p.ERR_ACCESS  # ends past the table (before: 0x05)
    assert servo.write(dxl.PRESENT_POSITION[0], bytes(4)) == p.ERR_ACCESS  # read-only
    assert arm.handle(p.build_packet(2, p.WRITE, _hex("c8 00 01")), 0.0) == p.status_packet(2, p.ERR_ACCESS)


def test_goal_current_beyond_current_limit_is_a_data_limit_error(arm):
    """5000 against Current Limit 1193: the XM430 e-manual, Current Limit(38): "Goal
    Current(102) can't be configured with any values exceeding Current Limit(38)"; the write
    fails with Data Limit Error 0x06 and Goal Current keeps its value."""
    servo = arm.servos[2]
    assert servo._get(dxl.CURRENT_LIMIT) == 1193
    assert servo.write(dxl.GOAL_CURRENT[0], (100).to_bytes(2, "little")) == 0
    goal = p.build_packet(2, p.WRITE, bytes([dxl.GOAL_CURRENT[0], 0]) + (5000).to_bytes(2, "little"))
    assert arm.handle(goal, 0.0) == p.status_packet(2, p.ERR_DATA_LIMIT)
    assert servo._get(dxl.GOAL_CURRENT, signed=True) == 100
    assert servo.write(dxl.GOAL_CURRENT[0], (-5000 % 65536).to_bytes(2, "little")) == p.ERR_DATA_LIMIT
    assert servo.write(dxl.GOAL_CURRENT[0], (1193).to_bytes(2, "little")) == 0  # at the limit is fine
    # Sync Write and Bulk Write carry no status packet: the servo refuses just the same and
    # the emulator counts the refusal where a test can see it
    sync = p.build_packet(p.BROADCAST_ID, p.SYNC_WRITE, bytes([dxl.GOAL_CURRENT[0], 0, 2, 0, 2])
                          + (5000).to_bytes(2, "little"))
    assert arm.handle(sync, 0.0) == b""
    assert servo._get(dxl.GOAL_CURRENT, signed=True) == 1193
    bulk = p.build_packet(p.BROADCAST_ID, p.BULK_WRITE, bytes([2, dxl.GOAL_CURRENT[0], 0, 2, 0])
                          + (5000).to_bytes(2, "little"))
    assert arm.handle(bulk, 0.0) == b""
    assert servo._get(dxl.GOAL_CURRENT, signed=True) == 1193
    assert arm.state()["counters"]["refused_writes"] == 2


def test_a_status_packet_from_the_client_is_ignored(arm):
    assert arm.handle(p.status_packet(1, 0), 0.0) == b""  # before: Instruction Error 0x02
    assert arm.handle(p.status_packet(p.BROADCAST_ID, 0, _hex("00 01 02")), 0.0) == b""
    assert arm.handle(PING_1, 0.0) == _ping_status(arm.servos[1])  # and the bus is fine after


# ---------------------------------------------------------------------------- the SDK's group classes on a pty

@pytest.fixture(scope="module")
def sdk_port():
    from modpack.leader.emulator.process import EmulatorOptions, EmulatorProcess

    with EmulatorProcess(EmulatorOptions(leader=str(ARX), arms=["left_arm"],
                                         q0={"left_arm": [0.0, 0.6, 0.6, 0.0, 0.0, 0.0]})) as emu:
        port = PatientPortHandler(emu.ports["left_arm"])
        assert port.openPort() and port.setBaudRate(4_000_000)
        try:
            yield emu, port, PacketHandler(2.0)
        finally:
            port.closePort()


def test_sdk_group_bulk_read_and_fast_bulk_read(sdk_port):
    emu, port, ph = sdk_port
    reads = {1: dxl.PRESENT_POSITION, 2: dxl.PRESENT_INPUT_VOLTAGE, 3: dxl.PRESENT_TEMPERATURE}
    got = {}
    for fast in (False, True):
        group = GroupBulkRead(port, ph)
        for dxl_id, (addr, size) in reads.items():
            assert group.addParam(dxl_id, addr, size)
        assert (group.fastBulkRead() if fast else group.txRxPacket()) == COMM_SUCCESS
        assert all(group.isAvailable(i, *reads[i]) for i in reads)
        got[fast] = {i: group.getData(i, *reads[i]) for i in reads}
    rated = {r.bus_id: load_catalog()[r.servo].rated_voltage for r in load_motors(ARX).servos}
    for fast in (False, True):
        assert got[fast][2] == round(rated[2] * 10) and got[fast][3] == 30
    assert abs(dxl.signed(got[True][1], 4) - dxl.signed(got[False][1], 4)) < 60  # the same pose, ms apart


def test_sdk_group_bulk_write(sdk_port):
    emu, port, ph = sdk_port
    group = GroupBulkWrite(port, ph)
    assert group.addParam(2, dxl.GOAL_POSITION[0], 4, list((1234).to_bytes(4, "little")))
    assert group.addParam(3, dxl.LED[0], 1, [1])
    assert group.addParam(4, dxl.GOAL_CURRENT[0], 2, list((50).to_bytes(2, "little")))
    assert group.txPacket() == COMM_SUCCESS
    assert ph.read4ByteTxRx(port, 2, dxl.GOAL_POSITION[0]) == (1234, COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 3, dxl.LED[0]) == (1, COMM_SUCCESS, 0)
    assert ph.read2ByteTxRx(port, 4, dxl.GOAL_CURRENT[0]) == (50, COMM_SUCCESS, 0)
    # Reg Write + broadcast Action through the SDK
    assert ph.regWriteTxRx(port, 2, dxl.GOAL_POSITION[0], 4, list((2000).to_bytes(4, "little"))) == (COMM_SUCCESS, 0)
    assert ph.read4ByteTxRx(port, 2, dxl.GOAL_POSITION[0])[0] == 1234
    assert ph.action(port, p.BROADCAST_ID) == COMM_SUCCESS
    assert ph.read4ByteTxRx(port, 2, dxl.GOAL_POSITION[0])[0] == 2000
    assert emu.state("left_arm")["counters"]["refused_writes"] == 0
