"""Sensor noise of the simulated IMU and encoders: settings and the seeded draws (no pybullet)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SensorNoise:
    """Gaussian sensor noise (standard deviations) and constant biases; all zero by default.

    gyro rad/s, accel m/s^2 (both in base_link), encoder position rad, encoder velocity rad/s.
    """

    gyro_std: float = 0.0
    gyro_bias: tuple = (0.0, 0.0, 0.0)
    accel_std: float = 0.0
    accel_bias: tuple = (0.0, 0.0, 0.0)
    encoder_std: float = 0.0
    encoder_velocity_std: float = 0.0


def draw_noise(rng: np.random.Generator, std: float, size: int) -> np.ndarray:
    """Zero-mean Gaussian noise; no draw at all when ``std`` is zero (keeps runs bit-identical)."""
    if std == 0.0:
        return np.zeros(size)
    return rng.normal(0.0, std, size)
