"""Throttling of a repeated log line on the steady clock, decided before the line is built.

rclpy's ``throttle_duration_sec`` finds its call site with ``inspect`` on every call, whether or not
the line is then logged: about 0.4 ms a call on the 2-core bench machine (against 2 us for a call
below the log level). A node rejecting a bad message on each of several topics at 50 Hz spent a
large share of its time there, and the lockstep graph under the bad-input table ran at half speed.
The nodes ask a :class:`LogThrottle` first and log without rclpy's throttle.
"""

from __future__ import annotations

import math

REPEAT_LOG_PERIOD_S = 1.0
"""Steady seconds between two lines of a repeated rejection or clamp warning in the nodes."""

DEADLINE_LOG_PERIOD_S = 10.0
"""Steady seconds between two console lines of a real-time loop's "not keeping up" warning (the
sim's, a driver's); its /diagnostics report warns for every window that misses, once a second."""


class LogThrottle:
    """At most one line per ``period_s`` seconds of the caller's clock (the first one passes)."""

    def __init__(self, period_s: float) -> None:
        if not period_s > 0.0 or not math.isfinite(period_s):
            raise ValueError(f'a log throttle period must be finite and > 0 s, got {period_s}')
        self.period_s = period_s
        self._last_s = -math.inf

    def ready(self, now_s: float) -> bool:
        """True, and marked as logged, when ``period_s`` has passed since the last line at
        ``now_s`` (s, a monotonic clock); else False."""
        if now_s - self._last_s < self.period_s:
            return False
        self._last_s = now_s
        return True


class DeadlineLog:
    """When a real-time loop logs the "not keeping up" warning of a report window
    (:meth:`harpy_msgs_py.tick_timing.TickTiming.report_window`): only for a window that began after
    the loop's first answered tick, and at most once per ``period_s`` of the caller's clock. The
    window in which the controllers' first answers arrive counts the ticks before them as late
    (every real-time start has a few); /diagnostics still warns for it."""

    def __init__(self, period_s: float = DEADLINE_LOG_PERIOD_S) -> None:
        self._throttle = LogThrottle(period_s)
        self._answered_before_window = False

    def ready(self, warning: str | None, answered: int, now_s: float) -> bool:
        """Call at every report with its warning (None: the window kept up) and the ticks answered
        since the start (:attr:`harpy_msgs_py.tick_timing.TickTiming.answered`); True when the
        warning is to be logged now (``now_s``: s, a monotonic clock)."""
        log = warning is not None and self._answered_before_window and self._throttle.ready(now_s)
        self._answered_before_window = answered > 0
        return log
