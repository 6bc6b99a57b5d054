"""TickTiming: command latency, late ticks and overruns from constructed timelines (no ROS).

Every expectation follows from the rules in the module docstring of harpy_msgs_py.tick_timing."""

import pytest

from harpy_msgs_py.tick_timing import (AS_DICT_KEYS, DeadlineLimits, TickTiming, TimingFigures, deadline_limits,
                                     missed_limits)

US = 1_000
MS = 1_000_000
PERIOD = 2 * MS                       # 500 Hz


def answer_each(timing, latencies_ns, first_tick=0):
    """Publish ticks one period apart and answer tick k after latencies_ns[k - first_tick]."""
    for offset, latency in enumerate(latencies_ns):
        tick = first_tick + offset
        timing.sensors_published(tick, tick * PERIOD)
        assert timing.command_received(tick, tick * PERIOD + latency) == max(0, latency)


def run_figures(timing) -> TimingFigures:
    return timing.figures().run


# ------------------------------------------------------------------------------ latency percentiles

def test_latencies_on_bin_edges_give_exact_nearest_rank_percentiles():
    timing = TickTiming()
    answer_each(timing, [k * 100 * US for k in range(1, 11)])      # 0.1, 0.2, ..., 1.0 ms
    run = run_figures(timing)
    assert run.command_latency_p50_ms == 0.5      # rank ceil(0.5 * 10) = 5
    assert run.command_latency_p99_ms == 1.0      # rank ceil(0.99 * 10) = 10
    assert run.command_latency_max_ms == 1.0
    assert run.published == 10 and run.answered == 10 and run.answered_fraction == 1.0


def test_percentiles_are_rounded_up_to_the_bin_edge_never_below():
    timing = TickTiming()
    answer_each(timing, [k * 10 * US + 3 * US for k in range(1, 101)])   # 13, 23, ..., 1003 us
    run = run_figures(timing)
    assert run.command_latency_p50_ms == pytest.approx(0.510)   # true 503 us, bin (500, 510] us
    assert run.command_latency_p99_ms == pytest.approx(1.000)   # true 993 us, bin (990, 1000] us
    assert run.command_latency_max_ms == pytest.approx(1.003)   # exact


def test_percentiles_are_capped_at_the_largest_latency():
    timing = TickTiming()
    answer_each(timing, [95 * US, 91 * US])
    run = run_figures(timing)
    assert run.command_latency_p50_ms == pytest.approx(0.095)   # bin (90, 100] us, max 95 us
    assert run.command_latency_p99_ms == pytest.approx(0.095)


def test_p99_is_the_nearest_rank():
    timing = TickTiming()
    answer_each(timing, [200 * US] * 990 + [5 * MS] * 10)
    assert run_figures(timing).command_latency_p99_ms == pytest.approx(0.2)   # rank 990 is 200 us
    timing = TickTiming()
    answer_each(timing, [200 * US] * 989 + [5 * MS] * 11)
    assert run_figures(timing).command_latency_p99_ms == pytest.approx(5.0)   # rank 990 is 5 ms


def test_zero_and_negative_latencies_count_as_zero():
    timing = TickTiming()
    timing.sensors_published(0, 10 * MS)
    assert timing.command_received(0, 10 * MS - 5) == 0
    timing.sensors_published(1, 12 * MS)
    assert timing.command_received(1, 12 * MS) == 0
    run = run_figures(timing)
    assert run.command_latency_p50_ms == 0.0 and run.command_latency_max_ms == 0.0


def test_overflow_bin_beyond_max_latency():
    timing = TickTiming()
    answer_each(timing, [1 * MS] * 99 + [250 * MS])
    run = run_figures(timing)
    assert run.command_latency_p99_ms == pytest.approx(1.0)     # rank 99 is in a regular bin
    assert run.command_latency_max_ms == pytest.approx(250.0)
    timing = TickTiming()
    answer_each(timing, [1 * MS] * 98 + [150 * MS, 250 * MS])
    run = run_figures(timing)
    assert run.command_latency_p99_ms == pytest.approx(250.0)   # in the overflow bin: the maximum
    assert run.command_latency_p50_ms == pytest.approx(1.0)
    timing = TickTiming()
    answer_each(timing, [100 * MS])                             # exactly the limit: the last bin
    assert run_figures(timing).command_latency_p50_ms == pytest.approx(100.0)


def test_bin_width_and_range_are_configurable():
    timing = TickTiming(bin_width_ns=100 * US, max_latency_ns=1 * MS)
    answer_each(timing, [150 * US, 250 * US, 3 * MS])
    run = run_figures(timing)
    assert run.command_latency_p50_ms == pytest.approx(0.3)     # 250 us in (200, 300] us
    assert run.command_latency_p99_ms == pytest.approx(3.0)     # overflow above 1 ms


def test_percentiles_across_histogram_group_boundaries():
    # 1.00 ms is the last bin of the first 100 bins, 1.01 ms the first of the next 100.
    timing = TickTiming()
    answer_each(timing, [1 * MS, 1 * MS + 10 * US, 1 * MS + 10 * US, 99 * MS + 995 * US])
    run = run_figures(timing)
    assert run.command_latency_p50_ms == pytest.approx(1.01)    # rank 2
    assert run.command_latency_p99_ms == pytest.approx(99.995)  # rank 4: bin (99.99, 100] ms, capped
    timing = TickTiming(bin_width_ns=100 * US, max_latency_ns=15 * MS)   # 150 bins
    answer_each(timing, [9_950 * US, 10_050 * US, 14_950 * US, 20 * MS])
    run = run_figures(timing)
    assert run.command_latency_p50_ms == pytest.approx(10.1)    # rank 2, 10.05 ms: bin 100 (10.0, 10.1]
    assert run.command_latency_p99_ms == pytest.approx(20.0)    # overflow: the maximum


# ------------------------------------------------------------------------------ which answers count

def test_only_the_first_answer_per_tick_counts():
    timing = TickTiming()
    timing.sensors_published(7, 0)
    assert timing.command_received(7, 300 * US) == 300 * US
    assert timing.command_received(7, 100 * US) is None
    run = run_figures(timing)
    assert run.answered == 1 and run.answers_ignored == 1 and run.command_latency_max_ms == 0.3


def test_answers_to_ticks_never_published_are_ignored():
    timing = TickTiming()
    assert timing.command_received(3, 0) is None
    timing.sensors_published(1, 0)
    assert timing.command_received(1025, 1 * MS) is None        # same ring slot, other tick
    run = run_figures(timing)
    assert run.answered == 0 and run.answers_ignored == 2 and run.command_latency_p50_ms is None


def test_ring_buffer_wrap_keeps_only_the_last_ring_size_ticks():
    timing = TickTiming(ring_size=4)
    for tick in range(6):
        timing.sensors_published(tick, tick * PERIOD)
    assert timing.command_received(0, 20 * MS) is None          # evicted by tick 4
    assert timing.command_received(1, 20 * MS) is None          # evicted by tick 5
    assert timing.command_received(2, 20 * MS) == 16 * MS
    assert timing.command_received(5, 11 * MS) == 1 * MS
    run = run_figures(timing)
    assert run.published == 6 and run.answered == 2 and run.answers_ignored == 2
    assert run.answered_fraction == pytest.approx(2 / 6)


def test_publishing_a_tick_again_starts_its_measurement_afresh():
    # A sim reset publishes tick 0 again: it can be answered again, from its new publish time.
    timing = TickTiming()
    timing.sensors_published(0, 0)
    timing.command_received(0, 1 * MS)
    timing.sensors_published(0, 50 * MS)
    assert timing.command_received(0, 50 * MS + 300 * US) == 300 * US
    assert run_figures(timing).answered == 2


def test_memory_stays_constant_over_a_long_run():
    timing = TickTiming(ring_size=256)
    ring, bins = len(timing._ring_tick), len(timing._run.histogram)
    for tick in range(100_000):                                 # 200 s at 500 Hz
        timing.sensors_published(tick, tick * PERIOD)
        timing.command_received(tick, tick * PERIOD + (300 + 5 * (tick % 7)) * US)
        timing.tick_stepped(tick, tick)
    assert (len(timing._ring_tick), len(timing._run.histogram)) == (ring, bins)
    run = run_figures(timing)
    assert run.answered == 100_000 and run.late_ticks == 0
    # 300, 305, ..., 330 us, 1/7 each: rank 50000 is 315 us, reported as its bin edge 320 us.
    assert run.command_latency_p50_ms == pytest.approx(0.32)
    assert run.command_latency_max_ms == pytest.approx(0.33)


# ------------------------------------------------------------------------------ late ticks

def test_a_step_is_on_time_only_with_the_command_answering_the_tick_just_published():
    timing = TickTiming()
    assert timing.tick_stepped(5, 5) is False       # answers the sensors published before this step
    assert timing.tick_stepped(5, 4) is True        # the previous tick's command: late
    assert timing.tick_stepped(5, None) is True     # no command yet
    assert timing.tick_stepped(5, 9) is True        # not an answer to this tick (another timeline)
    run = run_figures(timing)
    assert run.ticks == 4 and run.late_ticks == 3 and run.late_tick_fraction == 0.75


def test_late_ticks_of_a_constructed_realtime_timeline():
    # Tick k is published at k * 2 ms and stepped at (k + 1) * 2 ms with the newest command
    # received. Answers: tick 0 at 0.5 ms, tick 1 at 2.9 ms, tick 2 late at 6.4 ms (after its step
    # at 6 ms), tick 3 at 6.6 ms, tick 4 never, tick 5 at 11.2 ms.
    timing = TickTiming()
    events = [('publish', 0, 0), ('answer', 0, 0.5), ('publish', 1, 2.0), ('step', 0, 2.0),
              ('answer', 1, 2.9), ('publish', 2, 4.0), ('step', 1, 4.0), ('publish', 3, 6.0),
              ('step', 2, 6.0), ('answer', 2, 6.4), ('answer', 3, 6.6), ('publish', 4, 8.0),
              ('step', 3, 8.0), ('publish', 5, 10.0), ('step', 4, 10.0), ('answer', 5, 11.2),
              ('publish', 6, 12.0), ('step', 5, 12.0)]
    newest = None
    late = []
    for kind, tick, wall_ms in events:
        wall = round(wall_ms * MS)
        if kind == 'publish':
            timing.sensors_published(tick, wall)
        elif kind == 'answer':
            timing.command_received(tick, wall)
            newest = tick
        else:
            late.append(timing.tick_stepped(tick, newest))
    # Steps 0, 1, 3 and 5 had their own tick's command; step 2 had tick 1's, step 4 tick 3's.
    assert late == [False, False, True, False, True, False]
    run = run_figures(timing)
    assert run.ticks == 6 and run.late_ticks == 2 and run.late_tick_fraction == pytest.approx(1 / 3)
    assert run.published == 7 and run.answered == 5
    assert run.answered_fraction == pytest.approx(5 / 7)
    assert run.command_latency_max_ms == pytest.approx(2.4)                       # tick 2
    assert run.command_latency_p50_ms == pytest.approx(0.9)     # rank 3 of 0.5 0.6 0.9 1.2 2.4 ms
    assert run.command_latency_p99_ms == pytest.approx(2.4)


def test_overruns_are_counted():
    timing = TickTiming()
    for _ in range(3):
        timing.overrun()
    assert run_figures(timing).overruns == 3


# ------------------------------------------------------------------------------ figures

def test_empty_figures():
    figures = TickTiming().figures()
    for span in figures:
        assert span == TimingFigures(ticks=0, late_ticks=0, late_tick_fraction=None, published=0,
                                     answered=0, answered_fraction=None, answers_ignored=0,
                                     command_latency_p50_ms=None, command_latency_p99_ms=None,
                                     command_latency_max_ms=None, overruns=0)


def test_window_covers_the_time_since_the_last_reset_of_it():
    timing = TickTiming()
    answer_each(timing, [1 * MS] * 4)
    timing.tick_stepped(0, None)
    timing.overrun()
    run, window = timing.figures(reset_window=True)
    assert run == window
    assert window.command_latency_p50_ms == pytest.approx(1.0) and window.ticks == 1

    answer_each(timing, [3 * MS] * 6, first_tick=4)
    timing.tick_stepped(4, 4)
    run, window = timing.figures()
    assert window.answered == 6 and window.published == 6 and window.ticks == 1
    assert window.late_ticks == 0 and window.overruns == 0 and window.answers_ignored == 0
    assert window.command_latency_p50_ms == pytest.approx(3.0)
    assert window.command_latency_max_ms == pytest.approx(3.0)
    assert run.answered == 10 and run.ticks == 2 and run.late_ticks == 1 and run.overruns == 1
    assert run.command_latency_p50_ms == pytest.approx(3.0)   # rank 5 of 1,1,1,1,3,3,3,3,3,3
    assert run.command_latency_p99_ms == pytest.approx(3.0)
    assert timing.figures().window == window                   # no reset: the window goes on


def test_an_answer_arriving_in_the_next_window_counts_there_capped_at_one():
    timing = TickTiming()
    timing.sensors_published(0, 0)
    timing.figures(reset_window=True)
    timing.sensors_published(1, PERIOD)
    timing.command_received(0, PERIOD + 100 * US)
    timing.command_received(1, PERIOD + 200 * US)
    window = timing.figures().window
    assert window.published == 1 and window.answered == 2 and window.answered_fraction == 1.0
    assert timing.figures().run.answered_fraction == 1.0


def test_as_dict_has_the_five_whole_run_keys():
    timing = TickTiming()
    answer_each(timing, [k * 100 * US for k in range(1, 11)])
    timing.tick_stepped(0, 0)
    timing.tick_stepped(1, 0)
    timing.overrun()
    timing.figures(reset_window=True)            # the window does not matter
    assert AS_DICT_KEYS == ('command_latency_p50_ms', 'command_latency_p99_ms',
                            'late_tick_fraction', 'overruns', 'ticks')
    assert timing.as_dict() == {'command_latency_p50_ms': 0.5, 'command_latency_p99_ms': 1.0,
                                'late_tick_fraction': 0.5, 'overruns': 1, 'ticks': 2}
    assert TickTiming().as_dict() == {'command_latency_p50_ms': None, 'command_latency_p99_ms': None,
                                      'late_tick_fraction': None, 'overruns': 0, 'ticks': 0}


@pytest.mark.parametrize('kwargs', [dict(ring_size=0), dict(bin_width_ns=0), dict(max_latency_ns=-1),
                                    dict(bin_width_ns=3 * US, max_latency_ns=10 * US),
                                    dict(ring_size=2.5)])
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(ValueError):
        TickTiming(**kwargs)


# ------------------------------------------------------------------------------ deadlines

def late_and_p99(timing):
    run = run_figures(timing)
    return run.late_tick_fraction, run.command_latency_p99_ms


def step_each(timing, late_ticks, ticks):
    """Step ``ticks`` ticks; the first ``late_ticks`` of them without a command (late)."""
    for tick in range(ticks):
        timing.tick_stepped(tick, None if tick < late_ticks else tick)


def test_a_loop_at_its_limits_keeps_up_and_one_beyond_them_does_not():
    limits = DeadlineLimits()
    # 5 of 1000 ticks late is exactly 0.5 %; p99 (rank 990) of 990 answers at 2.0 ms and 10 at
    # 5 ms is 2.0 ms: both at their limits, nothing missed.
    timing = TickTiming()
    answer_each(timing, [2 * MS] * 990 + [5 * MS] * 10)
    step_each(timing, 5, 1000)
    assert missed_limits(*late_and_p99(timing), limits) == []
    # One more late tick and one more slow answer: both over.
    timing = TickTiming()
    answer_each(timing, [2 * MS] * 989 + [5 * MS] * 11)
    step_each(timing, 6, 1000)
    assert missed_limits(*late_and_p99(timing), limits) == [
        '0.6 % of the ticks late (limit 0.5 %)', 'command latency p99 5.00 ms (limit 2 ms)']


def test_a_span_without_ticks_or_answers_misses_no_limit():
    timing = TickTiming()
    assert missed_limits(*late_and_p99(timing), DeadlineLimits()) == []
    step_each(timing, 0, 10)      # stepped on time, latency never measured
    assert missed_limits(*late_and_p99(timing), DeadlineLimits(late_tick_fraction=0.0)) == []


def test_limits_are_the_callers():
    timing = TickTiming()
    answer_each(timing, [3 * MS] * 10)
    step_each(timing, 1, 10)
    assert missed_limits(*late_and_p99(timing), DeadlineLimits(late_tick_fraction=0.2,
                                                             command_latency_p99_ms=4.0)) == []
    assert missed_limits(*late_and_p99(timing), DeadlineLimits(late_tick_fraction=0.05,
                                                             command_latency_p99_ms=2.5)) == [
        '10.0 % of the ticks late (limit 5 %)', 'command latency p99 3.00 ms (limit 2.5 ms)']


def test_a_report_covers_its_window_warns_when_it_misses_and_starts_a_new_one():
    limits = DeadlineLimits(late_tick_fraction=0.005, command_latency_p99_ms=2.0)
    timing = TickTiming()
    answer_each(timing, [1 * MS] * 100)
    step_each(timing, 0, 100)
    with_limits = {'late_tick_limit': 0.005, 'latency_p99_limit_ms': 2.0}
    assert timing.report_window(limits) == (
        {'window_late_tick_fraction': 0.0, 'window_command_latency_p99_ms': 1.0, **with_limits}, None)
    # The next window: 10 of 100 steps late, answers at 3 ms. The run as a whole is 5 % late.
    answer_each(timing, [3 * MS] * 100, first_tick=100)
    step_each(timing, 10, 100)
    values, problem = timing.report_window(limits)
    assert values == {'window_late_tick_fraction': 0.1, 'window_command_latency_p99_ms': 3.0, **with_limits}
    assert problem == ('not keeping up since the last report: 10.0 % of the ticks late (limit 0.5 %), '
                       'command latency p99 3.00 ms (limit 2 ms)')
    assert run_figures(timing).late_tick_fraction == pytest.approx(0.05)
    # A window without ticks (a loop before its first tick): no figures, no warning.
    assert timing.report_window(limits) == (
        {'window_late_tick_fraction': None, 'window_command_latency_p99_ms': None, **with_limits}, None)


def test_a_latency_limit_of_zero_is_one_tick_of_wall_time():
    assert deadline_limits(0.01, 0.0, 8.0) == DeadlineLimits(0.01, 8.0)
    assert deadline_limits(0.01, 3.5, 8.0) == DeadlineLimits(0.01, 3.5)
