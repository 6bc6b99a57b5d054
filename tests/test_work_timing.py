"""WorkTiming: a node's callback time per tick, split into its named stages and the inputs.

Expectations are arithmetic on the seconds handed in: a mean per tick is the sum over the ticks
divided by their count, and what the named stages leave of the callback time is the inputs stage.
The wrapper's measurement is checked against a sleep, which lasts at least as long as asked.
"""

from __future__ import annotations

import time

import pytest

from harpy_msgs_py.synchronizer import StampSynchronizer, synchronized_callback
from harpy_msgs_py.work_timing import (ANSWER, CORE, FAMILY, INPUTS, TOTAL, WorkTiming,
                                       means_from_diagnostics, timed)


def test_means_are_microseconds_per_tick_and_inputs_is_what_the_stages_leave():
    timing = WorkTiming((CORE, ANSWER))
    # Three ticks: callbacks of 400, 500 and 600 us holding 200, 250, 300 us of core and 50 us of
    # answer each; a fourth callback (an input that completed nothing) of 30 us.
    for callback_us, core_us in ((400, 200), (500, 250), (600, 300)):
        timing.add_callback(callback_us * 1e-6)
        timing.add(CORE, core_us * 1e-6)
        timing.add(ANSWER, 50e-6)
        timing.tick()
    timing.add_callback(30e-6)
    means = timing.means_us()
    assert list(means) == [INPUTS, CORE, ANSWER, TOTAL]
    assert means[TOTAL] == pytest.approx((400 + 500 + 600 + 30) / 3)
    assert means[CORE] == pytest.approx(250.0)
    assert means[ANSWER] == pytest.approx(50.0)
    assert means[INPUTS] == pytest.approx(means[TOTAL] - 300.0)
    assert timing.diagnostic_values() == {f'{FAMILY} {stage}': round(us, 1) for stage, us in means.items()}


def test_no_tick_no_means_and_reset_forgets():
    timing = WorkTiming((CORE,))
    timing.add_callback(1e-3)
    assert timing.means_us() == {} and timing.diagnostic_values() == {}
    timing.tick()
    assert timing.means_us()[TOTAL] == pytest.approx(1000.0)
    timing.reset()
    assert timing.ticks == 0 and timing.means_us() == {}


def test_a_stage_timed_outside_the_callbacks_never_makes_inputs_negative():
    timing = WorkTiming((CORE,))
    timing.add(CORE, 2e-4)      # e.g. a command sent from a timer, which is not a timed callback
    timing.tick()
    assert timing.means_us() == {INPUTS: 0.0, CORE: pytest.approx(200.0), TOTAL: 0.0}


@pytest.mark.parametrize('stages', [(INPUTS,), (TOTAL, CORE), (CORE, CORE)])
def test_reserved_or_repeated_stage_names_are_refused(stages):
    with pytest.raises(ValueError, match='distinct'):
        WorkTiming(stages)


def test_the_wrapper_adds_each_call_even_one_that_raises():
    timing = WorkTiming(())
    seen = []

    def callback(message):
        seen.append(message)
        time.sleep(0.002)
        if message == 'bad':
            raise RuntimeError('refused')

    wrapped = timed(callback, timing)
    wrapped('good')
    with pytest.raises(RuntimeError):
        wrapped('bad')
    timed(lambda: callback('timer'), timing)()      # a timer's or a task's callback takes no message
    timing.tick()
    assert seen == ['good', 'bad', 'timer']
    assert timing.means_us()[TOTAL] >= 6000.0       # three sleeps of at least 2 ms


def test_a_synchronized_callback_with_timing_counts_its_calls_and_one_without_does_not_wrap():
    sync = StampSynchronizer(('a', 'b'), trigger='a')
    timing = WorkTiming(())

    class Sample:
        def __init__(self, stamp_ns):
            self.stamp_ns = stamp_ns

    def decode(stamp_ns):
        time.sleep(0.001)
        return Sample(stamp_ns)

    matches = []
    callback_a = synchronized_callback(sync, 'a', decode, matches.append, pytest.fail, timing=timing)
    callback_b = synchronized_callback(sync, 'b', decode, matches.append, pytest.fail, timing=timing)
    callback_b(7)
    callback_a(7)
    timing.tick()
    assert [match.stamp_ns for match in matches] == [7]
    assert timing.means_us()[TOTAL] >= 2000.0       # two decodes of at least 1 ms
    before = timing.means_us()
    untimed = synchronized_callback(sync, 'b', decode, matches.append, pytest.fail)
    untimed(8)                                      # without timing: nothing is added
    assert timing.means_us() == before


def test_means_are_read_back_from_diagnostic_values_and_malformed_ones_skipped():
    values = {f'{FAMILY} {CORE}': '250.5', f'{FAMILY} {TOTAL}': '400', f'{FAMILY} broken': 'n/a',
              'update_time_us': '3.0'}
    assert means_from_diagnostics(values) == {CORE: 250.5, TOTAL: 400.0}
