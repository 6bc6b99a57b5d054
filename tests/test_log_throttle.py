"""harpy_msgs_py.log_throttle: one line per period, decided on the caller's clock."""

from __future__ import annotations

import math

import pytest

from harpy_msgs_py.log_throttle import LogThrottle


def test_the_first_line_passes_and_then_one_per_period():
    throttle = LogThrottle(1.0)
    times = [0.0, 0.2, 0.999, 1.0, 1.5, 2.0, 2.0, 3.5]
    assert [throttle.ready(t) for t in times] == [True, False, False, True, False, True, False, True]


@pytest.mark.parametrize('period', [0.0, -1.0, math.nan, math.inf])
def test_a_period_that_is_not_positive_and_finite_is_refused(period):
    with pytest.raises(ValueError, match='period'):
        LogThrottle(period)
