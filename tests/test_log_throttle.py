"""harpy_msgs_py.log_throttle: one line per period, decided on the caller's clock."""

from __future__ import annotations

import math

import pytest

from harpy_msgs_py.log_throttle import DeadlineLog, LogThrottle


def test_the_first_line_passes_and_then_one_per_period():
    throttle = LogThrottle(1.0)
    times = [0.0, 0.2, 0.999, 1.0, 1.5, 2.0, 2.0, 3.5]
    assert [throttle.ready(t) for t in times] == [True, False, False, True, False, True, False, True]


@pytest.mark.parametrize('period', [0.0, -1.0, math.nan, math.inf])
def test_a_period_that_is_not_positive_and_finite_is_refused(period):
    with pytest.raises(ValueError, match='period'):
        LogThrottle(period)


def test_a_deadline_warning_is_logged_for_windows_after_the_first_answer_once_per_period():
    # One report a second. The first two windows warn but are not logged: in the first nothing
    # was answered yet, the second began before the first answer came (in it). From the third on a
    # warning is logged, then not again within the period; a window that kept up logs nothing.
    log = DeadlineLog(period_s=10.0)
    behind = 'not keeping up since the last report: 10.0 % of the ticks late (limit 0.5 %)'
    reports = [(behind, 0), (behind, 40), (behind, 540), (behind, 1040), (None, 1540),
               (behind, 2040)] + [(behind, 2040 + 500 * k) for k in range(1, 8)]
    logged = [log.ready(warning, answered, float(second)) for second, (warning, answered) in enumerate(reports)]
    assert logged == [False, False, True] + [False] * 9 + [True]     # seconds 2 and 12
