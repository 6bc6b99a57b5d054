"""The state estimator stage's parameters (``estimator.`` in the control node) and its config.

One parameter per field of :class:`~harpy_leg_control.estimator.EstimatorConfig` (noise densities
and standard deviations, the slip gate, the gyro bias time constant), each changeable at run time.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from harpy_msgs_py.params import ParamSpec

from harpy_leg_control.estimator import EstimatorConfig

_DESCRIPTIONS = {
    'accel_noise_density': 'IMU acceleration noise density, m/s^2/sqrt(Hz)',
    'base_position_noise_density': 'base position process noise density, m/sqrt(s)',
    'stance_foot_noise_density': 'contact foot process noise density (slip), m/sqrt(s)',
    'swing_foot_noise_density': 'swing foot process noise density, m/sqrt(s)',
    'foot_position_noise': 'leg odometry relative foot position noise (std), m',
    'foot_velocity_noise': 'leg odometry base velocity noise (std), m/s',
    'foot_height_noise': 'contact foot height above ground noise (std), m',
    'contact_height_tolerance_m': ('without a gait stance foot: feet within this of the lowest are in '
                                   'contact, m'),
    'initial_position_std': 'initial base position uncertainty (std), m',
    'initial_velocity_std': 'initial base velocity uncertainty (std), m/s',
    'rolling_feet': 'contact feet roll without slipping (false: foot centres held fixed)',
    'gyro_bias_time_constant_s': 'averaging time of the gyro bias estimate (from the IMU orientation), s',
    'slip_gate': ('slip-aware leg odometry: a contact foot failing the no-slip test is released like a '
                  'swing foot for that update (false: every contact foot is trusted)'),
    'slip_gate_threshold': ('no-slip test: d^2 = y^T S^-1 y of a contact foot\'s three velocity rows above '
                            'this is a slide (dimensionless; 16.27 = chi-square 3 dof, 99.9 %)'),
}
_DEFAULTS = EstimatorConfig()
ESTIMATOR_PARAMETERS: tuple[str, ...] = tuple(field.name for field in fields(EstimatorConfig))


def _spec(name: str) -> ParamSpec:
    default = getattr(_DEFAULTS, name)
    if isinstance(default, bool):
        return ParamSpec(name, default, _DESCRIPTIONS[name])
    return ParamSpec(name, float(default), _DESCRIPTIONS[name], minimum=1e-9, maximum=100.0)


PARAMETERS: tuple[ParamSpec, ...] = tuple(_spec(name) for name in ESTIMATOR_PARAMETERS)


def config_from(values: dict[str, Any]) -> EstimatorConfig:
    """EstimatorConfig from parameter values by field name (ValueError with the reason when refused)."""
    return EstimatorConfig(**{name: values[name] if isinstance(values[name], bool) else float(values[name])
                              for name in ESTIMATOR_PARAMETERS})
