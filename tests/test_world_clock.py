"""The simulated operator's clock: the world's pace (a simulation's time), not the host's."""

from __future__ import annotations

import pytest
from hypothesis import given, strategies as st

from modpack.operators.world_clock import RATE_RANGE, WorldClock


def test_without_a_simulation_it_is_the_wall_clock():
    clock = WorldClock()
    assert clock.advance(100.0) == 0.0
    assert clock.advance(101.5) == pytest.approx(1.5)


def test_it_runs_at_the_simulations_measured_pace():
    clock = WorldClock()
    clock.advance(0.0)
    for k in range(11):  # a simulation at 0.4 of real time, read every 0.1 s
        clock.observe(0.04 * k, 0.1 * k)
    assert clock.rate == pytest.approx(0.4)
    start = clock.advance(1.0)
    assert clock.advance(3.0) - start == pytest.approx(0.8)


def test_a_reset_world_restarts_the_measurement_not_the_clock():
    clock = WorldClock()
    clock.advance(0.0)
    for k in range(11):
        clock.observe(5.0 + 0.05 * k, 0.1 * k)  # half speed
    t = clock.advance(1.0)
    clock.observe(0.0, 1.1)  # the reset world's time starts again
    assert clock.rate == pytest.approx(0.5)  # (no negative pace from the jump back)
    for k in range(1, 7):
        clock.observe(0.1 * k, 1.1 + 0.1 * k)  # now at real time
    assert clock.rate == pytest.approx(1.0)
    assert clock.advance(2.0) > t


@given(st.lists(st.tuples(st.floats(0, 1e3), st.floats(0, 0.5), st.booleans()), max_size=60))
def test_the_clock_never_goes_back_and_its_pace_stays_in_range(readings):
    clock = WorldClock()
    now, last = 0.0, 0.0
    for sim_time, step, observe in readings:
        now += step
        if observe:
            clock.observe(sim_time, now)
        t = clock.advance(now)
        assert t >= last and RATE_RANGE[0] <= clock.rate <= RATE_RANGE[1]
        last = t
