"""Run summaries from ground-truth time series (numpy only): the numbers `harpy run` prints and the
acceptance tests check. Thresholds are the issue's: a run survives while the torso tilt stays under
``FALL_TILT_DEG`` and the base stays above ``FALL_HEIGHT_FRACTION`` of its nominal height."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

FALL_TILT_DEG = 45.0
FALL_HEIGHT_FRACTION = 0.6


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


def tilt_degrees(orientations: np.ndarray) -> np.ndarray:
    """Tilt of the body z axis from the vertical, deg, for (N, 4) quaternions (x, y, z, w)."""
    x, y = orientations[:, 0], orientations[:, 1]
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)       # R[2, 2] of each quaternion
    return np.degrees(np.arccos(np.clip(cos_tilt, -1.0, 1.0)))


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
    tilt = tilt_degrees(orientations)
    heights = positions[:, 2]
    fallen = (tilt > FALL_TILT_DEG) | (heights < FALL_HEIGHT_FRACTION * nominal_height_m)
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

