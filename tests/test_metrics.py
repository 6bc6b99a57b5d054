"""Run summaries on synthetic ground truth with known answers."""

import math

import numpy as np
import pytest

from harpy_msgs_py.samples import BaseState

from harpy_bringup.metrics import (ESTIMATION_LIMITS, estimation_errors, estimation_errors_from_arrays,
                                   estimation_violations, has_fallen, summarize)


_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def _quaternion_about_x(angle):
    return np.array([math.sin(angle / 2), 0.0, 0.0, math.cos(angle / 2)])


def test_summary_of_steady_walking():
    # 0.2 m/s forward for 10 s at the nominal height, upright, stance switching every 0.25 s.
    times = np.linspace(0.0, 10.0, 5001)
    positions = np.column_stack([0.2 * times, np.zeros_like(times), np.full_like(times, 0.5)])
    orientations = np.tile([0.0, 0.0, 0.0, 1.0], (len(times), 1))
    summary = summarize(times, positions, orientations, 0.5, np.arange(0.25, 10.0, 0.25))
    assert summary.survived and summary.fell_at_s is None
    assert summary.mean_velocity == pytest.approx((0.2, 0.0))
    assert summary.drift_m == pytest.approx(2.0)
    assert summary.step_frequency_hz == pytest.approx(3.9)
    assert summary.max_tilt_deg == pytest.approx(0.0, abs=1e-9)


def test_a_fall_is_detected_at_its_time():
    times = np.linspace(0.0, 2.0, 201)
    angles = np.radians(np.where(times < 1.5, 0.0, 60.0))
    orientations = np.array([_quaternion_about_x(a) for a in angles])
    positions = np.column_stack([np.zeros((len(times), 2)), np.full(len(times), 0.5)])
    summary = summarize(times, positions, orientations, 0.5, np.array([]))
    assert not summary.survived
    assert summary.fell_at_s == pytest.approx(1.5, abs=0.01)
    assert 'FELL' in summary.table()


def test_estimation_errors_from_known_offsets():
    # Estimates = truth + a linear position drift of 1 cm/s and a constant 0.05 m/s velocity bias and
    # a 1 deg tilt: over 20 s the worst 10 s window drifts 0.10 m.
    truths, estimates = [], []
    tilted = _quaternion_about_x(np.radians(1.0))
    for k in range(2001):
        t = k * 0.01
        position = np.array([0.1 * t, 0.0, 0.5])
        truths.append(BaseState(int(k * 1e7), position, _IDENTITY, np.array([0.1, 0, 0]), np.zeros(3)))
        estimates.append(BaseState(int(k * 1e7), position + [0.01 * t, 0, 0], tilted,
                                   np.array([0.15, 0, 0]), np.zeros(3)))
    errors = estimation_errors(estimates, truths)
    assert errors['velocity_rms_m_s'] == pytest.approx(0.05)
    assert errors['position_drift_m_per_10s'] == pytest.approx(0.10, abs=1e-9)
    assert errors['position_error_max_m'] == pytest.approx(0.20, abs=1e-9)
    assert errors['tilt_error_max_deg'] == pytest.approx(1.0, abs=1e-6)
    assert errors['duration_s'] == pytest.approx(20.0)
    violations = estimation_violations(errors)
    assert len(violations) == 1 and violations[0].startswith('position_drift_m_per_10s')
    assert set(ESTIMATION_LIMITS) <= set(errors)
    with pytest.raises(ValueError):
        estimation_errors(estimates[:3], truths[:2])
    # The array form (as a direct loop records it) gives the same numbers.
    def stack(states, field):
        return np.array([getattr(state, field) for state in states])
    from_arrays = estimation_errors_from_arrays(
        stack(truths, 'stamp_ns'), stack(estimates, 'position'), stack(estimates, 'linear_velocity'),
        stack(estimates, 'orientation'), stack(truths, 'position'), stack(truths, 'linear_velocity'),
        stack(truths, 'orientation'))
    assert from_arrays == errors
    with pytest.raises(ValueError, match='shape'):
        estimation_errors_from_arrays(stack(truths, 'stamp_ns'), stack(estimates, 'position')[:, :2],
                                      *([stack(estimates, 'position')] * 5))


def test_fall_verdict_is_the_tilt_or_the_height_threshold():
    # 45 deg of tilt, 60 % of z0 = 0.5 m, i.e. 0.30 m: just inside survives, just outside falls.
    z0 = 0.5
    assert not has_fallen(44.9, 0.31, z0)
    assert has_fallen(45.1, 0.31, z0) and has_fallen(10.0, 0.29, z0)
    np.testing.assert_array_equal(has_fallen(np.array([0.0, 50.0, 0.0]), np.array([0.5, 0.5, 0.2]), z0),
                                  [False, True, True])
    # summarize reports the first sample past either threshold.
    times = np.linspace(0.0, 2.0, 201)
    heights = np.where(times < 1.5, 0.5, 0.29)
    positions = np.column_stack([np.zeros_like(times), np.zeros_like(times), heights])
    summary = summarize(times, positions, np.tile(_IDENTITY, (len(times), 1)), z0, np.array([]))
    assert not summary.survived and summary.fell_at_s == pytest.approx(1.5)
