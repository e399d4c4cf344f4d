"""The Protocol 2.0 emulator and the real driver (dynamixel-sdk) on a pseudo-terminal:
framing, control table, and every injected fault's documented behaviour."""

from __future__ import annotations

import errno
import time
from pathlib import Path

import numpy as np
import pytest
from dynamixel_sdk import COMM_SUCCESS, PacketHandler
from hypothesis import given, settings
from hypothesis import strategies as st

from modpack.leader import dxl, usb_adapter
from modpack.leader.driver import BusLost, DriverError, LeaderDriver, ServoAlert
from modpack.leader.dxl import load_motors
from modpack.leader.emulator import protocol as p
from modpack.leader.emulator.process import EmulatorOptions, EmulatorProcess
from modpack.paths import leader_arms_dir
from tests.sdk_ports import PatientPortHandler

ARX = leader_arms_dir() / "arx5_6dof"
Q0 = [0.0, 0.6, 0.6, 0.0, 0.0, 0.0]  # joints 2 and 3 up: with torque off the arm falls onto its stops
# Where each test's emulator starts: joints 2-4 on their stops, 1, 5 and 6 where friction holds
# them (no zeros but on the stops, so a sign or offset error shows). With torque off nothing
# moves, and an arm at rest is not stepped: the emulator leaves the machine's CPU to the client.
START = [0.4, 0.0, 0.0, -1.5708, 0.3, 0.2]


@given(st.binary(max_size=64))
def test_crc_matches_the_sdk(data):
    ph = PacketHandler(2.0)
    assert p.crc16(data) == ph.updateCRC(0, list(data), len(data))


@given(st.integers(0, 252), st.integers(0, 255), st.binary(max_size=40), st.binary(max_size=8))
def test_packets_round_trip_with_stuffing(dxl_id, ins, params, garbage):
    packet = p.build_packet(dxl_id, ins, params)
    parser = p.PacketParser()
    got = parser.feed(garbage.replace(b"\xff", b"") + packet[:5]) + parser.feed(packet[5:])
    assert len(got) == 1
    assert (got[0].dxl_id, got[0].instruction, got[0].params, got[0].crc_ok) == (dxl_id, ins, params, True)


@given(st.integers(0, 252), st.integers(0, 255), st.lists(st.sampled_from([0x00, 0x12, 0xFD, 0xFF]), max_size=40).map(bytes))
def test_packets_match_the_sdk_byte_for_byte(dxl_id, ins, params):
    """Framing, stuffing and CRC against the SDK's own packet builder (payloads rich in FF FD runs)."""
    ph = PacketHandler(2.0)
    length = len(params) + 3
    packet = [0xFF, 0xFF, 0xFD, 0x00, dxl_id, length & 0xFF, length >> 8, ins, *params, 0, 0]
    packet = ph.addStuffing(packet)
    total = (packet[5] | packet[6] << 8) + 7
    crc = ph.updateCRC(0, packet, total - 2)
    packet[total - 2:total] = [crc & 0xFF, crc >> 8]
    assert p.build_packet(dxl_id, ins, params) == bytes(packet[:total])


@given(st.lists(st.sampled_from([0x00, 0x12, 0xFD, 0xFF]), max_size=40).map(bytes))
def test_driver_packet_handler_agrees_with_the_sdk(params):
    """The driver's packet handler (native CRC, unstuffing skipped when nothing is stuffed)
    gives what the SDK's own does, on status packets rich in FF FD runs."""
    from modpack.leader.driver import _PacketHandler

    sdk, ours = PacketHandler(2.0), _PacketHandler()
    packet = list(p.status_packet(3, 0, params))
    assert ours.updateCRC(0, packet, len(packet) - 2) == sdk.updateCRC(0, packet, len(packet) - 2)
    assert ours.removeStuffing(list(packet)) == sdk.removeStuffing(list(packet))
    length = len(params) + 3  # an instruction packet, CRC still zero, as txPacket hands it over
    tx = [0xFF, 0xFF, 0xFD, 0x00, 0xFE, length & 0xFF, length >> 8, 0x83, *params, 0, 0]
    assert ours.addStuffing(list(tx)) == sdk.addStuffing(list(tx))


def test_header_inside_payload_is_stuffed():
    packet = p.build_packet(1, p.WRITE, b"\x74\x00\xff\xff\xfd\x01")
    assert b"\xff\xff\xfd\xfd" in packet[7:]
    [got] = p.PacketParser().feed(packet)
    assert got.params == b"\x74\x00\xff\xff\xfd\x01"


@pytest.fixture(scope="module")
def motors():
    return load_motors(ARX)


@pytest.fixture(scope="module")
def _emulator_process():
    with EmulatorProcess(EmulatorOptions(leader=str(ARX), arms=["left_arm"], q0={"left_arm": START})) as emu:
        yield emu


@pytest.fixture
def emulator(_emulator_process):
    _emulator_process.reset()  # power-cycled between tests: no fault carries over
    return _emulator_process


@pytest.fixture(params=["fast", "plain"])
def sync_read(request):
    """Each fault test runs with the loop's read as Fast Sync Read and as plain Sync Read."""
    return request.param


def _driver(emu, motors, **kw):
    kw.setdefault("latency_ms", 16.0)  # the emulator shares a loaded test machine
    kw.setdefault("retries", 5)
    limits = [j.current_limit_ma if j.actuated else None for j in motors.joints]
    return LeaderDriver("left_arm", emu.ports["left_arm"], motors, 4_000_000, limits, **kw)


def test_sdk_ping_read_write_on_the_pty(emulator, motors):
    port = PatientPortHandler(emulator.ports["left_arm"])
    ph = PacketHandler(2.0)
    assert port.openPort() and port.setBaudRate(4_000_000)
    try:
        for row in motors.servos:
            model, result, error = ph.ping(port, row.bus_id)
            assert (result, error, model) == (COMM_SUCCESS, 0, row.model_number)
        _, result, _ = ph.ping(port, 42)
        assert result != COMM_SUCCESS  # nobody there
        # EEPROM is locked while torque is on; read-only registers refuse writes
        assert ph.write1ByteTxRx(port, 2, dxl.TORQUE_ENABLE[0], 1) == (COMM_SUCCESS, 0)
        assert ph.write1ByteTxRx(port, 2, dxl.OPERATING_MODE[0], 0)[1] == p.ERR_ACCESS
        assert ph.write2ByteTxRx(port, 2, dxl.PRESENT_CURRENT[0], 5)[1] == p.ERR_ACCESS
        # goal current above the Current Limit register is refused (data limit)
        limit, result, _ = ph.read2ByteTxRx(port, 2, dxl.CURRENT_LIMIT[0])
        assert ph.write2ByteTxRx(port, 2, dxl.GOAL_CURRENT[0], limit + 1)[1] == p.ERR_DATA_LIMIT
        assert ph.write1ByteTxRx(port, 2, dxl.TORQUE_ENABLE[0], 0) == (COMM_SUCCESS, 0)
    finally:
        port.closePort()


def test_driver_configures_servos_and_reads_the_pose(emulator, motors, sync_read):
    with _driver(emulator, motors, sync_read=sync_read) as drv:
        assert drv.fast == (sync_read == "fast")
        # the reading is the arm's pose at some moment between two looks at the emulator's true
        # state (at rest from START; a joint that moved would move one way; the registers are
        # the pose of the physics' last step)
        q0 = np.asarray(emulator.state("left_arm")["q"])
        reading = drv.read()
        q1 = np.asarray(emulator.state("left_arm")["q"])
        drv.write_currents(np.zeros(len(drv.actuated_rows)))
        state = emulator.state("left_arm")
        assert reading.position.shape == (7,)
        lo, hi = np.minimum(q0, q1) - 0.01, np.maximum(q0, q1) + 0.01
        assert np.all((reading.position[:6] >= lo) & (reading.position[:6] <= hi)), (q0, reading.position[:6], q1)
        # operating mode, current limit and watchdog as configured; passive joints stay off
        assert state["torque_on"] == [j.actuated for j in motors.joints]
        for j, limit in zip(motors.joints, state["current_limit_ma"]):
            if j.actuated:
                assert limit <= j.current_limit_ma + 1e-9
                assert limit >= j.current_limit_ma - j.current_unit_ma
    assert emulator.state("left_arm")["torque_on"] == [False] * 6  # torque off on close


def test_gravity_current_written_over_the_bus_holds_the_arm(emulator, motors):
    """Gravity compensation over the bus holds the arm where the hand leaves it: the arm rests
    on its stops while the driver opens (torque off, nothing falls), the loop runs, the arm is
    put at Q0 (as a hand would), the loop settles it, and then it holds for 2 s; released, it
    falls (so what held it was the current, not friction or a stop)."""
    from modpack.modules.arms.control import ArmController, JointLimits, LeaderModel

    limits = JointLimits.build([j.actuated for j in motors.joints], [j.torque_per_current for j in motors.joints],
                               [j.current_limit_ma for j in motors.joints], damping=[0.1] * 6)
    ctl = ArmController(LeaderModel(motors.urdf), limits)
    act = limits.actuated

    def tick(drv):
        r = drv.read()
        drv.write_currents(ctl.step(r.position[:6], r.velocity[:6], 0.002)[act])
        time.sleep(0.002)
        return r

    def hold(drv, seconds):
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            tick(drv)

    with _driver(emulator, motors) as drv:  # at rest on its stops (START): nothing falls meanwhile
        hold(drv, 0.05)
        emulator.set_pose("left_arm", Q0)
        # settled: the actuated joints at rest for 0.1 s (within 5 s, however loaded the machine)
        still_since, deadline = None, time.monotonic() + 5.0
        while time.monotonic() < deadline:
            moving = np.max(np.abs(tick(drv).velocity[:6][act])) > 0.02
            now = time.monotonic()
            still_since = None if moving else (still_since or now)
            if still_since is not None and now - still_since >= 0.1:
                break
        assert still_since is not None, "the compensated arm never came to rest"
        start = drv.read().position[:6]
        assert np.all(np.abs(start - Q0)[act] < 0.2), start  # caught near where it was put, not on a stop
        hold(drv, 2.0)
        end = drv.read().position[:6]
    assert np.degrees(np.max(np.abs(end - start)[act])) < 2.0
    time.sleep(0.3)  # torque off: the arm falls
    assert np.degrees(np.max(np.abs(np.asarray(emulator.state("left_arm")["q"]) - end)[act])) > 10.0


@pytest.fixture
def eager_emulator():
    """An emulator whose physics never waits for a quiet bus: the reference for what the waiting
    costs (for one test: left running, its physics would load the machine under the tests after)."""
    options = EmulatorOptions(leader=str(ARX), arms=["left_arm"], q0={"left_arm": START}, wait_for_quiet_bus=False)
    with EmulatorProcess(options) as emu:
        yield emu


def test_physics_keeps_time_under_a_bus_that_never_rests(emulator, eager_emulator, motors):
    """The physics waits for a quiet bus, but never for long: under a client that streams
    Sync Writes (zero Goal Current, no status packets) faster than the emulator takes them in,
    so that an instruction is always waiting, the arm is integrated as much as in an emulator
    beside it that never waits for the bus, streamed to alike in the same second (both need
    the same CPU for the same packets, so a loaded machine starves both alike: what it skips
    then is no property of the loop)."""
    import os
    import termios
    import tty

    def integrated(a: dict, b: dict) -> float:  # s of physics integrated (not skipped) from a to b
        return (b["t"] - a["t"]) - (b["dropped_time"] - a["dropped_time"])

    fds = []
    for emu in (emulator, eager_emulator):
        fds.append(os.open(emu.ports["left_arm"], os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK))
        tty.setraw(fds[-1], termios.TCSANOW)
    ids = [j.bus_id for j in motors.joints if j.actuated]
    zero = bytes([dxl.GOAL_CURRENT[0], 0, dxl.GOAL_CURRENT[1], 0]) + b"".join(bytes([i, 0, 0]) for i in ids)
    burst = p.build_packet(p.BROADCAST_ID, p.SYNC_WRITE, zero) * 8
    try:
        before, eager0, wall0 = emulator.state("left_arm"), eager_emulator.state("left_arm"), time.monotonic()
        while time.monotonic() - wall0 < 1.0:
            for fd in fds:
                try:
                    os.write(fd, burst)
                except BlockingIOError:  # the emulator is behind: its input is full, the bus busy still
                    pass
            time.sleep(0.00005)
        # a starved client may have let the emulator catch up just now: fill its input to the
        # brim, so that more is waiting when the second is read off, whatever the host did
        for _ in range(10_000):
            try:
                os.write(fds[0], burst)
            except BlockingIOError:
                break
        state, eager = emulator.state("left_arm"), eager_emulator.state("left_arm")
    finally:
        for fd in fds:
            os.close(fd)
        # the pty holds what the emulator had not read yet: let it take all of it in, or the
        # next test's first instruction waits behind a second of Sync Writes
        seen, deadline = -1, time.monotonic() + 5.0
        while time.monotonic() < deadline and seen != (seen := emulator.state("left_arm")["counters"]["packets"]):
            time.sleep(0.05)
    # the bus was busy the whole time: the emulator took packets in all along and had more
    # waiting when the second ended
    assert state["counters"]["packets"] - before["counters"]["packets"] > 200
    assert seen > state["counters"]["packets"]
    # A loop that waited for a quiet bus, or that put off a step overdue whenever an
    # instruction was waiting, integrates next to nothing here (0.000-0.006 s against the
    # reference's 0.3-0.8 s, measured with a CPU-bound process beside them); this one as much
    # as the reference, give or take how two emulators that both have more work than CPU
    # happen to share it (0.56 to 1.7 times the reference's).
    busy, floor = integrated(before, state), integrated(eager0, eager)
    assert busy > floor / 3, (busy, floor)


def test_dropped_replies_are_retried(emulator, motors, sync_read):
    with _driver(emulator, motors, sync_read=sync_read, retries=3) as drv:
        emulator.inject("left_arm", "drop", count=2)
        drv.read()
        assert drv.stats.retries >= 1
        assert emulator.state("left_arm")["counters"]["dropped"] == 2


def test_requested_read_is_collected_and_retried(emulator, motors, sync_read):
    """request() then read(), as the module does for two arms: a dropped reply to the request
    sent early is retried like any other."""
    with _driver(emulator, motors, sync_read=sync_read, retries=3) as drv:
        before = drv.read().position
        emulator.inject("left_arm", "drop", count=1)
        drv.request()
        reading = drv.read()
        after = drv.read().position
        assert drv.stats.retries >= 1
        # the retried reading is the arm's position at some moment between the reads before
        # and after it (a joint that moved while the retry waited out its timeout moved one way)
        lo, hi = np.minimum(before, after) - 0.01, np.maximum(before, after) + 0.01
        assert np.all((reading.position >= lo) & (reading.position <= hi)), (before, reading.position, after)
        assert reading.bus_time > 0


def test_crc_errors_are_retried(emulator, motors, sync_read):
    with _driver(emulator, motors, sync_read=sync_read, retries=3) as drv:
        emulator.inject("left_arm", "crc", count=2)
        drv.read()
        assert drv.stats.retries >= 1
        assert emulator.state("left_arm")["counters"]["corrupted"] == 2


def test_lost_bus_stops_after_bounded_retries(emulator, motors, sync_read):
    with _driver(emulator, motors, sync_read=sync_read, retries=2) as drv:
        emulator.inject("left_arm", "drop_probability", probability=1.0)
        started = time.monotonic()
        with pytest.raises(BusLost, match=r"left_arm leader: no valid reply from servo 1 \(joint 1, .*3 tries"):
            drv.read()
        assert time.monotonic() - started < 1.0  # 3 tries of a 34 ms packet timeout each, then stop


def test_silent_servo_is_named(emulator, motors, sync_read):
    with _driver(emulator, motors, sync_read=sync_read, retries=1) as drv:
        emulator.inject("left_arm", "silent", id=3)
        with pytest.raises(BusLost, match=r"servo 3 \(joint 3, XM430-W350-T\)"):
            drv.read()


def test_overload_alert_turns_torque_off_and_names_the_servo(emulator, motors, sync_read):
    drv = _driver(emulator, motors, sync_read=sync_read).open()
    try:
        emulator.inject("left_arm", "overload", id=2)
        time.sleep(0.05)
        with pytest.raises(ServoAlert, match=r"servo 2 \(joint 2, XM430-W350-T\) reports overload.*torque is off"):
            drv.read()
        # torque off is a broadcast (no status packet comes back); the emulator's state is read
        # over another channel, so give the pty a moment to deliver it
        deadline = time.monotonic() + 1.0
        while any(emulator.state("left_arm")["torque_on"]) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not any(emulator.state("left_arm")["torque_on"])
    finally:
        drv.close()


def test_bus_watchdog_stops_a_servo_when_the_pc_goes_quiet(emulator, motors):
    drv = _driver(emulator, motors, watchdog_s=0.1).open()
    try:
        limits = [min(200.0, j.current_limit_ma or 0) for j in motors.joints]
        drv.write_currents(np.array([limits[i] for i, j in enumerate(motors.joints) if j.actuated]))
        assert any(c != 0 for c in emulator.state("left_arm")["current_ma"])
        time.sleep(0.4)  # the PC says nothing for 4 watchdog periods
        state = emulator.state("left_arm")
        assert all(state["watchdog_tripped"][i] for i, j in enumerate(motors.joints) if j.actuated)
        assert state["current_ma"] == [0.0] * 6
    finally:
        drv.close()


def test_wrong_servo_model_is_refused(emulator, motors):
    import dataclasses

    rows = list(motors.joints)
    rows[1] = dataclasses.replace(rows[1], model_number=1200, servo="XL330-M288-T")
    wrong = dataclasses.replace(motors, joints=tuple(rows))
    with pytest.raises(Exception, match=r"servo 2 is model 1020, motors.yaml expects XL330-M288-T"):
        _driver(emulator, wrong).open()


def test_missing_port_is_one_line(motors):
    drv = LeaderDriver("left_arm", "/dev/does-not-exist", motors, 4_000_000,
                       [j.current_limit_ma if j.actuated else None for j in motors.joints])
    with pytest.raises(Exception, match=r"left_arm leader: cannot open /dev/does-not-exist"):
        drv.open()


def test_modpack_leader_emulate_serves_any_sdk_client():
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "modpack.cli.main", "leader", "emulate", "leader_arm=arx5_6dof"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline().strip()
        assert first.startswith("left_arm: /dev/pts/"), first + proc.stderr.read()
        port = PatientPortHandler(first.split(": ", 1)[1])
        ph = PacketHandler(2.0)
        assert port.openPort() and port.setBaudRate(4_000_000)
        # The SDK waits 34 ms for an answer. The emulator has just started, both arms falling
        # onto their stops, on a loaded machine: as a client on a slow bus would, try again
        # (3 times at most), and drop what a timed-out try left on the port before the next.
        def tries(transact):
            for _ in range(3):
                out = transact()
                if (out[1] if isinstance(out, tuple) else out) == COMM_SUCCESS:
                    return out
                time.sleep(0.05)
                port.clearPort()
            return out

        model, result, _ = tries(lambda: ph.ping(port, 2))
        # the SDK's own group Fast Sync Read against the plain one, present position of servos 1-3
        from dynamixel_sdk import GroupSyncRead

        positions = {}
        for fast in (True, False):
            group = GroupSyncRead(port, ph, dxl.PRESENT_POSITION[0], 4)
            for dxl_id in (1, 2, 3):
                group.addParam(dxl_id)
            assert tries(group.fastSyncRead if fast else group.txRxPacket) == COMM_SUCCESS
            positions[fast] = [dxl.signed(group.getData(i, dxl.PRESENT_POSITION[0], 4), 4) for i in (1, 2, 3)]
        port.closePort()
        assert (result, model) == (COMM_SUCCESS, 1020)
        # the same pose, to within what a falling joint moves in the few ms between the reads
        assert all(abs(a - b) < 60 for a, b in zip(positions[True], positions[False])), positions
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:  # never leave it running (it would load every later test)
            proc.kill()
            out, _ = proc.communicate()
    assert "stopped" in out


# ---------------------------------------------------------------------- Fast Sync Read

class _BytesPort:
    """Just enough of a PortHandler for the SDK's receive path: serves `data`, then nothing."""

    def __init__(self, data: bytes):
        self.data, self.is_using = bytearray(data), True

    def readPort(self, length):
        out, self.data = bytes(self.data[:length]), self.data[length:]
        return list(out)

    def isPacketTimeout(self):
        return not self.data


_block_data = st.lists(st.sampled_from([0x00, 0x12, 0xFD, 0xFF]), min_size=10, max_size=10).map(bytes)


@given(st.lists(st.tuples(st.integers(0, 252), st.sampled_from([0, 0x80, 0x07]), _block_data), min_size=1, max_size=8))
def test_fast_status_packet_parses_in_the_sdk_and_every_block_crc_holds(blocks):
    """The emulator's Fast Sync Read answer: one packet the SDK's own receive path accepts (its
    CRC is the last block's), nothing stuffed even in FF FF FD runs, and each block's CRC
    covering the packet up to it, from the header the driver rebuilds (dxl.fast_status_head)."""
    from modpack.leader.driver import _PacketHandler

    packet = p.fast_status_packet(blocks)
    size = 14
    data, result, _ = _PacketHandler().fastSyncReadRx(_BytesPort(packet), p.BROADCAST_ID, len(blocks) * size)
    assert result == COMM_SUCCESS
    raw = bytes(data)
    head = dxl.fast_status_head(len(blocks) * size)
    assert packet.startswith(head)
    for k, (dxl_id, error, block) in enumerate(blocks):
        at = k * size
        assert raw[at:at + 12] == bytes([error, dxl_id]) + block  # not stuffed
        assert dxl.crc16(head + raw[:at + 12]) == int.from_bytes(raw[at + 12:at + 14], "little")


def test_driver_rejects_a_fast_block_with_a_bad_crc_or_a_wrong_id(motors):
    """A flipped bit inside the packet that the SDK's one CRC still passes (it sits in a block
    CRC the SDK does not check) is caught by the driver; so is a block from the wrong servo."""
    from modpack.leader.driver import _PacketHandler

    drv = LeaderDriver("left_arm", "/dev/null", motors, 4_000_000,
                       [j.current_limit_ma if j.actuated else None for j in motors.joints])
    ids = [r.bus_id for r in motors.servos]
    blocks = [(i, 0, bytes(10)) for i in ids]
    drv.ph = _PacketHandler()
    drv.port = _BytesPort(p.fast_status_packet(blocks))
    assert drv._collect_fast().position.shape == (len(ids),)
    packet = bytearray(p.fast_status_packet(blocks))
    packet[8 + 12] ^= 0x01  # first block's CRC
    crc = dxl.crc16(bytes(packet[:-2]))
    packet[-2:] = crc.to_bytes(2, "little")  # the packet's own CRC made to match again
    drv.port = _BytesPort(bytes(packet))
    assert drv._collect_fast() == "bad CRC in the Fast Sync Read block of servo 1 (joint 1, XL330-M288-T)"
    swapped = [blocks[1], blocks[0], *blocks[2:]]
    drv.port = _BytesPort(p.fast_status_packet(swapped))
    assert "block 1 is from servo 2" in drv._collect_fast()


def test_fast_and_plain_sync_read_agree(emulator, motors):
    with _driver(emulator, motors, sync_read="auto") as drv:
        assert drv.fast and drv.read_note == "Fast Sync Read"
        fast = drv.read()
        drv.fast = False
        plain = drv.read()
    np.testing.assert_allclose(fast.position, plain.position, atol=0.02)
    np.testing.assert_allclose(fast.current, plain.current, atol=1e-9)


def test_return_delay_time_is_set_to_zero(emulator, motors):
    port = PatientPortHandler(emulator.ports["left_arm"])
    ph = PacketHandler(2.0)
    assert port.openPort() and port.setBaudRate(4_000_000)
    try:
        assert ph.read1ByteTxRx(port, 1, dxl.RETURN_DELAY[0])[0] == 250  # the factory's
    finally:
        port.closePort()
    with _driver(emulator, motors) as drv:
        assert [drv._read(r.bus_id, dxl.RETURN_DELAY, "return delay") for r in motors.servos] == [0] * len(motors.servos)
    emulator.reset()
    with _driver(emulator, motors, return_delay=None) as drv:  # as the bench's factory case: left as shipped
        assert [drv._read(r.bus_id, dxl.RETURN_DELAY, "return delay") for r in motors.servos] == [250] * len(motors.servos)


@pytest.fixture(scope="module")
def old_firmware():
    options = EmulatorOptions(leader=str(ARX), arms=["left_arm"], q0={"left_arm": START}, fast_sync_read=False)
    with EmulatorProcess(options) as emu:
        yield emu


def test_firmware_without_fast_sync_read_falls_back_or_is_refused(old_firmware, motors):
    with _driver(old_firmware, motors, sync_read="auto") as drv:
        assert not drv.fast
        assert drv.read_note.startswith("Sync Read (Fast Sync Read not answered: no valid Fast Sync Read reply")
        # the reading is the arm's position at some moment between two looks
        q0 = np.asarray(old_firmware.state("left_arm")["q"])
        reading = drv.read().position[:6]
        q1 = np.asarray(old_firmware.state("left_arm")["q"])
        assert np.all((reading >= np.minimum(q0, q1) - 0.01) & (reading <= np.maximum(q0, q1) + 0.01)), (q0, reading, q1)
        assert drv.stats.retries == 0  # the trial at start is not a retry of the loop
    old_firmware.reset()  # counts torque enables from zero again
    with pytest.raises(Exception, match=r"left_arm leader: no valid Fast Sync Read reply .*firmware may predate "
                                        r"Fast Sync Read.*modules.arms.sync_read=plain"):
        _driver(old_firmware, motors, sync_read="fast").open()
    assert old_firmware.state("left_arm")["torque_enables"] == [0] * 6  # refused before torque went on


def test_servos_that_stop_answering_fast_sync_read_are_read_plain(emulator, motors):
    from modpack.leader.driver import FAST_GIVE_UP

    with _driver(emulator, motors) as drv:
        assert drv.fast
        emulator.inject("left_arm", "no_fast_sync_read")
        for _ in range(FAST_GIVE_UP):
            drv.read()  # each one a failed Fast Sync Read, then a plain retry that works
        assert not drv.fast
        assert drv.read_note.startswith(f"Sync Read (Fast Sync Read failed {FAST_GIVE_UP} ticks in a row")
        retries = drv.stats.retries
        assert retries == FAST_GIVE_UP
        drv.read()
        assert drv.stats.retries == retries  # plain from then on: no timeout a tick


def test_a_slow_usb_adapter_timer_is_lowered_before_the_first_packet(emulator, motors, tmp_path, monkeypatch):
    name = Path(emulator.ports["left_arm"]).name
    timer = tmp_path / name / "latency_timer"  # as ftdi_sio publishes it, for the emulator's pty
    timer.parent.mkdir()
    timer.write_text("64\n")
    monkeypatch.setattr(usb_adapter, "SYSFS_USB_SERIAL", tmp_path)
    with _driver(emulator, motors) as drv:
        assert drv.adapter_note == f"{name} USB latency 64 -> 1 ms"
        drv.read()
    assert timer.read_text().strip() == "1"


def test_a_slow_timer_that_cannot_be_lowered_stops_before_torque_on(emulator, motors, tmp_path, monkeypatch):
    timer = tmp_path / Path(emulator.ports["left_arm"]).name / "latency_timer"
    timer.parent.mkdir()
    timer.write_text("64\n")
    monkeypatch.setattr(usb_adapter, "SYSFS_USB_SERIAL", tmp_path)

    def refuse(path):
        raise PermissionError(errno.EACCES, "Permission denied", str(path))

    monkeypatch.setattr(usb_adapter, "_lower", refuse)
    with pytest.raises(DriverError, match=r"^left_arm leader: .* USB latency timer is 64 ms, above the 16 ms .*"
                                          r"echo 1 \| sudo tee "):
        _driver(emulator, motors).open()
    state = emulator.state("left_arm")
    assert state["torque_enables"] == [0] * 6 and not any(state["torque_on"])  # never configured nor enabled
    assert state["counters"]["packets"] <= 2  # the torque-off broadcasts of close(), nothing that wants an answer
