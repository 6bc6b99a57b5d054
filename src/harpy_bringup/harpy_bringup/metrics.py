"""Run summaries from ground-truth time series (numpy only): the numbers `harpy run` prints and the
acceptance tests check, and the state estimator's errors against ground truth with their acceptance
limits (evaluation lives here, next to the run verdict; the estimator itself stays in
harpy_leg_control).

The run's fall verdict is :func:`has_fallen`, the one definition used by :func:`summarize` (so by the
graph's monitor and every study) and by the direct loop to stop a run: a run survives while the
torso tilt stays under ``FALL_TILT_DEG`` and the base stays above ``FALL_HEIGHT_FRACTION`` of its
nominal height (0.30 m for z0 = 0.5 m). The leg controller's own fall latch
(``LegControlConfig.fall_tilt_rad``) is a different fact: an actuation safety cut-off, set beyond
this verdict on purpose (see there)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from harpy_msgs_py.samples import BaseState
from harpy_msgs_py.spatial import body_z_axes, tilt_angle, yaw_angles

FALL_TILT_DEG = 45.0
FALL_HEIGHT_FRACTION = 0.6


def has_fallen(tilt_deg, height_m, nominal_height_m: float):
    """The run's fall verdict: torso tilt (deg) above ``FALL_TILT_DEG`` or base height (m) below
    ``FALL_HEIGHT_FRACTION`` of ``nominal_height_m``; element-wise on arrays."""
    return (tilt_deg > FALL_TILT_DEG) | (height_m < FALL_HEIGHT_FRACTION * nominal_height_m)


@dataclass(frozen=True)
class RunSummary:
    """What a run did, from ground truth: angles deg, lengths m, velocities m/s, frequency Hz."""

    duration_s: float
    survived: bool
    fell_at_s: float | None
    max_tilt_deg: float
    height_min_m: float
    height_max_m: float
    height_error_max_m: float
    drift_m: float            # largest horizontal distance of the base from its start
    final_offset_m: float     # horizontal distance of the base from its start at the end
    mean_velocity: tuple[float, float]
    step_frequency_hz: float

    def as_dict(self) -> dict:
        """Plain dict (JSON-ready)."""
        return asdict(self)

    def table(self) -> str:
        """Human-readable summary lines."""
        state = 'survived' if self.survived else f'FELL at t = {self.fell_at_s:.2f} s'
        return '\n'.join([
            f'{"result":<18}{state} ({self.duration_s:.2f} s simulated)',
            f'{"max tilt":<18}{self.max_tilt_deg:.2f} deg',
            f'{"height range":<18}{self.height_min_m:.3f} .. {self.height_max_m:.3f} m '
            f'(max error {self.height_error_max_m * 100:.1f} cm)',
            f'{"drift":<18}{self.drift_m:.3f} m max, {self.final_offset_m:.3f} m at the end '
            '(horizontal, from the start)',
            f'{"mean velocity":<18}vx {self.mean_velocity[0]:+.3f}  vy {self.mean_velocity[1]:+.3f} m/s',
            f'{"step frequency":<18}{self.step_frequency_hz:.2f} Hz',
        ])


def yaw_turned_rad(orientations: np.ndarray) -> float:
    """Heading change from the first to the last of (N, 4) quaternions (x, y, z, w), rad, counting
    whole turns (unwrapped; the samples must be closer than half a turn apart). 0 for no samples."""
    if len(orientations) == 0:
        return 0.0
    yaw = np.unwrap(yaw_angles(np.asarray(orientations, dtype=float)))
    return float(yaw[-1] - yaw[0])


def summarize(times_s: np.ndarray, positions: np.ndarray, orientations: np.ndarray,
              nominal_height_m: float, step_switch_times_s: np.ndarray,
              settle_s: float = 1.0) -> RunSummary:
    """Summarise a run from ground-truth base positions (N, 3) and orientations (N, 4).

    ``nominal_height_m`` is the base height the controller holds. Drift is the largest horizontal
    distance of the base from its initial position. The mean velocity is taken after ``settle_s``
    (the first step starts from rest). The step frequency counts stance switches per second.
    """
    if len(times_s) < 2:
        raise ValueError('a run summary needs at least two samples')
    tilt = np.degrees(tilt_angle(orientations))
    heights = positions[:, 2]
    fallen = has_fallen(tilt, heights, nominal_height_m)
    fell_at = float(times_s[np.argmax(fallen)]) if fallen.any() else None
    duration = float(times_s[-1] - times_s[0])
    settled = times_s >= times_s[0] + min(settle_s, 0.5 * duration)
    span = float(times_s[settled][-1] - times_s[settled][0])
    moved = positions[settled][-1, :2] - positions[settled][0, :2]
    mean_velocity = moved / span if span > 0 else np.zeros(2)
    switches = np.asarray(step_switch_times_s, dtype=float)
    horizontal = np.linalg.norm(positions[:, :2] - positions[0, :2], axis=1)
    return RunSummary(
        duration_s=duration,
        survived=fell_at is None,
        fell_at_s=fell_at,
        max_tilt_deg=float(tilt.max()),
        height_min_m=float(heights.min()),
        height_max_m=float(heights.max()),
        height_error_max_m=float(np.abs(heights - nominal_height_m).max()),
        drift_m=float(horizontal.max()),
        final_offset_m=float(horizontal[-1]),
        mean_velocity=(float(mean_velocity[0]), float(mean_velocity[1])),
        step_frequency_hz=float(len(switches) / duration) if duration > 0 else 0.0,
    )


# ---------------------------------------------------------------- the state estimator against ground truth

ESTIMATION_LIMITS: dict[str, float] = {
    'velocity_rms_m_s': 0.1,
    'position_drift_m_per_10s': 0.05,
    'tilt_error_max_deg': 2.0,
}
"""Acceptance limits of issue 4 (estimator against ground truth)."""


def estimation_errors(estimates: Sequence[BaseState], truths: Sequence[BaseState],
                      window_s: float = 10.0) -> dict[str, float]:
    """Errors of a run of estimates (odom) against ground truth (world), paired by index; see
    :func:`estimation_errors_from_arrays` for the keys."""
    if len(estimates) != len(truths) or not estimates:
        raise ValueError(f'need equally many estimates and truths (> 0), got {len(estimates)} '
                         f'and {len(truths)}')

    def stack(states: Sequence[BaseState], field: str) -> np.ndarray:
        return np.array([getattr(state, field) for state in states])
    return estimation_errors_from_arrays(
        np.array([state.stamp_ns for state in truths], dtype=np.int64),
        stack(estimates, 'position'), stack(estimates, 'linear_velocity'), stack(estimates, 'orientation'),
        stack(truths, 'position'), stack(truths, 'linear_velocity'), stack(truths, 'orientation'),
        window_s)


def estimation_errors_from_arrays(stamps_ns: np.ndarray, estimated_position: np.ndarray,
                                  estimated_velocity: np.ndarray, estimated_orientation: np.ndarray,
                                  true_position: np.ndarray, true_velocity: np.ndarray,
                                  true_orientation: np.ndarray, window_s: float = 10.0
                                  ) -> dict[str, float]:
    """Errors of estimated base states (odom) against ground truth (world); arrays (n,), (n, 3) and
    (n, 4) quaternions xyzw, row i of each taken at ``stamps_ns[i]`` (increasing).

    - ``velocity_rms_m_s``: RMS over samples of |v_est - v_true| (3-D), m/s.
    - ``position_drift_m_per_10s``: the largest change of the position error e = p_est - p_true over
      any ``window_s`` interval (from the start for t < window_s): max_t |e(t) - e(max(t0, t - window))|,
      m; a constant offset between odom and world does not count.
    - ``position_error_max_m``: max |e(t) - e(t0)| over the run, m.
    - ``height_error_max_m``: max |z_est - z_true|, m.
    - ``tilt_error_max_deg``: max angle between the estimated and the true body z axes, deg.
    - ``duration_s``, ``samples``.
    """
    times = np.asarray(stamps_ns, dtype=np.int64)
    count = len(times)
    arrays = [np.asarray(values, dtype=float) for values in (
        estimated_position, estimated_velocity, estimated_orientation,
        true_position, true_velocity, true_orientation)]
    for array, width in zip(arrays, (3, 3, 4, 3, 3, 4)):
        if count == 0 or array.shape != (count, width):
            raise ValueError(f'expected arrays of shape ({count}, {width}) with n > 0, got {array.shape}')
    est_p, est_v, est_q, true_p, true_v, true_q = arrays
    error = est_p - true_p
    velocity_error = est_v - true_v
    window_start = np.searchsorted(times, times - int(window_s * 1e9), side='left')
    drift = np.linalg.norm(error - error[window_start], axis=1)
    cos_tilt = np.clip(np.einsum('ij,ij->i', body_z_axes(est_q), body_z_axes(true_q)), -1.0, 1.0)
    return {
        'velocity_rms_m_s': float(np.sqrt(np.mean(np.sum(velocity_error ** 2, axis=1)))),
        'position_drift_m_per_10s': float(drift.max()),
        'position_error_max_m': float(np.linalg.norm(error - error[0], axis=1).max()),
        'height_error_max_m': float(np.abs(error[:, 2]).max()),
        'tilt_error_max_deg': float(np.degrees(np.arccos(cos_tilt)).max()),
        'duration_s': float((times[-1] - times[0]) * 1e-9),
        'samples': float(count),
    }


def estimation_violations(errors: dict[str, float],
                          limits: dict[str, float] = ESTIMATION_LIMITS) -> list[str]:
    """Human-readable list of the limits ``errors`` exceeds (empty when all pass)."""
    return [f'{key} = {errors[key]:.4g} exceeds {limit:.4g}'
            for key, limit in limits.items() if not errors[key] < limit]
