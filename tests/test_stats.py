"""ArrivalTimes: the rate, mean rate, age and gaps every stream counter shares (bus
subscriptions, phone poses, headset poses, video frames)."""

from __future__ import annotations

import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from modpack.runtime.stats import ArrivalTimes
from tests.conftest import wait_for


@settings(max_examples=200, deadline=None)
@given(rate=st.floats(5.0, 2000.0), seconds=st.floats(1.5, 5.0), window=st.floats(0.2, 1.0))
def test_a_steady_stream_reads_its_rate(rate, seconds, window):
    times = ArrivalTimes(window=100_000)
    n = int(seconds * rate)
    for k in range(n):
        times.add(10.0 + k / rate)
    now = 10.0 + (n - 1) / rate
    # over a window, one event either side of its edges
    assert times.rate(now, window) == pytest.approx(rate, abs=1.0 / window + 1e-9)
    assert times.mean_rate() == pytest.approx(rate, rel=1e-9)
    assert times.count == n


def test_a_young_stream_is_rated_over_its_age_not_the_whole_window():
    times = ArrivalTimes()
    for k in range(13):  # 0.2 s at 60 Hz
        times.add(5.0 + k / 60)
    assert times.rate(5.0 + 12 / 60, window=1.0) == pytest.approx(65, abs=1)
    assert times.rate(5.0 + 12 / 60 + 1.5, window=1.0) == 0.0  # and a stopped one reads 0


def test_only_the_window_is_kept_but_the_totals_run_on():
    times = ArrivalTimes(window=10)
    for k in range(100):
        times.add(float(k))
    assert times.count == 100 and times.first == 0.0 and times.last == 99.0
    assert times.between(0.0, 99.0) == 10
    assert times.rate_between(90.0, 99.0) == pytest.approx(10 / 9)


def test_empty_and_single_event_answers_are_none_or_zero():
    times = ArrivalTimes()
    assert times.rate(1.0) == 0.0 and times.mean_rate() is None and times.age(1.0) is None
    assert times.gaps_ms() is None
    times.add(1.0)
    assert times.mean_rate() is None
    assert times.age(0.5) == 0.0  # an event stamped after `now` was read is not in the future
    assert times.age(1.25) == pytest.approx(0.25)


def test_gaps_are_p50_and_max_in_ms():
    times = ArrivalTimes()
    for t in (0.0, 0.010, 0.020, 0.030, 0.080):
        times.add(t)
    p50, biggest = times.gaps_ms()
    assert p50 == pytest.approx(10.0) and biggest == pytest.approx(50.0)


def test_reading_while_another_thread_adds_never_raises():
    """Reads that overlap many adds never raise, and each sees a consistent window: events
    1 ms apart, at most 1000 a second."""
    times = ArrivalTimes(window=64)
    stop = threading.Event()
    errors = []

    def writer():
        k = 0
        try:
            while not stop.is_set():
                k += 1
                times.add(k * 0.001)
        except Exception as err:  # in a thread it would only be a warning
            errors.append(err)

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        assert wait_for(lambda: times.count >= 3, interval=0.001)
        start, reads = times.count, 0
        while (reads < 2000 or times.count < start + 1000) and thread.is_alive():
            seen = times.count
            rate = times.rate(times.last)
            p50, biggest = times.gaps_ms()
            reads += 1
            assert 0 <= rate <= 1000 + 1e-6, rate
            # 0 only when the writer added a whole window (64) between the read of `last` and
            # the window's copy (a GIL switch there: a fresh-clone make test saw it once)
            assert rate > 0 or times.count - seen >= 64, (rate, times.count - seen)
            assert p50 == pytest.approx(1.0) and biggest == pytest.approx(1.0), (p50, biggest)
    finally:
        stop.set()
        thread.join()
    assert not errors, errors
    assert times.count >= start + 1000  # the reads did overlap the adds
