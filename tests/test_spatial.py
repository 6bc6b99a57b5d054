"""Rotation helpers against rotations built independently (axis-angle quaternions and the
elementary rotation matrices R_x, R_y, R_z)."""

import math

import numpy as np

from harpy_msgs_py.spatial import (body_z_axes, cos_tilt, rot_x, rot_y, rotation_matrix, tilt_angle,
                                   yaw_angle, yaw_angles)


def _about(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.append(math.sin(angle / 2) * axis, math.cos(angle / 2))


def _rot_z(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_tilt_of_a_roll_or_pitch_rotation_is_its_angle_and_yaw_is_no_tilt():
    angles = np.radians([0.0, 10.0, 90.0, 170.0])
    rolls = np.array([_about((1, 0, 0), a) for a in angles])
    np.testing.assert_allclose(tilt_angle(rolls), angles, atol=1e-9)
    for angle in angles:
        assert math.isclose(tilt_angle(_about((0, 1, 0), angle)), angle, abs_tol=1e-7)
        assert math.isclose(cos_tilt(_about((0, 1, 0), angle)), math.cos(angle), abs_tol=1e-12)
        assert math.isclose(tilt_angle(_about((0, 0, 1), angle)), 0.0, abs_tol=1e-7)
    assert isinstance(tilt_angle(rolls[1]), float)


def test_yaw_of_z_y_x_rotation_is_the_z_angle():
    # R = R_z(yaw) R_y(pitch) R_x(roll): the heading of the body x axis is yaw for |pitch| < 90 deg.
    rng = np.random.default_rng(3)
    quaternions, yaws = [], []
    for _ in range(20):
        yaw, pitch, roll = rng.uniform(-3.1, 3.1), rng.uniform(-1.4, 1.4), rng.uniform(-3.1, 3.1)
        q = _quaternion_of(_rot_z(yaw) @ rot_y(pitch) @ rot_x(roll))
        assert math.isclose(yaw_angle(q), yaw, abs_tol=1e-9)
        quaternions.append(q)
        yaws.append(yaw)
    np.testing.assert_allclose(yaw_angles(np.array(quaternions)), yaws, atol=1e-9)


def test_rotation_matrix_is_rodrigues_of_the_axis_angle_for_arrays_lists_and_tuples():
    # R = I + sin(a) K + (1 - cos(a)) K^2, K the cross-product matrix of the unit axis.
    rng = np.random.default_rng(5)
    for _ in range(10):
        axis, angle = rng.normal(size=3), rng.uniform(-3.0, 3.0)
        x, y, z = axis / np.linalg.norm(axis)
        k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
        expected = np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * k @ k
        q = _about(axis, angle)
        for given in (q, q.tolist(), tuple(q.tolist())):
            np.testing.assert_allclose(rotation_matrix(given), expected, atol=1e-12)
        np.testing.assert_allclose(rotation_matrix(q.astype(np.float32)), expected, atol=1e-6)


def test_body_z_axes_are_the_third_column_of_r_even_unnormalised():
    rng = np.random.default_rng(4)
    quaternions = rng.normal(size=(10, 4))
    expected = [rotation_matrix(q / np.linalg.norm(q))[:, 2] for q in quaternions]
    np.testing.assert_allclose(body_z_axes(quaternions), expected, atol=1e-12)


def _quaternion_of(matrix):
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method, largest pivot)."""
    trace = np.trace(matrix)
    pivots = [trace, matrix[0, 0], matrix[1, 1], matrix[2, 2]]
    k = int(np.argmax(pivots))
    if k == 0:
        w = 0.5 * math.sqrt(1.0 + trace)
        q = [(matrix[2, 1] - matrix[1, 2]) / (4 * w), (matrix[0, 2] - matrix[2, 0]) / (4 * w),
             (matrix[1, 0] - matrix[0, 1]) / (4 * w), w]
    else:
        i = k - 1
        j, m = (i + 1) % 3, (i + 2) % 3
        v = [0.0, 0.0, 0.0]
        v[i] = 0.5 * math.sqrt(1.0 + 2 * matrix[i, i] - trace)
        v[j] = (matrix[j, i] + matrix[i, j]) / (4 * v[i])
        v[m] = (matrix[m, i] + matrix[i, m]) / (4 * v[i])
        q = v + [(matrix[m, j] - matrix[j, m]) / (4 * v[i])]
    return np.array(q)
