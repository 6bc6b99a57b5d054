"""Small rotation helpers shared by the cores (numpy only). Quaternions are (x, y, z, w).

The single-quaternion helpers run many times per control tick, so they compute on Python floats
(a numpy call on a 4-vector costs about 1 us, mostly overhead; the same IEEE operations on floats
give the same bits) and build at most one array at the end."""

from __future__ import annotations

import math
from typing import Iterable, Sequence

import numpy as np


def as_floats(values: Iterable[float]) -> list[float]:
    """``values`` (a 1-D array or sequence of numbers) as a list of Python floats, for scalar
    arithmetic in per-tick code."""
    if isinstance(values, np.ndarray) and values.dtype == np.float64:
        return values.tolist()
    return [float(value) for value in values]


def cross3(a: Sequence[float], b: Sequence[float]) -> list[float]:
    """a x b for 3-vectors of floats (np.cross costs ~10x more on single vectors)."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def rotation_matrix(quaternion_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (x, y, z, w): body -> parent frame."""
    x, y, z, w = as_floats(quaternion_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rot_x(angle: float) -> np.ndarray:
    """R_x(angle) (3, 3), rotation about x, rad."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    """R_y(angle) (3, 3), rotation about y, rad."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def body_z_axes(quaternions_xyzw: np.ndarray) -> np.ndarray:
    """Body z axis in the parent frame (third column of R), (..., 3), of quaternions (..., 4) (x, y, z, w),
    normalised first."""
    q = np.asarray(quaternions_xyzw, dtype=float)
    x, y, z, w = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)], axis=-1)


def cos_tilt(quaternion_xyzw) -> float:
    """Cosine of the angle between the body z axis and the world vertical, R[2, 2] of a unit quaternion
    (x, y, z, w); Python floats, for per-tick use."""
    x, y = float(quaternion_xyzw[0]), float(quaternion_xyzw[1])
    return 1.0 - 2.0 * (x * x + y * y)


def tilt_angle(quaternion_xyzw: np.ndarray):
    """Angle between the body z axis and the world vertical, rad, of unit quaternions (..., 4)
    (x, y, z, w): a float for one quaternion, an array (N,) for (N, 4)."""
    q = np.asarray(quaternion_xyzw, dtype=float)
    if q.ndim == 1:
        x, y = q[:2].tolist()
        return math.acos(min(max(1.0 - 2.0 * (x * x + y * y), -1.0), 1.0))   # R[2, 2]
    x, y = q[..., 0], q[..., 1]
    return np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0))


def yaw_angle(quaternion_xyzw) -> float:
    """Heading of the body x axis in the world x-y plane (rotation about world z), rad, of a unit
    quaternion (x, y, z, w): atan2(R[1, 0], R[0, 0])."""
    x, y, z, w = as_floats(quaternion_xyzw)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_angles(quaternions_xyzw: np.ndarray) -> np.ndarray:
    """:func:`yaw_angle` of (N, 4) quaternions, (N,) rad."""
    x, y, z, w = np.asarray(quaternions_xyzw, dtype=float).T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
