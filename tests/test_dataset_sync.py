"""Streams onto one clock (datasets/sync.py), with literal cases."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from modpack.datasets import sync


def test_grid_and_zero_order_hold():
    ticks = sync.grid(10.0, 10.5, 4.0)
    np.testing.assert_allclose(ticks, [10.0, 10.25, 10.5])
    times = np.array([9.9, 10.1, 10.3, 10.31])
    # latest sample at or before each tick; before the first sample: the first
    assert sync.hold_indices(times, np.array([9.0, 10.0, 10.25, 10.3, 10.5])).tolist() == [0, 0, 1, 2, 3]


def test_stream_times_keep_the_senders_spacing_and_ignore_late_arrivals():
    t = np.array([100.0, 100.01, 100.02, 100.03, 100.04])  # sender clock, 100 Hz
    recv = np.array([5.002, 5.012, 5.300, 5.301, 5.042])  # recorder clock: 2 ms delivery, two rows received late
    np.testing.assert_allclose(sync.stream_times(t, recv), [5.002, 5.012, 5.022, 5.032, 5.042])


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0, 100, allow_nan=False), min_size=1, max_size=50), st.floats(-100, 100, allow_nan=False))
def test_hold_never_looks_ahead(samples, tick):
    times = np.sort(np.asarray(samples))
    i = int(sync.hold_indices(times, np.array([tick]))[0])
    assert 0 <= i < len(times)
    if tick >= times[0]:
        assert times[i] <= tick and (i == len(times) - 1 or times[i + 1] > tick or times[i + 1] == times[i])


def test_a_clock_that_went_back_is_held_over_not_searched():
    """A sender's clock stepped back 5 s: a binary search over those stamps picked rows from
    after the step for ticks before it. The rows that went back are passed over, the hold goes on."""
    times = np.array([0.0, 1.0, 2.0, -3.0, -2.0, 3.0, 4.0])  # rows 3, 4 went back
    assert sync.hold_indices(times, np.array([0.5, 1.5, 2.5, 3.5, 10.0])).tolist() == [0, 1, 2, 5, 6]
    assert sync.increasing_mask(times).tolist() == [True, True, True, False, False, True, True]


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-100, 100, allow_nan=False), min_size=1, max_size=50), st.floats(-200, 200, allow_nan=False))
def test_the_held_row_is_never_one_that_went_back_nor_after_the_tick(samples, tick):
    times = np.asarray(samples)
    i = int(sync.hold_indices(times, np.array([tick]))[0])
    keep = sync.increasing_mask(times)
    assert keep[i]
    if tick >= times[0]:
        assert times[i] <= tick
        later = np.flatnonzero(keep & (np.arange(len(times)) > i))
        assert not len(later) or times[later[0]] > tick
