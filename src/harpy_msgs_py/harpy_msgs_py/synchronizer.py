"""Stamp pairing of several input streams into one computation per tick (no ROS).

A node that combines inputs (e.g. joint states, odometry, CoM estimate, footstep) offers every
validated sample with its stamp (int ns) to a :class:`StampSynchronizer`; when a computation is due,
:meth:`~StampSynchronizer.offer` returns a :class:`Match`: the tick's stamp, one sample per input
and whether time went back. One input is the ``trigger`` (the one whose ticks drive the
computation, e.g. joint states). ``required(name, stamp_ns)`` says whether an input is needed at a
tick (default: always); the trigger is required at every tick and ``required`` is never asked
about it. ``required`` must depend on its arguments only (e.g. footsteps planned at 100 Hz on a
500 Hz tick: required on the 10 ms grid), except when the caller knows an input has gone (e.g. its
publisher died): it may then stop requiring it and call :meth:`~StampSynchronizer.retry`, which
completes the oldest pending tick that is complete without it.

Rejected and discarded samples are counted in ``counters`` (a Counter) under
``'<input>.<reason>'``. In exact mode every sample offered is thus used in a match, still pending,
or counted under exactly one reason (:meth:`~StampSynchronizer.reset` forgets samples without
counting them); in latest mode a newest sample replaced by a newer one before any trigger used it
is not counted.

Mode ``'exact'`` (lockstep): a computation happens for stamp t once the trigger and every input
required at t have a sample stamped exactly t, in any arrival order; it happens on the offer that
completes the set.

- A sample is rejected as ``duplicate`` when its input already has a sample with that stamp pending,
  or when its stamp is that of the sample of this input used in the last match (for an input
  required at the last match: a second sample of the last match's stamp). The first one is kept.
- Otherwise it is stored as pending. Beyond ``max_pending`` pending samples of one input, its
  pending sample with the oldest stamp is discarded.
- In a match at t, an input not required at t gets the newest of: the sample it had in the last
  match and its pending samples stamped <= t (so its sample for t when that is pending); None when
  it has none (e.g. an optional input that never arrived). Then every pending sample stamped <= t,
  of every input, that the match did not use is discarded.
- Restart: a complete set older than the last match means time went back (a sim reset: stamps
  restart from 0). The match has ``restarted=True``; it is built as above except that the samples
  of the last match are forgotten first (so an input not required at t gets its newest pending
  sample stamped <= t, or None), and afterwards every other pending sample, newer ones too, is
  discarded (the old timeline's leftovers; in lockstep nothing newer than t exists yet on the new
  timeline). A sample older than the last match is thus stored, not rejected, because it may
  belong to a restart set; it is counted when it is discarded unused.
- A discarded sample is counted as ``out_of_order`` when its stamp was older than the last match
  when it arrived, else as ``dropped`` (unmatched: e.g. its tick never completed, or an older tick
  completed first; this is what the nodes counted as unmatched/unpaired dropped).
- A stamp equal to the last match's is never a restart: after a reset right after tick 0 the new
  tick 0 samples are duplicates and the caller's core carries on from its tick 0.

The restart rule relies on the order ROS gives one publisher's messages on one reliable topic: the
ticks of one timeline then complete in stamp order, so a complete set older than the last match
cannot be a late old tick. A sample of the old timeline from an input that had no sample in the
restart set, arriving after the restart, cannot be told from a new one.

Mode ``'latest'`` (realtime, hardware): each trigger sample computes at once with the newest sample
of each other input.

- A non-trigger sample older than its input's newest is rejected as ``out_of_order``, one with the
  same stamp as ``duplicate``; otherwise it becomes that input's newest (the first one is kept).
- A trigger sample with the stamp of the trigger's newest is a ``duplicate``. One older than it
  means time went back (the trigger's own topic cannot reorder): the newest samples of the other
  inputs stamped after it are forgotten, and the next match has ``restarted=True`` (when there was
  a match before).
- The trigger sample at t then computes, unless an input required at t has no sample (counted
  ``missing`` for that input) or its newest is stale: stamped before t - ``max_age_ns`` (counted
  ``stale`` for that input; None: no limit). Each such input is counted once per trigger sample;
  the trigger sample stays the newest. An input not required at t is passed as its newest sample,
  whatever its age, or None. A sample newer than the trigger is not stale (e.g. a faster IMU).
- ``max_pending`` is not used.

Counter keys: ``<input>.duplicate``, ``<input>.out_of_order``, ``<input>.dropped`` (exact),
``<input>.stale`` and ``<input>.missing`` (latest). ``matches`` and ``restarts`` count matches.
"""

from __future__ import annotations

from collections import Counter
from typing import Any, Callable, Iterable, Mapping, NamedTuple

from harpy_msgs_py.work_timing import WorkTiming, timed

MODES = ('exact', 'latest')

RequiredFn = Callable[[str, int], bool]


class Match(NamedTuple):
    """One computation: the tick's stamp, a sample (or None) per input, in input order, and whether
    time went back since the last match (the caller restarts its core)."""

    stamp_ns: int
    samples: dict[str, Any]
    restarted: bool


def _per_input(value: Any, inputs: tuple[str, ...], what: str) -> dict[str, Any]:
    if isinstance(value, Mapping):
        missing = [name for name in inputs if name not in value]
        unknown = [name for name in value if name not in inputs]
        if missing or unknown:
            raise ValueError(f'{what}: needs exactly the inputs {list(inputs)}, '
                             f'missing {missing}, unknown {unknown}')
        return dict(value)
    return {name: value for name in inputs}


class StampSynchronizer:
    """Pairs the samples of ``inputs`` by stamp (see the module docstring for the rules).

    ``mode`` is 'exact' or 'latest'; ``max_pending`` (exact: pending samples kept per input, >= 1)
    and ``max_age_ns`` (latest: staleness limit, ns, None = no limit) are one value for every input
    or a mapping with one value per input; ``required(name, stamp_ns)`` defaults to always True.
    """

    def __init__(self, inputs: Iterable[str], trigger: str, mode: str = 'exact',
                 max_pending: int | Mapping[str, int] = 50,
                 max_age_ns: int | None | Mapping[str, int | None] = None,
                 required: RequiredFn | None = None) -> None:
        self.inputs: tuple[str, ...] = tuple(inputs)
        if not self.inputs or len(set(self.inputs)) != len(self.inputs):
            raise ValueError(f'inputs must be distinct names, at least one, got {list(self.inputs)}')
        if trigger not in self.inputs:
            raise ValueError(f'trigger {trigger!r} is not one of the inputs {list(self.inputs)}')
        if mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {mode!r}')
        self.trigger = trigger
        self.mode = mode
        self._exact = mode == 'exact'
        self._others = tuple(name for name in self.inputs if name != trigger)
        self._max_pending = _per_input(max_pending, self.inputs, 'max_pending')
        for name, limit in self._max_pending.items():
            if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
                raise ValueError(f'max_pending of {name!r} must be an int >= 1, got {limit!r}')
        self._max_age = _per_input(max_age_ns, self.inputs, 'max_age_ns')
        for name, age in self._max_age.items():
            if age is not None and (isinstance(age, bool) or not isinstance(age, int) or age < 0):
                raise ValueError(f'max_age_ns of {name!r} must be None or an int >= 0, got {age!r}')
        self._required = required
        self.counters: Counter[str] = Counter()
        self._key = {reason: {name: f'{name}.{reason}' for name in self.inputs}
                     for reason in ('duplicate', 'out_of_order', 'dropped', 'stale', 'missing')}
        self.matches = 0
        """Matches returned."""
        self.restarts = 0
        """Matches returned with ``restarted=True``."""
        self.reset()

    def reset(self) -> None:
        """Forget every sample and the last match (counters are kept; forgotten samples are not
        counted). The next match is not a restart."""
        self._pending: dict[str, dict[int, Any]] = {name: {} for name in self.inputs}
        # The sample of each input in use: exact, the one of the last match; latest, the newest.
        self._used_stamp: dict[str, int | None] = {name: None for name in self.inputs}
        self._used: dict[str, Any] = {name: None for name in self.inputs}
        self._last: int | None = None
        self._went_back = False

    @property
    def last_stamp_ns(self) -> int | None:
        """Stamp of the last match (None before the first)."""
        return self._last

    def pending_counts(self) -> dict[str, int]:
        """Exact: samples waiting per input. Latest: 1 for each input with a newest sample, else 0."""
        if self._exact:
            return {name: len(pending) for name, pending in self._pending.items()}
        return {name: int(stamp is not None) for name, stamp in self._used_stamp.items()}

    def offer(self, name: str, stamp_ns: int, sample: Any) -> Match | None:
        """A validated sample of input ``name`` stamped ``stamp_ns``; the match it completes (exact)
        or triggers (latest), else None. An unknown ``name`` raises KeyError."""
        if self._exact:
            return self._offer_exact(name, stamp_ns, sample)
        return self._offer_latest(name, stamp_ns, sample)

    def retry(self) -> Match | None:
        """Exact mode: the match of the oldest pending trigger stamp that is complete under what
        ``required`` says now, else None (latest mode: always None)."""
        if not self._exact:
            return None
        required = self._required
        for stamp in sorted(self._pending[self.trigger]):
            if all(stamp in self._pending[other] or (required is not None and not required(other, stamp))
                   for other in self._others):
                return self._match_exact(stamp)
        return None

    # ------------------------------------------------------------------ exact

    def _discard(self, name: str, stamp: int, last: int | None) -> None:
        """Count a pending sample discarded unused; ``last`` is the last match before the discard
        (then 'older than it' is 'older than the last match when it arrived')."""
        reason = 'out_of_order' if last is not None and stamp < last else 'dropped'
        self.counters[self._key[reason][name]] += 1

    def _offer_exact(self, name: str, stamp: int, sample: Any) -> Match | None:
        pending = self._pending[name]
        if stamp in pending or stamp == self._used_stamp[name]:
            self.counters[self._key['duplicate'][name]] += 1
            return None
        pending[stamp] = sample
        if len(pending) > self._max_pending[name]:
            oldest = min(pending)
            del pending[oldest]
            self._discard(name, oldest, self._last)
        if stamp not in self._pending[self.trigger]:
            return None
        required = self._required
        for other in self._others:
            if stamp not in self._pending[other] and (required is None or required(other, stamp)):
                return None
        return self._match_exact(stamp)

    def _match_exact(self, stamp: int) -> Match:
        last = self._last
        restarted = last is not None and stamp < last
        used_stamp, used = self._used_stamp, self._used
        if restarted:
            for name in self.inputs:
                used_stamp[name] = None
                used[name] = None
        required = self._required
        trigger = self.trigger
        samples: dict[str, Any] = {}
        for name in self.inputs:
            pending = self._pending[name]
            if name == trigger or required is None or required(name, stamp):
                used_stamp[name] = stamp
                used[name] = pending.pop(stamp)
            elif pending:
                best = None
                for candidate in pending:
                    if candidate <= stamp and (best is None or candidate > best):
                        best = candidate
                current = used_stamp[name]
                if best is not None and (current is None or best > current):
                    used_stamp[name] = best
                    used[name] = pending.pop(best)
            samples[name] = used[name]
            if pending:
                leftovers = list(pending) if restarted else [key for key in pending if key <= stamp]
                for key in leftovers:
                    del pending[key]
                    self._discard(name, key, last)
        self._last = stamp
        self.matches += 1
        if restarted:
            self.restarts += 1
        return Match(stamp, samples, restarted)

    # ------------------------------------------------------------------ latest

    def _offer_latest(self, name: str, stamp: int, sample: Any) -> Match | None:
        used_stamp = self._used_stamp
        newest = used_stamp[name]
        if name != self.trigger:
            if newest is not None and stamp <= newest:
                reason = 'duplicate' if stamp == newest else 'out_of_order'
                self.counters[self._key[reason][name]] += 1
                return None
            used_stamp[name] = stamp
            self._used[name] = sample
            return None
        used = self._used
        if newest is not None:
            if stamp == newest:
                self.counters[self._key['duplicate'][name]] += 1
                return None
            if stamp < newest:   # time went back: forget what belongs to the old timeline
                for other in self._others:
                    other_stamp = used_stamp[other]
                    if other_stamp is not None and other_stamp > stamp:
                        used_stamp[other] = None
                        used[other] = None
                if self._last is not None:
                    self._went_back = True
        used_stamp[name] = stamp
        used[name] = sample
        required = self._required
        ready = True
        for other in self._others:
            if required is not None and not required(other, stamp):
                continue
            other_stamp = used_stamp[other]
            if other_stamp is None:
                self.counters[self._key['missing'][other]] += 1
                ready = False
            else:
                age = self._max_age[other]
                if age is not None and other_stamp < stamp - age:
                    self.counters[self._key['stale'][other]] += 1
                    ready = False
        if not ready:
            return None
        restarted = self._went_back
        self._went_back = False
        self._last = stamp
        self.matches += 1
        if restarted:
            self.restarts += 1
        return Match(stamp, dict(used), restarted)


def synchronized_callback(sync: StampSynchronizer, name: str, decode: Callable[[Any], Any],
                          on_match: Callable[[Match], None],
                          reject: Callable[[ValueError], None],
                          on_repeat: Callable[[], None] | None = None,
                          on_unmatched: Callable[[Any], None] | None = None,
                          timing: WorkTiming | None = None) -> Callable[[Any], None]:
    """A subscription callback for input ``name`` of ``sync``: ``decode`` the message into a sample
    with a ``stamp_ns``, offer it, and call ``on_match`` when that completes (or triggers) a
    computation. A message ``decode`` refuses (``ValueError``, e.g. convert's MessageValidationError)
    goes to ``reject`` and is not offered. ``on_repeat`` (exact mode) is called when a trigger sample
    repeats the stamp of the last match: the publisher sent that tick again because the answer did
    not arrive (a lockstep sim does so at start-up), and the node sends its answer again.
    ``on_unmatched`` (optional) receives any other offered sample that completed no computation.
    ``timing`` (optional) gets the wall time of every call (:meth:`WorkTiming.add_callback`)."""
    offer = sync.offer
    repeats = on_repeat is not None and sync.mode == 'exact' and name == sync.trigger

    def callback(message: Any) -> None:
        try:
            sample = decode(message)
        except ValueError as error:
            reject(error)
            return
        match = offer(name, sample.stamp_ns, sample)
        if match is not None:
            on_match(match)
        elif repeats and sample.stamp_ns == sync.last_stamp_ns:
            on_repeat()
        elif on_unmatched is not None:
            on_unmatched(sample)

    return callback if timing is None else timed(callback, timing)
