"""RatePacer on a fake clock (deterministic): period error, wake lateness, overruns; and the
bench's split of late wake-ups into those a stretched tick caused and the others."""

from __future__ import annotations

import numpy as np
import pytest

from modpack.leader.bench import late_after_stretch
from modpack.runtime import pacing


class FakeClock:
    """time.monotonic and time.sleep for the pacer: sleeping moves the clock, `stall` makes
    the next wake-up come late by that much."""

    def __init__(self):
        self.now = 100.0
        self.stall = 0.0

    def monotonic(self):
        return self.now

    def sleep(self, seconds):
        self.now += seconds + self.stall
        self.stall = 0.0


@pytest.fixture
def clock(monkeypatch):
    fake = FakeClock()
    monkeypatch.setattr(pacing.time, "monotonic", fake.monotonic)
    monkeypatch.setattr(pacing.time, "sleep", fake.sleep)
    return fake


def test_one_late_wake_counts_once_in_lateness_and_twice_in_period_error(clock):
    pacer = pacing.RatePacer(500.0)
    for k in range(10):
        if k == 5:
            clock.stall = 0.0008  # tick 5 wakes 0.8 ms late
        pacer.wait()
    late = pacer.lateness_ms()
    assert len(late) == 10
    assert late[5] == pytest.approx(0.8)
    assert np.count_nonzero(late > 1e-9) == 1
    errors = np.asarray(pacer._errors) * 1e3
    # the long period into tick 5, then the short one out of it (the schedule is absolute)
    assert np.count_nonzero(errors > 0.5) == 2
    assert pacer.overruns == 0


def test_a_wake_later_than_a_period_restarts_the_schedule(clock):
    pacer = pacing.RatePacer(1000.0)
    pacer.wait()
    clock.stall = 0.0035
    pacer.wait()
    assert pacer.overruns == 1
    pacer.wait()  # one period after the late wake, not three catch-up ticks at once
    assert pacer.lateness_ms()[-1] == pytest.approx(0.0)
    assert pacer._wakes[-1] - pacer._wakes[-2] == pytest.approx(0.001)


def test_late_wakes_are_split_by_the_tick_before_them():
    period = 2.0
    work = np.full(100, 0.5)
    late = np.zeros(101)
    work[10] = 2.6  # a stretched tick: the wake after it is late
    late[11] = 1.1
    late[50] = 0.9  # late while the loop slept (tick 49's work was normal)
    work[70] = 1.6  # stretched, but the wake after it came on time
    r = late_after_stretch(late, work, period)
    assert r["late_wakes"] == 2
    assert r["late_after_stretch"] == 1
    assert r["stretched_ticks"] == 2
    assert r["tick_p50_ms"] == pytest.approx(0.5)


def test_a_slow_median_raises_the_stretch_threshold():
    # at 1 kHz a normal tick can take half the period: only three times the median stretches it
    work = np.full(50, 0.55)
    work[5] = 1.2
    work[6] = 1.8
    r = late_after_stretch(np.zeros(51), work, 1.0)
    assert r["stretched_ticks"] == 1
