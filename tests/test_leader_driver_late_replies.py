"""The leader driver's set-up reads against a reply that is not theirs.

The Dynamixel SDK matches a status packet to its instruction by servo ID only. A servo (or,
on a starved host, the emulator) that answers after the packet timeout leaves its reply to be
taken for the next instruction's: a Write's status (no data) as a Read's crashed the SDK's
read4ByteTxRx with an IndexError, and a bench run ended in a traceback. The driver reads with
the length checked, lets late replies pass before it retries, and returns the value read."""

from __future__ import annotations

from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS

from modpack.leader import dxl
from modpack.leader.driver import LeaderDriver
from modpack.leader.dxl import load_motors
from modpack.paths import leader_arms_dir


class _Port:
    def __init__(self):
        self.cleared = 0
        self.is_using = False

    def clearPort(self):
        self.cleared += 1


class _Handler:
    """readTxRx answers from a script: (data, result) per call."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.calls = 0

    def readTxRx(self, port, dxl_id, address, length):
        self.calls += 1
        data, result = self.answers.pop(0)
        return list(data), result, 0


def _driver(answers):
    motors = load_motors(leader_arms_dir() / "arx5_6dof")
    drv = LeaderDriver("left_arm", "/dev/null", motors, 4_000_000, [100.0] * motors.dof, retries=3, latency_ms=1.0)
    drv.port, drv.ph = _Port(), _Handler(answers)
    return drv


def test_a_reply_of_the_wrong_length_is_not_taken_for_the_read():
    value = (2048 + 7).to_bytes(4, "little")
    drv = _driver([(b"", COMM_SUCCESS), (value, COMM_SUCCESS)])  # a Write's late status, then the answer
    assert drv._read(1, dxl.PRESENT_POSITION, "position") == 2055
    assert drv.ph.calls == 2 and drv.stats.retries == 1
    assert drv.port.cleared == 1  # what came late was dropped before the retry


def test_a_timeout_lets_late_replies_pass_before_the_retry():
    drv = _driver([(b"", COMM_RX_TIMEOUT), (bytes([3]), COMM_SUCCESS)])
    assert drv._read(1, dxl.OPERATING_MODE, "operating mode") == 3
    assert drv.port.cleared == 1
