"""Helpers of the leg controller (:mod:`harpy_leg_control.leg_control`) on small vectors and samples:
the swing reference, the torso's attitude errors, a 3 x 3 solve, checked float64 inputs for the kernels.
Frames and units as in the controller (odom, base_link; m, rad, s)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from harpy_msgs_py.names import NUM_JOINTS
from harpy_msgs_py.samples import BaseState, JointStateSample

from harpy_leg_control import leg_kernels as kernels


def minimum_jerk(s: float) -> tuple[float, float]:
    """b(s) = 10 s^3 - 15 s^4 + 6 s^5 on [0, 1] and db/ds (zero velocity and acceleration at ends)."""
    return kernels.minimum_jerk(float(s))


def swing_reference(phase: float, period_s: float, lift_off: np.ndarray, target: np.ndarray,
                    apex_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Swing foot position (3,) and velocity (3,) at ``phase`` in [0, 1] (odom, m and m/s).

    The foot moves from ``lift_off`` to ``target`` along a minimum-jerk profile b(s), with the bump
    16 apex s^2 (1 - s)^2 added to z (apex height at mid-swing, zero velocity at both ends). After
    phase 1 the reference rests at ``target``. Compiled: :func:`harpy_leg_control.leg_kernels.swing_reference`.
    """
    position, velocity = np.empty(3), np.empty(3)
    kernels.swing_reference(float(phase), float(period_s), np.asarray(lift_off, dtype=float),
                            np.asarray(target, dtype=float), float(apex_m), position, velocity)
    return position, velocity


def attitude_errors(rotation: np.ndarray) -> tuple[float, float]:
    """Torso roll and pitch away from upright, rad, independent of yaw (from R_B^T e_z)."""
    up_x, up_y, up_z = rotation[2, 0], rotation[2, 1], rotation[2, 2]
    return math.atan2(up_y, up_z), math.atan2(-up_x, up_z)


def _solve3(matrix: np.ndarray, vector) -> np.ndarray | None:
    """x with matrix @ x = vector for a 3 x 3 matrix (Cramer's rule, compiled:
    :func:`harpy_leg_control.leg_kernels.solve3`), None if singular."""
    x, y, z = (float(value) for value in vector)
    solution = np.empty(3)
    return solution if kernels.solve3(np.asarray(matrix, dtype=float), x, y, z, solution) else None


def checked_sample(sample: JointStateSample | BaseState) -> JointStateSample | BaseState | None:
    """``sample`` with every array field a float64 array of its shape (joints (6,); base position and
    velocities (3,), orientation (4,)), as the compiled kernels take them (they do not check bounds):
    the sample itself when it is so already, a converted copy (lists, integer arrays), or None when a
    field is no such array at all (ragged, non-numeric, misshaped)."""
    shapes = _ARRAY_SHAPES[type(sample)]
    values = {name: getattr(sample, name) for name in shapes}
    if all(type(value) is np.ndarray and value.dtype == np.float64 and value.shape == shapes[name]
           for name, value in values.items()):
        return sample
    try:
        values = {name: np.asarray(value, dtype=float) for name, value in values.items()}
    except (TypeError, ValueError):
        return None
    if any(value.shape != shapes[name] for name, value in values.items()):
        return None
    return replace(sample, **values)


_ARRAY_SHAPES = {JointStateSample: {name: (NUM_JOINTS,) for name in ('position', 'velocity', 'effort')},
                 BaseState: {'position': (3,), 'orientation': (4,), 'linear_velocity': (3,),
                             'angular_velocity': (3,)}}


def _mtv(matrix: list[list[float]], vector: list[float]) -> list[float]:
    """matrix^T @ vector for a 3 x 3 nested list (world -> base_link with matrix = R_B)."""
    return [matrix[0][i] * vector[0] + matrix[1][i] * vector[1] + matrix[2][i] * vector[2] for i in range(3)]
