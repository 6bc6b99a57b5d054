"""RateGate and period_ns (pure, no ROS): which stamps of a tick stream pass a lower-rate gate.

The rule (harpy_msgs_py.rates): a stamp passes when it lies in another period bucket
(stamp // period) than the last stamp that passed - a later one, or an earlier one (time went back).
"""

from __future__ import annotations

import math

import pytest

from harpy_msgs_py.rates import RateGate, period_ns

MS = 1_000_000


def passed(gate, stamps):
    return [stamp for stamp in stamps if gate.take(stamp)]


def test_period_of_a_rate_in_integer_nanoseconds():
    assert period_ns(100.0) == 10 * MS
    assert period_ns(500.0) == 2 * MS
    assert period_ns(300.0) == 3_333_333          # rounded to the nearest ns
    assert period_ns(3e9) == 1                     # never below 1 ns


@pytest.mark.parametrize('rate_hz', [0.0, -100.0, math.nan])
def test_a_rate_that_is_not_positive_is_refused(rate_hz):
    with pytest.raises(ValueError, match='> 0'):
        period_ns(rate_hz)
    with pytest.raises(ValueError):
        RateGate(rate_hz)


def test_100_hz_on_a_2_ms_grid_passes_every_10_ms():
    # The module docstring's example: 500 Hz ticks from t = 0 through a 100 Hz gate.
    gate = RateGate(100.0)
    stamps = [k * 2 * MS for k in range(51)]                   # 0 .. 100 ms
    assert passed(gate, stamps) == [k * 10 * MS for k in range(11)]


def test_100_hz_on_a_3_333_ms_grid_passes_the_first_tick_of_each_bucket():
    # 300 Hz ticks (3 333 333 ns apart, slightly under a third of 10 ms): bucket 0 holds ticks 0-3
    # (3 * 3.333333 ms = 9.999999 ms), bucket b >= 1 starts at tick 3b + 1. One stamp passes per
    # bucket, the first one in it.
    tick = period_ns(300.0)
    gate = RateGate(100.0)
    stamps = [k * tick for k in range(300)]                   # one second
    result = passed(gate, stamps)
    assert result == [0] + [(3 * b + 1) * tick for b in range(1, 100)]
    buckets = [stamp // (10 * MS) for stamp in result]
    assert buckets == list(range(100))
    for stamp in result[1:]:
        assert (stamp - tick) // (10 * MS) < stamp // (10 * MS)   # the tick before is in an earlier bucket


def test_due_asks_without_marking():
    gate = RateGate(100.0)
    assert gate.due(0) and gate.due(0)                         # nothing passed yet: anything is due
    assert gate.take(0)
    assert not gate.due(2 * MS) and not gate.take(2 * MS)      # same bucket
    assert gate.due(10 * MS)
    assert gate.due(10 * MS)                                   # still: due() marked nothing
    assert gate.take(10 * MS)
    assert not gate.due(10 * MS)                               # the same stamp again


def test_time_going_back_passes():
    # A sim reset: stamps restart from 0, in an earlier bucket than the last stamp that passed.
    gate = RateGate(100.0)
    assert passed(gate, [k * 2 * MS for k in range(21)]) == [0, 10 * MS, 20 * MS, 30 * MS, 40 * MS]
    assert passed(gate, [k * 2 * MS for k in range(11)]) == [0, 10 * MS, 20 * MS]
    # Back within the bucket of the last pass is not another bucket: it does not pass.
    gate = RateGate(100.0)
    assert gate.take(18 * MS)
    assert not gate.take(12 * MS)
    assert gate.take(8 * MS)                                   # an earlier bucket


def test_reset_lets_the_next_stamp_pass():
    gate = RateGate(100.0)
    assert gate.take(4 * MS)
    assert not gate.take(6 * MS)
    gate.reset()
    assert gate.due(6 * MS)
    assert gate.take(6 * MS)                                   # same bucket, but forgotten
    assert not gate.take(8 * MS)
    assert gate.take(10 * MS)
