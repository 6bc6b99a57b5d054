"""Gait clock: phase from time, step ends on touchdown only after the early phase, forced at the late
phase (counted as missed), feet alternate, and the published gait state carries the step start."""

import numpy as np
import pytest

from harpy_leg_control.gait import GaitClock, GaitConfig, touchdown_detected

PERIOD_NS = 250_000_000


def make_clock(**kwargs):
    clock = GaitClock(GaitConfig(step_period_s=0.25, **kwargs))
    clock.start(1_000, np.array([0.0, 0.1, 0.02]))
    return clock


def test_phase_is_time_over_period():
    clock = make_clock()
    assert clock.phase(1_000) == 0.0
    assert clock.phase(1_000 + PERIOD_NS // 2) == pytest.approx(0.5)
    assert clock.stance_foot().foot == 'left_foot'
    assert clock.swing_leg == 1


def test_touchdown_before_early_phase_is_ignored_then_ends_the_step():
    clock = make_clock(early_touchdown_phase=0.75)
    landing = np.array([0.01, -0.1, 0.02])
    assert not clock.update(1_000 + int(0.5 * PERIOD_NS), True, landing)
    assert clock.update(1_000 + int(0.8 * PERIOD_NS), True, landing)
    stance = clock.stance_foot()
    assert stance.foot == 'right_foot'
    assert stance.step_start_ns == 1_000 + int(0.8 * PERIOD_NS)
    np.testing.assert_array_equal(stance.position, landing)
    assert clock.steps == 1 and clock.missed_touchdowns == 0


def test_missing_touchdown_forces_the_swap_at_the_late_phase():
    clock = make_clock(late_touchdown_phase=1.2)
    assert not clock.update(1_000 + int(1.1 * PERIOD_NS), False, np.zeros(3))
    assert clock.update(1_000 + int(1.2 * PERIOD_NS), False, np.zeros(3))
    assert clock.missed_touchdowns == 1
    assert clock.stance_foot().foot == 'right_foot'
    assert clock.update(1_000 + int(2.2 * PERIOD_NS), True, np.zeros(3))
    assert clock.stance_foot().foot == 'left_foot'


def test_touchdown_needs_both_kinematic_height_and_effort_load():
    config = GaitConfig(contact_height_m=0.015, contact_load_fraction=0.2)
    weight = 40.0
    assert touchdown_detected(0.005, 20.0, weight, config)
    assert not touchdown_detected(0.005, 2.0, weight, config)     # low but unloaded (still swinging)
    assert not touchdown_detected(0.05, 20.0, weight, config)     # loaded but high (leg acceleration)
    # With thrust carrying most of the weight a lighter load is already a landing.
    assert touchdown_detected(0.005, 4.0, 10.0, config) and not touchdown_detected(0.005, 4.0, weight, config)


@pytest.mark.parametrize('kwargs', [dict(step_period_s=0.0), dict(first_stance='middle_foot'),
                                    dict(contact_load_fraction=0.0),
                                    dict(early_touchdown_phase=1.1), dict(late_touchdown_phase=0.9)])
def test_bad_config_is_refused(kwargs):
    with pytest.raises(ValueError):
        GaitConfig(**kwargs)
