"""Run summaries on synthetic ground truth with known answers."""

import math

import numpy as np
import pytest

from harpy_bringup.metrics import summarize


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
