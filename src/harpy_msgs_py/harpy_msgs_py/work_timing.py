"""Where a node's time goes: the mean wall time per tick of each stage of its work (no ROS).

A node adds the wall time of every callback it runs for the control loop
(:meth:`WorkTiming.add_callback`) and, inside those callbacks, the time of the stages it names
(:meth:`WorkTiming.add`, e.g. ``core`` for the algorithm and ``answer`` for encoding and publishing
its output). What the named stages leave of the callback time is the stage ``inputs``: taking,
decoding, validating and pairing the messages, and the callbacks that only store an input.
:meth:`WorkTiming.tick` counts one tick of work done (one answer sent).

The means are microseconds per tick since the start (or :meth:`WorkTiming.reset`): on /diagnostics
each stage is ``time_per_tick_us <stage>``, with ``time_per_tick_us total`` for the whole callback
time. They are wall time, so on a loaded machine they include the time the node waited for a CPU
inside its callbacks; the process's CPU time (``harpy run``'s 'cpu per tick') also holds its DDS
threads and the executor's own work between callbacks.
"""

from __future__ import annotations

from time import perf_counter
from typing import Any, Callable, Mapping, Sequence

FAMILY = 'time_per_tick_us'
"""Diagnostic key family of the means: ``time_per_tick_us <stage>``."""
INPUTS = 'inputs'
TOTAL = 'total'
CORE = 'core'
"""The node's algorithm (estimator update, leg controller update)."""
ANSWER = 'answer'
"""Encoding and publishing what answers the tick."""
PHYSICS = 'physics'
"""The simulation's step."""
SENSORS = 'sensors'
"""Reading, encoding and publishing the sensors (and the tool outputs) of a tick."""


class WorkTiming:
    """Accumulates a node's callback time and its named stages (seconds) over ticks."""

    def __init__(self, stages: Sequence[str]) -> None:
        if INPUTS in stages or TOTAL in stages or len(set(stages)) != len(stages):
            raise ValueError(f'stages must be distinct and other than {INPUTS!r} and {TOTAL!r}, got '
                             f'{list(stages)}')
        self.stages: tuple[str, ...] = tuple(stages)
        self.reset()

    def reset(self) -> None:
        """Forget everything measured so far."""
        self.ticks = 0
        self._callbacks_s = 0.0
        self._stage_s = dict.fromkeys(self.stages, 0.0)

    def add_callback(self, seconds: float) -> None:
        """A whole callback took ``seconds`` of wall time (named stages inside it included)."""
        self._callbacks_s += seconds

    def add(self, stage: str, seconds: float) -> None:
        """Stage ``stage`` (one of :attr:`stages`) took ``seconds`` inside a callback."""
        self._stage_s[stage] += seconds

    def tick(self) -> None:
        """One tick of work done."""
        self.ticks += 1

    def means_us(self) -> dict[str, float]:
        """Microseconds per tick of ``inputs``, each named stage and ``total`` (empty before the
        first tick). ``inputs`` is never below 0 (a stage timed outside the callbacks)."""
        if not self.ticks:
            return {}
        scale = 1e6 / self.ticks
        named = {stage: seconds * scale for stage, seconds in self._stage_s.items()}
        total = self._callbacks_s * scale
        return {INPUTS: max(total - sum(named.values()), 0.0), **named, TOTAL: total}

    def diagnostic_values(self) -> dict[str, float]:
        """:meth:`means_us` as /diagnostics key-values ``time_per_tick_us <stage>``."""
        return {f'{FAMILY} {stage}': round(us, 1) for stage, us in self.means_us().items()}


def timed(callback: Callable[..., None], timing: WorkTiming) -> Callable[..., None]:
    """``callback`` (of a subscription, a timer or an executor task) adding the wall time of each
    call to ``timing``."""
    add_callback = timing.add_callback

    def timed_callback(*args: Any) -> None:
        start = perf_counter()
        try:
            callback(*args)
        finally:
            add_callback(perf_counter() - start)
    return timed_callback


def means_from_diagnostics(values: Mapping[str, object]) -> dict[str, float]:
    """The ``time_per_tick_us`` means in one node's /diagnostics key-values, by stage."""
    prefix = f'{FAMILY} '
    means = {}
    for key, value in values.items():
        if key.startswith(prefix):
            try:
                means[key[len(prefix):]] = float(value)
            except (TypeError, ValueError):
                continue
    return means
