"""Control-loop timing as hardware sees it: command latency, late ticks, overruns (no ROS).

The loop of tick k: the sensors of tick k are published (:meth:`TickTiming.sensors_published`), the
controllers answer with a command for tick k (:meth:`TickTiming.command_received`), and one period
later the world (or the hardware) steps from tick k to k + 1 with the latest command
(:meth:`TickTiming.tick_stepped`). All times are wall (steady clock) ns; ticks are int indices.

- Latency of tick k: wall time from publishing its sensors to receiving the first command
  answering it. A further answer to tick k, and an answer to a tick not among the last
  ``ring_size`` published (never published, or evicted), is ignored and counted in
  ``answers_ignored``. Publishing tick k again (e.g. after a sim reset) starts its measurement
  afresh. A negative latency (clocks mixed up) counts as 0.
- Late tick: "a tick stepped with a command older than the previous tick". Stepping from k to k + 1
  makes tick k the previous tick, so the step is on time exactly when the command in use answers
  tick k (the sensors published just before this step); it is late when there is no command yet,
  when the command answers an older tick (the chain did not answer within the period), and when it
  answers a newer one (it cannot answer sensors not yet published: it comes from another
  timeline, e.g. before a reset).
- Overruns: :meth:`TickTiming.overrun` counts each time the loop fell behind the wall clock.
- Percentiles are nearest-rank (the smallest latency with at least p % of the latencies at or
  below it) from a fixed histogram: bins of ``bin_width_ns`` (10 us) up to ``max_latency_ns``
  (100 ms), bin b holding latencies in (b w, (b + 1) w] (bin 0 also holds 0), plus an overflow bin.
  The value reported is the upper edge of the percentile's bin capped at the largest latency seen,
  so it is never below the true value and less than one bin width above it; in the overflow bin it
  is the largest latency seen. The maximum itself is exact.

Figures (:class:`TimingFigures`) cover the whole run and a window: the time since the last
``figures(reset_window=True)`` (or since construction), for periodic /diagnostics. Answers are
counted in the window they arrive in, so a window's ``answered_fraction`` is capped at 1.
Memory is constant: the histograms and a ring of the publish times of the last ``ring_size`` ticks.

Deadlines (:class:`DeadlineLimits`, :func:`missed_limits`): a loop keeps up when at most a fraction
of its ticks are late and the command latency p99 stays below a limit (by default the real-time
targets of the bench, 0.5 % and 2 ms); a node reports a window that misses them as a warning.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

AS_DICT_KEYS = ('command_latency_p50_ms', 'command_latency_p99_ms', 'late_tick_fraction',
                'overruns', 'ticks')
"""The keys of :meth:`TickTiming.as_dict`."""

_GROUP = 100
"""Histogram bins per group (see ``_Tally.groups``)."""


@dataclass(frozen=True)
class TimingFigures:
    """Loop timing over a run or a window; fractions and latencies are None without data."""

    ticks: int
    """Steps counted (:meth:`TickTiming.tick_stepped` calls)."""
    late_ticks: int
    late_tick_fraction: float | None
    published: int
    """Sensor ticks published."""
    answered: int
    """Ticks whose latency was recorded (first answers)."""
    answered_fraction: float | None
    """answered / published (capped at 1)."""
    answers_ignored: int
    command_latency_p50_ms: float | None
    command_latency_p99_ms: float | None
    command_latency_max_ms: float | None
    overruns: int


@dataclass(frozen=True)
class DeadlineLimits:
    """What a real-time loop must keep within to keep up (defaults: the bench's real-time targets)."""

    late_tick_fraction: float = 0.005
    """Late ticks over ticks stepped, at most."""
    command_latency_p99_ms: float = 2.0
    """99th percentile of the command latency, ms, at most."""


def missed_limits(late_tick_fraction: float | None, command_latency_p99_ms: float | None,
                  limits: DeadlineLimits) -> list[str]:
    """The limits a loop's figures miss, each as a short phrase with the figure and its limit; a
    figure of None (no ticks, no answers) misses nothing."""
    missed = []
    if late_tick_fraction is not None and late_tick_fraction > limits.late_tick_fraction:
        missed.append(f'{100 * late_tick_fraction:.1f} % of the ticks late '
                      f'(limit {100 * limits.late_tick_fraction:g} %)')
    if command_latency_p99_ms is not None and command_latency_p99_ms > limits.command_latency_p99_ms:
        missed.append(f'command latency p99 {command_latency_p99_ms:.2f} ms '
                      f'(limit {limits.command_latency_p99_ms:g} ms)')
    return missed


def deadline_limits(late_tick_limit: float, latency_p99_limit_ms: float,
                    tick_wall_period_ms: float) -> DeadlineLimits:
    """The limits of a loop from its ``late_tick_limit`` and ``latency_p99_limit_ms`` parameters:
    a latency limit of 0 means one tick of wall time (``tick_wall_period_ms``): an answer later than
    that comes after the next tick has begun."""
    return DeadlineLimits(late_tick_limit, latency_p99_limit_ms or tick_wall_period_ms)


class RunAndWindow(NamedTuple):
    """:meth:`TickTiming.figures`: the whole run and the window since the last reset of it."""

    run: TimingFigures
    window: TimingFigures


class _Tally:
    """Counts and latency histogram of one span (the run or the window)."""

    __slots__ = ('ticks', 'late', 'published', 'answered', 'ignored', 'overruns', 'histogram',
                 'groups', 'max_ns')

    def __init__(self, bins: int) -> None:
        self.ticks = self.late = self.published = self.answered = self.ignored = self.overruns = 0
        self.histogram = [0] * (bins + 1)   # the last one is the overflow bin
        # Counts per group of _GROUP consecutive bins, so a percentile scans at most
        # len(groups) + _GROUP entries instead of every bin.
        self.groups = [0] * (bins // _GROUP + 1)
        self.max_ns: int | None = None

    def record(self, index: int, latency_ns: int) -> None:
        self.answered += 1
        self.histogram[index] += 1
        self.groups[index // _GROUP] += 1
        if self.max_ns is None or latency_ns > self.max_ns:
            self.max_ns = latency_ns

    def percentile_ns(self, percent: int, bin_width_ns: int) -> int | None:
        count = self.answered
        if count == 0:
            return None
        rank = max(1, (count * percent + 99) // 100)   # ceil(count * percent / 100)
        seen = 0
        for group, in_group in enumerate(self.groups):
            if seen + in_group >= rank:
                break
            seen += in_group
        for index in range(group * _GROUP, len(self.histogram)):
            seen += self.histogram[index]
            if seen >= rank:
                break
        if index == len(self.histogram) - 1:     # the overflow bin
            return self.max_ns
        return min((index + 1) * bin_width_ns, self.max_ns)

    def figures(self, bin_width_ns: int) -> TimingFigures:
        p50 = self.percentile_ns(50, bin_width_ns)
        p99 = self.percentile_ns(99, bin_width_ns)
        return TimingFigures(
            ticks=self.ticks, late_ticks=self.late,
            late_tick_fraction=self.late / self.ticks if self.ticks else None,
            published=self.published, answered=self.answered,
            answered_fraction=min(1.0, self.answered / self.published) if self.published else None,
            answers_ignored=self.ignored,
            command_latency_p50_ms=None if p50 is None else p50 / 1e6,
            command_latency_p99_ms=None if p99 is None else p99 / 1e6,
            command_latency_max_ms=None if self.max_ns is None else self.max_ns / 1e6,
            overruns=self.overruns)


class TickTiming:
    """Command latency, late ticks and overruns of a control loop (see the module docstring)."""

    def __init__(self, ring_size: int = 1024, bin_width_ns: int = 10_000,
                 max_latency_ns: int = 100_000_000) -> None:
        for name, value in (('ring_size', ring_size), ('bin_width_ns', bin_width_ns),
                            ('max_latency_ns', max_latency_ns)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f'{name} must be an int >= 1, got {value!r}')
        if max_latency_ns % bin_width_ns:
            raise ValueError(f'max_latency_ns ({max_latency_ns}) must be a multiple of bin_width_ns '
                             f'({bin_width_ns})')
        self.ring_size = ring_size
        self.bin_width_ns = bin_width_ns
        self.max_latency_ns = max_latency_ns
        self._bins = max_latency_ns // bin_width_ns
        self._ring_tick: list[int | None] = [None] * ring_size
        self._ring_wall: list[int] = [0] * ring_size
        self._ring_answered: list[bool] = [False] * ring_size
        self._run = _Tally(self._bins)
        self._window = _Tally(self._bins)

    def sensors_published(self, tick_index: int, wall_ns: int) -> None:
        """The sensors of tick ``tick_index`` were sent at wall time ``wall_ns``."""
        slot = tick_index % self.ring_size
        self._ring_tick[slot] = tick_index
        self._ring_wall[slot] = wall_ns
        self._ring_answered[slot] = False
        self._run.published += 1
        self._window.published += 1

    def command_received(self, tick_index_answered: int, wall_ns: int) -> int | None:
        """A command answering tick ``tick_index_answered`` arrived at wall time ``wall_ns``.
        Returns the latency recorded, ns, or None when the answer is ignored."""
        slot = tick_index_answered % self.ring_size
        if self._ring_tick[slot] != tick_index_answered or self._ring_answered[slot]:
            self._run.ignored += 1
            self._window.ignored += 1
            return None
        self._ring_answered[slot] = True
        latency = max(0, wall_ns - self._ring_wall[slot])
        index = self._bins if latency > self.max_latency_ns else max(0, latency - 1) // self.bin_width_ns
        self._run.record(index, latency)
        self._window.record(index, latency)
        return latency

    def tick_stepped(self, tick_index: int, command_tick: int | None) -> bool:
        """The world stepped from tick ``tick_index`` to the next with the latest command, which
        answers tick ``command_tick`` (None: no command yet). Returns True when the step is late."""
        late = command_tick != tick_index
        for tally in (self._run, self._window):
            tally.ticks += 1
            tally.late += late
        return late

    @property
    def answered(self) -> int:
        """Ticks answered since construction (each tick's first command counted once)."""
        return self._run.answered

    def overrun(self) -> None:
        """The loop fell behind the wall clock once."""
        self._run.overruns += 1
        self._window.overruns += 1

    def figures(self, reset_window: bool = False) -> RunAndWindow:
        """The whole run's figures and the window's; ``reset_window`` starts a new window."""
        result = RunAndWindow(self._run.figures(self.bin_width_ns),
                              self._window.figures(self.bin_width_ns))
        if reset_window:
            self._window = _Tally(self._bins)
        return result

    def report_window(self, limits: DeadlineLimits) -> tuple[dict[str, float | None], str | None]:
        """The window since the previous report as /diagnostics values (``window_late_tick_fraction``,
        ``window_command_latency_p99_ms``, and ``limits`` as ``late_tick_limit`` and
        ``latency_p99_limit_ms``) and, when it misses ``limits``, the problem to warn with (else
        None); starts a new window."""
        window = self._window.figures(self.bin_width_ns)
        self._window = _Tally(self._bins)
        values = {'window_late_tick_fraction': window.late_tick_fraction,
                  'window_command_latency_p99_ms': window.command_latency_p99_ms,
                  'late_tick_limit': limits.late_tick_fraction,
                  'latency_p99_limit_ms': limits.command_latency_p99_ms}
        missed = missed_limits(window.late_tick_fraction, window.command_latency_p99_ms, limits)
        return values, ('not keeping up since the last report: ' + ', '.join(missed)) if missed else None

    def as_dict(self) -> dict[str, float | int | None]:
        """The whole run's headline figures, keys :data:`AS_DICT_KEYS`."""
        run = self._run.figures(self.bin_width_ns)
        return {key: getattr(run, key) for key in AS_DICT_KEYS}
