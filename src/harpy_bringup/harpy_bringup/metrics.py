"""Run summaries from ground-truth time series (numpy only): the numbers `harpy run` prints and the
acceptance tests check, and the estimator's errors against ground truth with their acceptance limits.

The run's fall verdict is :func:`has_fallen`, the one definition used by :func:`summarize` (so by the
graph's monitor and every study) and by the direct loop to stop a run: a run survives while the
torso tilt stays under ``FALL_TILT_DEG`` and the base stays above ``FALL_HEIGHT_FRACTION`` of its
nominal height (0.30 m for z0 = 0.5 m). The leg controller's own fall latch
(``LegControlConfig.fall_tilt_rad``) is a different fact: an actuation safety cut-off, set beyond
this verdict on purpose (see there)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from harpy_msgs_py.spatial import tilt_angle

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

