"""Fitting the studies' models to recorded series: displacement after a push, the VLIP's omega and
the capture-point statistics of a thrust level (pure numpy; see :mod:`harpy_bringup.studies`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harpy_cp_planner import vlip
from harpy_msgs_py.model import load_model
from harpy_sim_node.pushes import Push


SWITCH_GUARD_S = 0.03
"""Samples this close after a stance switch are left out of the omega fit (impact transient)."""


@dataclass(frozen=True)
class DisplacementStats:
    """Horizontal displacement of the base from its start (the reference, x_d = 0), m."""

    peak_m: float
    final_m: float          # mean over the last second
    returned_fraction: float  # 1 - final / peak


def displacement_stats(times_s: np.ndarray, positions: np.ndarray, push_start_s: float) -> DisplacementStats:
    """Peak displacement after the push and the mean displacement over the last second."""
    offset = np.linalg.norm(positions[:, :2] - positions[0, :2], axis=1)
    after = times_s >= push_start_s
    peak = float(offset[after].max()) if after.any() else float(offset.max())
    final = float(offset[times_s >= times_s[-1] - 1.0].mean())
    return DisplacementStats(peak, final, 1.0 - final / peak if peak > 0 else 0.0)


@dataclass(frozen=True)
class OmegaFit:
    """Per-axis least-squares fit of c'' = omega^2 (c - f) + b (eqs. 11-12, b a constant force)."""

    omega_sagittal: float   # x, rad/s (NaN when the data do not fit a pendulum)
    omega_frontal: float    # y, rad/s
    correlation_sagittal: float
    correlation_frontal: float
    mean_height_m: float    # CoM height above the stance foot centre
    samples: int


@dataclass(frozen=True)
class ThrustStats:
    """One thrust level: omega by formula and measured, capture point statistics."""

    thrust_n: float
    omega_formula: float          # sqrt((g - u_t/m) / z0), rad/s
    omega_formula_height: float   # the same with the measured mean CoM height above the stance foot
    fit: OmegaFit
    capture_point_mean_m: float   # mean |xi| (capture point minus CoM ground projection), before the push
    capture_point_push_peak_m: float  # largest |xi| in the second after the push
    capture_point_push_prediction_m: float  # K dv / omega (eq. 17) with dv = push impulse / m
    survived: bool
    thrust_frame: str = 'world'   # 'world' (combined thrust vertical) or 'body' (fixed to the torso)
    torso_tilt_mean_deg: float = math.nan  # mean torso tilt while stepping, before the push (theta_T with 'body')


def fit_omega(times_s: np.ndarray, com_positions: np.ndarray, com_velocities: np.ndarray,
              stance_times_s: np.ndarray, stance_positions: np.ndarray) -> OmegaFit:
    """Fit the horizontal VLIP c'' = omega^2 (c - f) + b (eqs. 11-12) per axis to a recorded run.

    ``com_*`` are the CoM estimate (odom, m and m/s) per tick; the stance foot f at each tick is the
    latest /gait/stance_foot position; samples within SWITCH_GUARD_S of a switch are left out. The
    acceleration is the central difference of the velocity. The constant b absorbs a steady
    horizontal force (e.g. a thrust bias). Raises ValueError when there is nothing to fit.
    """
    if len(times_s) < 3 or len(stance_times_s) == 0:
        raise ValueError('too few samples to fit omega')
    acceleration = np.gradient(com_velocities[:, :2], times_s, axis=0)
    index = np.searchsorted(stance_times_s, times_s, side='right') - 1
    valid = index >= 0
    since_switch = times_s - stance_times_s[np.clip(index, 0, None)]
    valid &= since_switch > SWITCH_GUARD_S
    valid[[0, -1]] = False
    if valid.sum() < 10:
        raise ValueError('too few single-support samples to fit omega')
    feet = stance_positions[np.clip(index, 0, None)]
    offset = com_positions[valid, :2] - feet[valid, :2]
    omegas, correlations = [], []
    for axis in range(2):
        design = np.column_stack([offset[:, axis], np.ones(len(offset))])
        (stiffness, _), *_ = np.linalg.lstsq(design, acceleration[valid, axis], rcond=None)
        omegas.append(float(np.sqrt(stiffness)) if stiffness > 0.0 else math.nan)
        correlations.append(float(np.corrcoef(offset[:, axis], acceleration[valid, axis])[0, 1]))
    heights = com_positions[valid, 2] - feet[valid, 2]
    return OmegaFit(omegas[0], omegas[1], correlations[0], correlations[1], float(heights.mean()),
                    int(valid.sum()))


NO_FIT = OmegaFit(math.nan, math.nan, math.nan, math.nan, math.nan, 0)


def _omega_at(thrust_n: float, mass_kg: float, height_m: float) -> float:
    """vlip.omega at a measured pendulum height, rad/s; NaN when there is no fit (no height) or the
    height or thrust admits no pendulum."""
    try:
        return vlip.omega(thrust_n, mass_kg, height_m)
    except ValueError:
        return math.nan


def thrust_stats(thrust_n: float, fell_at_s: float | None, push: Push, times_s: np.ndarray,
                 com_positions: np.ndarray, com_velocities: np.ndarray, stance_times_s: np.ndarray,
                 stance_positions: np.ndarray, xi_times_s: np.ndarray, xi_magnitude_m: np.ndarray) -> ThrustStats:
    """omega and capture-point statistics of one run from its series: CoM estimate (odom, m, m/s)
    at ``times_s``, stance foot from ``stance_times_s`` on, and |xi| (capture point minus the CoM
    ground projection, m) at ``xi_times_s``. A run that fell is analysed up to one second before
    the fall (the fit is NaN when too little is left)."""
    model = load_model()
    before_fall = (lambda t: t < fell_at_s - 1.0) if fell_at_s is not None else (lambda t: np.ones(len(t), bool))
    keep = before_fall(times_s)
    try:
        fit = fit_omega(times_s[keep], com_positions[keep], com_velocities[keep], stance_times_s, stance_positions)
    except ValueError:
        fit = NO_FIT
    kept_xi = before_fall(xi_times_s)
    xi_times, magnitude = xi_times_s[kept_xi], xi_magnitude_m[kept_xi]
    settled = (xi_times > 1.0) & (xi_times < push.start_s)
    after = (xi_times >= push.start_s) & (xi_times < push.start_s + 1.0)
    omega = vlip.omega(thrust_n, model.total_mass, model.nominal_height)
    impulse = float(np.linalg.norm(push.force_world[:2])) * push.duration_s
    return ThrustStats(
        thrust_n=thrust_n,
        omega_formula=omega,
        omega_formula_height=_omega_at(thrust_n, model.total_mass, fit.mean_height_m),
        fit=fit,
        capture_point_mean_m=float(magnitude[settled].mean()) if settled.any() else math.nan,
        capture_point_push_peak_m=float(magnitude[after].max()) if after.any() else math.nan,
        capture_point_push_prediction_m=impulse / model.total_mass / omega,
        survived=fell_at_s is None,
    )
