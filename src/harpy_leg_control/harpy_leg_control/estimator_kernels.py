"""Compiled (numba) kernels of the state estimator's tick (:mod:`harpy_leg_control.estimator`):
leg odometry, the Kalman prediction and the Kalman update, on preallocated float64 arrays.

State x (12,) = [p, v, p_F,left, p_F,right] in odom, covariance P (12, 12). The measurement matrix
H of every set of contact feet has at most two non-zero entries per row, +1 and -1, so it is given
as two column indices per row (``plus``, ``minus``; -1: none): (H x)_i = x[plus_i] - x[minus_i].
P H^T and H P H^T are then differences of entries of P, which is exactly what the dense products
give (their other terms are zeros). The rest keeps the dense code's operations: the gain from the
same LAPACK routine (gesv, LU with partial pivoting) on S K^T = H P, and every matrix product that
numpy computed (the rotations, J q_dot, the products with K) as a matrix product here too, which
numba hands to the same BLAS routines: the results are numpy's to the last bit, so a closed-loop
run (where last-bit differences grow) is that of the code before the kernels.
tests/test_kernels.py checks each kernel against its plain-Python definition.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


from harpy_leg_control.kernel_types import BOOL, FLAGS, FLOAT, IN1, IN2, INDICES, OUT1, OUT2
from harpy_leg_control.kinematics_kernels import foot_kinematics

ODOMETRY_ROWS = 7
"""Rows of :func:`leg_odometry`'s output: relative foot positions (2), velocities from the feet (2),
rolling velocities (2), acceleration (1)."""


@njit((IN2, IN2, IN1, IN1, IN1, IN1, FLOAT, FLOAT, BOOL, OUT2), cache=True)
def leg_odometry(legs: np.ndarray, rotation: np.ndarray, omega: np.ndarray, q: np.ndarray, q_dot: np.ndarray,
                 specific_force: np.ndarray, gravity_z: float, radius: float, rolling_feet: bool,
                 out: np.ndarray) -> None:
    """Per leg, in odom, into ``out`` (7, 3): rows 0-1 the relative foot positions R r_i(q) (m), 2-3
    the base velocities v_roll,i - R (omega x r_i + J_i(q) q_dot_i) a contact foot implies, 4-5 the
    rolling velocities v_roll,i = omega_F,i x (radius e_z) (zero without ``rolling_feet``), m/s; row 6
    the acceleration R f + (0, 0, gravity_z), m/s^2. ``legs``: :func:`kinematics_kernels.leg_constants`;
    ``omega`` (rad/s) and ``specific_force`` (m/s^2) base_link; ``q``, ``q_dot`` (6,)."""
    rotation = np.ascontiguousarray(rotation)       # (the BLAS calls of '@' want contiguous operands)
    position = np.empty(3)
    jacobian = np.empty((3, 3))
    for leg in range(2):
        first = 3 * leg
        foot_kinematics(legs[leg], q, first, position, jacobian)
        r_dot = jacobian @ np.ascontiguousarray(q_dot[first:first + 3])                          # J_i(q) q_dot_i
        rate = np.array([omega[1] * position[2] - omega[2] * position[1] + r_dot[0],
                         omega[2] * position[0] - omega[0] * position[2] + r_dot[1],
                         omega[0] * position[1] - omega[1] * position[0] + r_dot[2]])   # omega x r + J q_dot
        out[leg] = rotation @ position
        rotated = rotation @ rate
        if rolling_feet:                 # the foot sphere turns with the femur (estimator docstring)
            gamma_h, qd0, qd1 = q[first], q_dot[first], q_dot[first + 1]
            foot_omega = rotation @ np.array([omega[0] + qd0, omega[1] + qd1 * math.cos(gamma_h),
                                              omega[2] + qd1 * math.sin(gamma_h)])
            out[4 + leg, 0], out[4 + leg, 1], out[4 + leg, 2] = foot_omega[1] * radius, -foot_omega[0] * radius, 0.0
        else:
            out[4 + leg, 0], out[4 + leg, 1], out[4 + leg, 2] = 0.0, 0.0, 0.0
        for i in range(3):
            out[2 + leg, i] = out[4 + leg, i] - rotated[i]
    out[6] = rotation @ np.ascontiguousarray(specific_force)
    out[6, 2] += gravity_z


@njit((OUT1, OUT2, FLOAT, IN1, IN2, FLAGS, IN1), cache=True)
def predict(state: np.ndarray, covariance: np.ndarray, dt: float, acceleration: np.ndarray,
            rolling: np.ndarray, contact: np.ndarray, noise_rates: np.ndarray) -> None:
    """Kalman prediction in place over ``dt`` s: p += v dt + a dt^2 / 2, v += a dt, contact feet
    (``contact`` (2,) bool) += v_roll dt (``rolling`` (2, 3)); P <- F P F^T + diag(noise_rates) dt
    with F = [[I, dt I], [0, I]] on (p, v)."""
    for axis in range(3):
        state[axis] += state[3 + axis] * dt + 0.5 * acceleration[axis] * dt * dt
        state[3 + axis] += acceleration[axis] * dt
    for leg in range(2):
        if contact[leg]:
            for axis in range(3):
                state[6 + 3 * leg + axis] += rolling[leg, axis] * dt
    size = state.size
    for row in range(3):
        for column in range(size):
            covariance[row, column] += dt * covariance[3 + row, column]
    for row in range(size):
        for column in range(3):
            covariance[row, column] += dt * covariance[row, 3 + column]
    for index in range(size):
        covariance[index, index] += noise_rates[index] * dt


@njit((IN1, IN2, IN1, INDICES, INDICES, IN1), cache=True)
def innovation(state: np.ndarray, covariance: np.ndarray, measured: np.ndarray, plus: np.ndarray,
               minus: np.ndarray, variances: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Innovation y = z - H x (rows,), P H^T (12, rows) and S = H P H^T + diag(variances) for the
    measurement ``measured`` of the model (``plus``, ``minus``) (module docstring)."""
    rows, size = measured.size, state.size
    residual = np.empty(rows)
    ph_t = np.empty((size, rows))
    for i in range(rows):
        a, b = plus[i], minus[i]
        residual[i] = measured[i] - (state[a] - state[b] if b >= 0 else state[a])
        for k in range(size):
            ph_t[k, i] = covariance[k, a] - covariance[k, b] if b >= 0 else covariance[k, a]
    s = np.empty((rows, rows))
    for i in range(rows):
        a, b = plus[i], minus[i]
        for j in range(rows):
            s[i, j] = ph_t[a, j] - ph_t[b, j] if b >= 0 else ph_t[a, j]
        s[i, i] += variances[i]
    return residual, ph_t, s


@njit((OUT1, OUT2, IN1, IN2, IN2), cache=True)
def apply_gain(state: np.ndarray, covariance: np.ndarray, residual: np.ndarray, ph_t: np.ndarray,
               s: np.ndarray) -> None:
    """Kalman update in place: K = P H^T S^-1 (from S K^T = H P, LU), x += K y, P <- sym(P - K H P)."""
    ph_t = np.ascontiguousarray(ph_t)
    gain = np.ascontiguousarray(np.linalg.solve(s, ph_t.T)).T          # (12, rows), laid out as numpy's
    state += gain @ np.ascontiguousarray(residual)
    covariance -= gain @ ph_t.T
    covariance[:, :] = 0.5 * (covariance + covariance.T)


@njit((IN2, FLOAT, INDICES), cache=True)
def measurement(odometry: np.ndarray, radius: float, contacts: np.ndarray) -> np.ndarray:
    """The leg odometry's measurement z: both relative foot positions (rows 0-1 of
    :func:`leg_odometry`'s output), then per contact foot (``contacts``: leg indices) the base velocity
    it implies (its row 2 + leg) and its centre's height above the ground, the foot ``radius`` (m)."""
    measured = np.empty(6 + 4 * contacts.size)
    for leg in range(2):
        for i in range(3):
            measured[3 * leg + i] = odometry[leg, i]
    for index in range(contacts.size):
        row = 6 + 4 * index
        for i in range(3):
            measured[row + i] = odometry[2 + contacts[index], i]
        measured[row + 3] = radius
    return measured


@njit((OUT1, OUT2, IN2, FLOAT, INDICES, INDICES, INDICES, IN1), cache=True)
def correct(state: np.ndarray, covariance: np.ndarray, odometry: np.ndarray, radius: float, contacts: np.ndarray,
            plus: np.ndarray, minus: np.ndarray, variances: np.ndarray) -> None:
    """The whole Kalman update with the leg odometry (:func:`measurement`, :func:`innovation`,
    :func:`apply_gain`) in one call, for updates without the slip test."""
    residual, ph_t, s = innovation(state, covariance, measurement(odometry, radius, contacts), plus, minus,
                                   variances)
    apply_gain(state, covariance, residual, ph_t, s)
