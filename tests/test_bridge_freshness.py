"""The bridge's freshness checks (modpack.bridge.freshness), for senders whose monotonic clock
has nothing in common with the bridge's: any offset, a drift, delivery jitter."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from modpack.bridge.freshness import CommandFreshness

TIMEOUT = 0.1  # s, bus.command_timeout's default
SENDER = "arms@1d1cf307304947c3af6233947cc99976"

clock_offsets = st.floats(-1e7, 1e7)  # s between the sender's monotonic clock and the bridge's
drifts = st.floats(-5e-5, 5e-5)  # s/s, two quartz clocks (a few ppm; 50 ppm is a poor one)


class Sender:
    """A sender on another machine: its own clock, a delivery delay of 0.2 to 5 ms."""

    def __init__(self, offset: float, drift: float, seed: int = 0, name: str = SENDER):
        self.offset, self.drift, self.name = offset, drift, name
        self.rng = random.Random(seed)
        self.seq = 0

    def send(self, bridge_time: float, delay: float | None = None):
        """(source, seq, stamp, arrival) of a command sent at `bridge_time` on the bridge's clock."""
        self.seq += 1
        stamp = bridge_time * (1 + self.drift) + self.offset
        arrival = bridge_time + (self.rng.uniform(2e-4, 5e-3) if delay is None else delay)
        return self.name, self.seq, stamp, arrival


@settings(max_examples=40, deadline=None)
@given(offset=clock_offsets, drift=drifts, seed=st.integers(0, 1000))
def test_fresh_commands_pass_for_any_clock_offset_and_drift(offset, drift, seed):
    check = CommandFreshness(TIMEOUT)
    sender = Sender(offset, drift, seed)
    for i in range(3000):  # one command every 0.2 s: 10 minutes
        assert check.check(*sender.send(1000.0 + 0.2 * i)) is None


@settings(max_examples=40, deadline=None)
@given(offset=clock_offsets, drift=drifts, seed=st.integers(0, 1000), late=st.floats(TIMEOUT + 0.02, 100.0))
def test_a_command_delayed_past_the_timeout_is_stale(offset, drift, seed, late):
    check = CommandFreshness(TIMEOUT)
    sender = Sender(offset, drift, seed)
    for i in range(200):
        assert check.check(*sender.send(1000.0 + 0.01 * i)) is None
    reason = check.check(*sender.send(1002.0, delay=late))
    assert reason is not None and reason.startswith("stale")
    assert check.check(*sender.send(1002.1)) is None  # the next fresh one passes


@settings(max_examples=40, deadline=None)
@given(offset=clock_offsets, drift=drifts, seed=st.integers(0, 1000), which=st.integers(0, 199))
def test_a_replayed_command_is_refused(offset, drift, seed, which):
    check = CommandFreshness(TIMEOUT)
    sender = Sender(offset, drift, seed)
    sent = [sender.send(1000.0 + 0.01 * i) for i in range(200)]
    for command in sent:
        assert check.check(*command) is None
    source, seq, stamp, _ = sent[which]
    for k in range(5):  # replayed now, as captured, again and again
        reason = check.check(source, seq, stamp, 1002.0 + 0.01 * k)
        assert reason is not None and reason.startswith("replayed or out of order")


@pytest.mark.parametrize("forge,expected", [
    (lambda stamp: 0.0, "stale"),  # issue 16: a stamp of 0 s was accepted
    (lambda stamp: stamp + 1e6, "stamped"),  # and one 1e6 s ahead
    (lambda stamp: stamp - 1e6, "stale"),
    (lambda stamp: float("nan"), "non-finite"),
])
def test_absurd_stamps_are_refused(forge, expected):
    check = CommandFreshness(TIMEOUT)
    sender = Sender(offset=5000.0, drift=0.0)
    for i in range(100):
        assert check.check(*sender.send(1000.0 + 0.01 * i)) is None
    source, seq, real_stamp, arrival = sender.send(1001.0)
    reason = check.check(source, seq, forge(real_stamp), arrival)
    assert reason is not None and reason.startswith(expected), reason
    assert check.check(*sender.send(1001.01)) is None  # the sender's next real command passes


def test_a_forged_sequence_jump_is_refused():
    check = CommandFreshness(TIMEOUT)
    sender = Sender(offset=0.0, drift=0.0)
    for i in range(10):
        assert check.check(*sender.send(1000.0 + 0.01 * i)) is None
    source, _, stamp, arrival = sender.send(1000.5)
    assert check.check(source, 483_999_780_080, stamp, arrival).startswith("sequence jumps")
    assert check.check(*sender.send(1000.51)) is None


def test_a_second_sender_is_refused_until_the_first_goes_quiet():
    check = CommandFreshness(TIMEOUT)
    first = Sender(offset=0.0, drift=0.0, name="arms@a")
    second = Sender(offset=3.0, drift=0.0, name="intruder@b")
    for i in range(50):
        assert check.check(*first.send(1000.0 + 0.01 * i)) is None
        assert check.check(*second.send(1000.0 + 0.01 * i + 0.005)).startswith("a second sender")
    # the first stops (module stopped); past the timeout the second may command
    assert check.check(*second.send(1000.49 + TIMEOUT + 0.01)) is None
    assert check.check(*first.send(1000.65)).startswith("a second sender")  # the second commands now


def test_a_held_bridge_hands_the_stream_to_no_other_sender():
    """The bridge's receiving thread is held 0.3 s (a loaded host): the commander's queued
    commands then arrive at once, all stale, and a capture replayed under another name right
    after them must still be refused: the commander has not gone quiet."""
    check = CommandFreshness(TIMEOUT)
    operator = Sender(offset=0.0, drift=0.0, name="operator@a")
    attacker = Sender(offset=0.0, drift=0.0, name="attacker@0000")
    for i in range(50):
        assert check.check(*operator.send(1000.0 + 0.004 * i)) is None
    released = 1000.2 + 0.3  # when the held thread runs again
    for i in range(75):  # what was sent while it was held, in order: the operator's, then the attacker's
        source, seq, stamp, _ = operator.send(1000.2 + 0.004 * i)
        late = released + 2e-5 * i - (1000.2 + 0.004 * i)
        assert (check.check(source, seq, stamp, released + 2e-5 * i) or "").startswith("stale") == (late > TIMEOUT)
        source, seq, stamp, _ = attacker.send(1000.2 + 0.004 * i)
        assert check.check(source, seq, stamp, released + 2e-5 * i + 1e-5).startswith("a second sender")
    assert check.check(*operator.send(released + 0.004)) is None  # the operator's next command
    assert check.check(*attacker.send(released + 0.006)).startswith("a second sender")


def test_a_command_without_a_named_sender_is_refused():
    assert CommandFreshness(TIMEOUT).check("", 1, 0.0, 1000.0).startswith("no sender")
