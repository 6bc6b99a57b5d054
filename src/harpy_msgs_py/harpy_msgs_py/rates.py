"""Decimation of a stamped stream to a lower rate, decided on the stamps alone (no ROS, no clock).

The stack runs its parts at the rates their work needs: estimator and leg controller at the control
rate (every sensor tick), the footstep planner at ``gait.footstep_rate_hz``, tool-only outputs at a
tool rate. A :class:`RateGate` decides from the stamps which ticks pass: a stamp passes when it lies
in a later period bucket (``stamp // period``) than the last stamp that passed, or in an earlier
one (time went back: a sim reset). Two nodes that see the same stamps therefore agree on which
ticks pass, without talking to each other; that is how the lockstep leg controller knows on which
ticks to wait for a footstep. On a 500 Hz tick grid from t = 0, a 100 Hz gate passes
t = 0, 10, 20, ... ms.
"""

from __future__ import annotations

DEFAULT_TOOL_RATE_HZ = 100.0
"""Default rate of the tool-only outputs (ground truth, contacts, capture point, control effort), Hz:
what viewers and plots need, a fifth of the control rate."""


def period_ns(rate_hz: float) -> int:
    """Period of ``rate_hz`` (> 0) in integer nanoseconds."""
    if not rate_hz > 0.0:
        raise ValueError(f'a rate must be > 0 Hz, got {rate_hz}')
    return max(1, round(1e9 / rate_hz))


class RateGate:
    """Lets at most one stamp per period bucket through (see the module docstring)."""

    def __init__(self, rate_hz: float) -> None:
        self.period_ns = period_ns(rate_hz)
        self._last_bucket: int | None = None

    def due(self, stamp_ns: int) -> bool:
        """True when ``stamp_ns`` would pass (a query: nothing is marked)."""
        return self._last_bucket is None or stamp_ns // self.period_ns != self._last_bucket

    def take(self, stamp_ns: int) -> bool:
        """True, and marked as passed, when ``stamp_ns`` is due."""
        if not self.due(stamp_ns):
            return False
        self._last_bucket = stamp_ns // self.period_ns
        return True

    def reset(self) -> None:
        """Forget the last stamp: the next one passes."""
        self._last_bucket = None
