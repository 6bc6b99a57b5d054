"""The heading reference of a yaw-rate command and the thrusters' yaw PD (harpy_leg_control.heading):
closed forms of integration (psi_ref = psi_0 + omega t), the wind-up limit, the PD's signs and
wrap-around, and the command limit. Expected values come from the formulas in the module docstring,
computed here independently."""

import math

import pytest

from harpy_leg_control.heading import HeadingReference, clamp_yaw_rate, yaw_moment

TICK_NS = 2_000_000


def test_reference_advances_at_the_command_in_sim_time():
    reference = HeadingReference()
    rate, fixed = 0.5, 0.2
    values = []
    for k in range(1001):                                   # 2 s of 500 Hz ticks
        heading = fixed + rate * k * TICK_NS * 1e-9          # a robot that follows exactly
        values.append(reference.update(k * TICK_NS, fixed, heading, rate, 0.3))
    assert values[0] == fixed                                # nothing before the first interval
    assert values[-1] == pytest.approx(fixed + rate * 2.0, abs=1e-9)


def test_zero_command_keeps_the_fixed_reference_exactly():
    # With no command the paper's fixed heading (yaw_ref_rad) is used unchanged, whatever the heading
    # (no limit acts: a yaw disturbance is corrected back to the same reference).
    reference = HeadingReference()
    for k in range(100):
        assert reference.update(k * TICK_NS, 0.1, 2.5, 0.0, 0.3) == 0.1


def test_a_held_back_robot_does_not_wind_the_reference_up():
    # Heading stuck at 0 for 10 s with +1 rad/s commanded: the reference leads by the limit only,
    # so when released the robot is asked to catch up 0.3 rad, not 10 rad.
    reference = HeadingReference()
    for k in range(5001):
        value = reference.update(k * TICK_NS, 0.0, 0.0, 1.0, 0.3)
    assert value == pytest.approx(0.3, abs=1e-12)
    # Once the command stops, the reference holds where it is.
    assert reference.update(5001 * TICK_NS, 0.0, 0.0, 0.0, 0.3) == pytest.approx(0.3, abs=1e-12)


def test_the_limit_works_across_the_wrap_at_pi():
    # Heading just past +pi (reported as -pi + 0.05) and a reference just below +pi: they are 0.15 rad
    # apart, inside the limit; the wrap must not look like a 2 pi lead.
    reference = HeadingReference()
    reference.update(0, math.pi - 0.1, -math.pi + 0.05, 0.5, 0.3)
    value = reference.update(TICK_NS, math.pi - 0.1, -math.pi + 0.05, 0.5, 0.3)
    assert value == pytest.approx(math.pi - 0.1 + 0.5 * TICK_NS * 1e-9, abs=1e-12)


def test_stamps_not_newer_add_nothing():
    reference = HeadingReference()
    reference.update(10 * TICK_NS, 0.0, 0.0, 1.0, 0.3)
    assert reference.update(10 * TICK_NS, 0.0, 0.0, 1.0, 0.3) == 0.0
    assert reference.update(5 * TICK_NS, 0.0, 0.0, 1.0, 0.3) == 0.0


def test_yaw_pd_signs_and_wrap():
    # Behind the reference and slower than commanded: a positive (left-turning) moment of
    # kp * error + kd * rate error.
    assert yaw_moment(0.0, 0.1, 0.2, 0.5, 5.0, 1.0) == pytest.approx(5.0 * 0.1 + 1.0 * 0.3)
    # At the reference and the commanded rate: none.
    assert yaw_moment(1.0, 1.0, 0.5, 0.5, 5.0, 1.0) == 0.0
    # Errors are taken the short way round: heading -pi + 0.1 vs reference pi - 0.1 is 0.2 ahead.
    assert yaw_moment(-math.pi + 0.1, math.pi - 0.1, 0.0, 0.0, 5.0, 1.0) == pytest.approx(-5.0 * 0.2)


@pytest.mark.parametrize('requested, expected', [(0.5, 0.5), (1.5, 1.0), (-3.0, -1.0), (0.0, 0.0)])
def test_command_limit(requested, expected):
    assert clamp_yaw_rate(requested, 1.0) == expected
