"""try_publish (harpy_control.observation.TryPublish): rate-gated, skipped and counted rather than late."""

from __future__ import annotations

import time

from harpy_control.observation import COST_DECAY, NO_DEADLINE, TryPublish


def test_a_publish_that_would_end_past_the_deadline_is_skipped_and_counted():
    gate = TryPublish(rate_hz=1000.0)
    calls = []
    gate.record_cost(0.002)                      # one publish took 2 ms
    assert not gate.publish(lambda: calls.append(1), deadline_s=time.perf_counter() + 0.001)
    assert gate.skipped == 1 and gate.sent == 0 and calls == []
    assert gate.publish(lambda: calls.append(1), deadline_s=time.perf_counter() + 0.5)
    assert gate.sent == 1 and calls == [1]


def test_without_a_deadline_nothing_is_skipped():
    gate = TryPublish(rate_hz=500.0)
    gate.record_cost(10.0)
    assert all(gate.publish(lambda: None, NO_DEADLINE) for _ in range(100))
    assert gate.skipped == 0 and gate.sent == 100


def test_the_rate_passes_the_first_tick_of_each_period():
    gate = TryPublish(rate_hz=100.0)               # 10 ms periods, ticks every 2 ms
    passed = [stamp for stamp in range(0, 40_000_000, 2_000_000) if gate.due(stamp)]
    assert passed == [0, 10_000_000, 20_000_000, 30_000_000]


def test_the_expected_cost_rises_at_once_and_decays_geometrically():
    gate = TryPublish(rate_hz=1.0)
    gate.record_cost(1.0)
    assert gate.cost_s == 1.0
    gate.record_cost(0.0)
    gate.record_cost(0.0)
    assert abs(gate.cost_s - COST_DECAY ** 2) < 1e-15


def test_a_skipped_topic_fits_again_once_its_expected_cost_has_decayed():
    # One 10 ms publish against 1 ms of slack: the expected cost decays by 0.95 per skip, so the
    # n-th try fits once 0.01 * 0.95^n <= 0.001 (n = 45); the forced publish after every
    # MAX_SKIPS_IN_A_ROW skips is not reached when each try's cost is one a forced send also takes.
    gate = TryPublish(rate_hz=1.0)
    gate.record_cost(0.010)
    for n in range(1, 50):
        gate.cost_s = 0.010 * COST_DECAY ** n
        if gate.fits(0.0, 0.001):
            break
    assert n == 45


def test_a_loop_behind_its_deadlines_still_publishes_a_tenth_of_the_time():
    from harpy_control.observation import MAX_SKIPS_IN_A_ROW
    gate = TryPublish(rate_hz=1.0)
    past = time.perf_counter() - 1.0             # every deadline already gone
    sent = [gate.publish(lambda: None, past) for _ in range(5 * (MAX_SKIPS_IN_A_ROW + 1))]
    assert sent == ([False] * MAX_SKIPS_IN_A_ROW + [True]) * 5
    assert gate.forced == 5 and gate.skipped == 5 * MAX_SKIPS_IN_A_ROW
