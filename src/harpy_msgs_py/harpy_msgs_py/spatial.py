"""Small rotation helpers shared by the cores (numpy only). Quaternions are (x, y, z, w)."""

from __future__ import annotations

import numpy as np


def rotation_matrix(quaternion_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (x, y, z, w): body -> parent frame."""
    x, y, z, w = quaternion_xyzw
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


def tilt_angle(quaternion_xyzw: np.ndarray) -> float:
    """Angle between the body z axis and the world vertical, rad."""
    return float(np.arccos(np.clip(rotation_matrix(quaternion_xyzw)[2, 2], -1.0, 1.0)))
