"""Observation is not control: rate-gated, deadline-aware publishing after a tick's write (no ROS).

ros2_control's ``RealtimePublisher::try_publish`` never blocks the loop: when the publishing side is
busy the message is skipped. Here a topic's :class:`TryPublish` decides, after the tick's command is
written:

- the rate: a topic goes out on the first tick of each period of its rate, on the tick's stamp
  (:class:`harpy_msgs_py.rates.RateGate`; a rate at or above the control rate sends every tick);
- the deadline: the publish is skipped, and counted in :attr:`TryPublish.skipped`, when its expected
  cost would end it after the tick's deadline (``now + cost > deadline``). The expected cost is the
  longest of its recent publishes (it rises at once to a slower one and decays by
  :data:`COST_DECAY` per publish towards faster ones, and by the same factor at each skip, so that
  one slow publish makes the next ones careful without silencing the topic). After
  :data:`MAX_SKIPS_IN_A_ROW` skips the next one goes out anyway (counted in :attr:`TryPublish.forced`).
  In lockstep the deadline is infinite: nothing is skipped and no message is lost.
"""

from __future__ import annotations

import math
import time
from typing import Callable

from harpy_msgs_py.rates import RateGate

MAX_SKIPS_IN_A_ROW = 10
"""After this many skips in a row the next publish goes out whatever the deadline: a loop that stays
behind its deadlines (a slow machine) still shows tools, bags and /clock where it is, at a tenth
of the topic's rate at least."""
COST_DECAY = 0.95
"""Per publish, the expected cost moves this close to a faster measured one (0.95: about 20 publishes)."""
NO_DEADLINE = math.inf


class TryPublish:
    """One observation topic's gate (see the module docstring); ``rate_hz`` > 0."""

    def __init__(self, rate_hz: float) -> None:
        self.gate = RateGate(rate_hz)
        self.cost_s = 0.0
        """Expected wall time of one publish, s."""
        self.sent = 0
        self.skipped = 0
        self.forced = 0
        """Publishes sent past the deadline after :data:`MAX_SKIPS_IN_A_ROW` skips."""
        self._skips_in_a_row = 0

    def due(self, stamp_ns: int) -> bool:
        """Whether the tick at ``stamp_ns`` is one this topic's rate sends (takes the period)."""
        return self.gate.take(stamp_ns)

    def fits(self, now_s: float, deadline_s: float) -> bool:
        """Whether a publish started at ``now_s`` is expected to end by ``deadline_s`` (perf_counter s)."""
        return now_s + self.cost_s <= deadline_s

    def publish(self, send: Callable[[], None], deadline_s: float = NO_DEADLINE) -> bool:
        """Call ``send`` unless it would end after ``deadline_s`` (then count a skip). True when sent."""
        start = time.perf_counter()
        if not self.fits(start, deadline_s):
            if self._skips_in_a_row < MAX_SKIPS_IN_A_ROW:
                self._skips_in_a_row += 1
                self.skipped += 1
                self.cost_s *= COST_DECAY     # so that one slow publish does not silence the topic
                return False
            self.forced += 1
        send()
        self.record_cost(time.perf_counter() - start)
        self.sent += 1
        self._skips_in_a_row = 0
        return True

    def record_cost(self, seconds: float) -> None:
        """Take one measured publish time into the expected cost."""
        self.cost_s = seconds if seconds > self.cost_s else COST_DECAY * self.cost_s + (1 - COST_DECAY) * seconds
