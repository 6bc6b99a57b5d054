"""Gait clock: phase from time, step ends on touchdown only after the early phase, forced at the late
phase (counted as missed), feet alternate, and the published gait state carries the step start; a
hastened step keeps its phase and runs on at the shorter pace; the capture point's lateral excess
outside the stance foot..foothold span, and that the periodic in-place VLIP gait never has one."""

import math

import numpy as np
import pytest

from harpy_msgs_py.model import GRAVITY
from harpy_leg_control.gait import GaitClock, GaitConfig, frontal_capture_point_excess, touchdown_detected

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


def test_a_hastened_step_keeps_its_phase_and_runs_on_at_the_shorter_pace():
    clock = make_clock(late_touchdown_phase=1.2)
    hastened_at = 1_000 + PERIOD_NS // 5                  # phase 0.2
    assert clock.hasten(hastened_at, 0.15)
    assert clock.phase(hastened_at) == pytest.approx(0.2)
    assert clock.step_duration_s == pytest.approx(0.15)
    # From there the phase advances at 1 / 0.15 s: phase 0.5 after another 0.3 * 0.15 s.
    assert clock.phase(hastened_at + 45_000_000) == pytest.approx(0.5)
    # Asking for the same or a slower pace changes nothing; the step is counted once.
    assert not clock.hasten(hastened_at + 10_000_000, 0.15)
    assert not clock.hasten(hastened_at + 10_000_000, 0.2)
    assert clock.hastened_steps == 1
    # Without a touchdown the step is forced at phase 1.2: (1.2 - 0.2) * 0.15 s after the hasten.
    forced_at = hastened_at + 150_000_000
    assert not clock.update(forced_at - 2_000_000, False, np.zeros(3))
    assert clock.update(forced_at, False, np.zeros(3))
    # The next step has the nominal period again.
    assert clock.step_duration_s == pytest.approx(0.25)
    assert clock.phase(forced_at + PERIOD_NS // 2) == pytest.approx(0.5)


def test_hasten_before_the_gait_started_does_nothing():
    clock = GaitClock(GaitConfig(step_period_s=0.25))
    assert not clock.hasten(1_000, 0.15)
    assert clock.hastened_steps == 0


@pytest.mark.parametrize('yaw', [0.0, 0.7, -math.pi / 2])
def test_frontal_capture_point_excess_is_the_lateral_distance_outside_the_span(yaw):
    def odom(lateral, forward):                    # heading frame (forward, lateral) -> odom (x, y)
        return (math.cos(yaw) * forward - math.sin(yaw) * lateral,
                math.sin(yaw) * forward + math.cos(yaw) * lateral)
    stance, foothold = odom(0.1, 0.0), odom(-0.1, 0.03)
    # Beyond the stance foot by 5 cm, beyond the foothold by 3 cm, inside (2 cm from the stance foot):
    # forward offsets do not count.
    for lateral, expected in ((0.15, 0.05), (-0.13, 0.03), (0.08, -0.02)):
        capture_point = odom(lateral, 0.4)
        assert frontal_capture_point_excess(capture_point, stance, foothold, yaw) == pytest.approx(expected)
    # Which of the two is the stance foot does not matter.
    assert frontal_capture_point_excess(odom(0.15, 0.0), foothold, stance, yaw) == pytest.approx(0.05)


@pytest.mark.parametrize('thrust', [0.0, 15.0])
def test_the_periodic_in_place_gait_keeps_its_capture_point_inside_the_span(model, thrust):
    # The periodic VLIP gait in place (feet at +/- w, step period T; eqs. (11)-(12)) has, in a left
    # stance, the CoM at y = w (1 - cosh(omega tau) / cosh(omega T / 2)) with tau = t - T / 2, so its
    # capture point y + y' / omega = w (1 - e^(omega tau) / cosh(omega T / 2)) runs from
    # w tanh(omega T / 2) to -w tanh(omega T / 2): inside [-w, w] by at least w (1 - tanh(omega T / 2)),
    # so no margin >= 0 hastens a step of it.
    w, period, z0 = model.hip_frontal_offset[0][1], model.step_period, model.nominal_height
    omega = math.sqrt((GRAVITY - thrust / model.total_mass) / z0)
    excess = [frontal_capture_point_excess(
        (0.0, w * (1.0 - math.exp(omega * (t - 0.5 * period)) / math.cosh(0.5 * omega * period))),
        (0.0, w), (0.0, -w), 0.0) for t in np.linspace(0.0, period, 101)]
    assert max(excess) == pytest.approx(-w * (1.0 - math.tanh(0.5 * omega * period)))
    assert max(excess) < -0.04
