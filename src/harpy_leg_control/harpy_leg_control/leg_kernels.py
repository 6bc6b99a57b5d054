"""Compiled (numba) kernels of the leg controller's tick (:mod:`harpy_leg_control.leg_control`): both
feet's kinematics, the swing leg's joint targets and torques, the stance leg's torques and the
friction cone. They follow the scalar Python they replace operation by operation (same formulas,
same order; where the code before them used a numpy matrix product, a matrix product here too,
which numba hands to the same BLAS routine), so that the controller's results stay those of the
recordings bit for bit (tests/test_kernels.py checks each against its plain-Python definition,
``kernel.py_func``). The friction cone's norm stays in Python (:func:`math.hypot`, whose rounding
the compiled hypot does not always share).

Frames as in the controller: R_B (``rotation``) base_link -> odom; positions m, velocities m/s,
angles rad, torques N m; joint slices (3,) per leg in JOINT_NAMES order; outputs go into
caller-owned arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


from harpy_leg_control.kernel_types import FLOAT, IN1, IN2, OUT1, OUT2, OUT3
from harpy_leg_control.kinematics_kernels import IK_SOLVED, foot_kinematics, inverse_kinematics, mass_matrix

SWING_SOLVED, SWING_CLIPPED, SWING_UNREACHABLE = 0, 1, 2
"""Outcomes of :func:`swing_targets`: IK of the reference, of a point towards the current foot
(an IK clip), or of none."""


@njit((IN2, IN1, IN2, IN1, OUT2, OUT3, OUT2, OUT2), cache=True)
def feet(legs: np.ndarray, q: np.ndarray, rotation: np.ndarray, base_position: np.ndarray,
         positions: np.ndarray, jacobians: np.ndarray, relative: np.ndarray, odom: np.ndarray) -> None:
    """Both feet (rows left, right): base_link positions (2, 3) and Jacobians (2, 3, 3) at ``q``
    (6,), the base -> foot vectors in odom axes R p_F (2, 3) and the odom positions p_B + R p_F."""
    rotation = np.ascontiguousarray(rotation)
    for leg in range(2):
        foot_kinematics(legs[leg], q, 3 * leg, positions[leg], jacobians[leg])
        relative[leg] = rotation @ np.ascontiguousarray(positions[leg])    # numpy's product (module docstring)
        for i in range(3):
            odom[leg, i] = base_position[i] + relative[leg, i]


@njit((IN2, FLOAT, FLOAT, FLOAT, OUT1), cache=True)
def _to_base(r: np.ndarray, x: float, y: float, z: float, out: np.ndarray) -> None:
    """R^T (x, y, z) (odom -> base_link) into ``out``."""
    for i in range(3):
        out[i] = r[0, i] * x + r[1, i] * y + r[2, i] * z


@njit((IN2, FLOAT, FLOAT, FLOAT, OUT1), cache=True)
def solve3(matrix: np.ndarray, x: float, y: float, z: float, out: np.ndarray) -> bool:
    """``out`` with matrix @ out = (x, y, z) by Cramer's rule; False (``out`` untouched) when
    |det| <= 1e-12 or not finite (:func:`harpy_leg_control.leg_control._solve3`)."""
    a, b, c = matrix[0, 0], matrix[0, 1], matrix[0, 2]
    d, e, f = matrix[1, 0], matrix[1, 1], matrix[1, 2]
    g, h, i = matrix[2, 0], matrix[2, 1], matrix[2, 2]
    cof0, cof1, cof2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * cof0 + b * cof1 + c * cof2
    if not abs(det) > 1e-12:
        return False
    yi_fz, dz_yg = y * i - f * z, d * z - y * g
    out[0] = (x * cof0 - b * yi_fz + c * (y * h - e * z)) / det
    out[1] = (a * yi_fz + x * cof1 + c * dz_yg) / det
    out[2] = (a * (e * z - y * h) - b * dz_yg + x * cof2) / det
    return True


@njit((FLOAT,), cache=True)
def minimum_jerk(s: float) -> tuple[float, float]:
    """b(s) = 10 s^3 - 15 s^4 + 6 s^5 on [0, 1] and db/ds (zero velocity and acceleration at ends)."""
    s = min(max(s, 0.0), 1.0)
    s2 = s * s
    return s2 * s * (10.0 - 15.0 * s + 6.0 * s2), 30.0 * s2 * (1.0 - s) * (1.0 - s)


@njit((FLOAT, FLOAT, IN1, IN1, FLOAT, OUT1, OUT1), cache=True)
def swing_reference(phase: float, period_s: float, lift_off: np.ndarray, target: np.ndarray, apex_m: float,
                    position: np.ndarray, velocity: np.ndarray) -> None:
    """:func:`harpy_leg_control.leg_control.swing_reference` into ``position`` and ``velocity`` (odom)."""
    s = min(max(phase, 0.0), 1.0)
    b, db = minimum_jerk(s)
    one_minus = 1.0 - s
    bump = 16.0 * apex_m * s * s * one_minus * one_minus
    dbump = 32.0 * apex_m * s * one_minus * (1.0 - 2.0 * s)
    rate = db / period_s
    for i in range(3):
        delta = target[i] - lift_off[i]
        position[i] = lift_off[i] + b * delta
        velocity[i] = 0.0 if phase >= 1.0 else rate * delta
    position[2] += bump
    if phase < 1.0:
        velocity[2] += dbump / period_s


@njit((IN1, FLOAT, FLOAT, IN1, IN1, FLOAT, IN2, IN1, IN1, IN1, IN1, IN2, OUT1, OUT1), cache=True)
def swing_targets(leg: np.ndarray, phase: float, period_s: float, lift_off: np.ndarray, target: np.ndarray,
                  apex_m: float, r: np.ndarray, base_position: np.ndarray, base_velocity: np.ndarray,
                  omega: np.ndarray, foot_now: np.ndarray, jacobian: np.ndarray, q_des: np.ndarray,
                  qd_des: np.ndarray) -> int:
    """The swing leg's joint targets: the reference at ``phase`` in base_link, its IK into ``q_des``
    (towards ``foot_now`` where out of reach) and its joint velocities J^-1 (R^T (v_ref - v_B) -
    omega x p_des) into ``qd_des`` (zero where J is singular). ``leg``: the leg's constants
    (:func:`kinematics_kernels.leg_constants`). Returns SWING_*."""
    ref_p, ref_v = np.empty(3), np.empty(3)
    swing_reference(phase, period_s, lift_off, target, apex_m, ref_p, ref_v)
    foot_des, rate = np.empty(3), np.empty(3)
    _to_base(r, ref_p[0] - base_position[0], ref_p[1] - base_position[1], ref_p[2] - base_position[2], foot_des)
    _to_base(r, ref_v[0] - base_velocity[0], ref_v[1] - base_velocity[1], ref_v[2] - base_velocity[2], rate)
    vx = rate[0] - (omega[1] * foot_des[2] - omega[2] * foot_des[1])
    vy = rate[1] - (omega[2] * foot_des[0] - omega[0] * foot_des[2])
    vz = rate[2] - (omega[0] * foot_des[1] - omega[1] * foot_des[0])
    outcome = SWING_SOLVED
    if inverse_kinematics(leg, foot_des[0], foot_des[1], foot_des[2], q_des) != IK_SOLVED:
        outcome = SWING_UNREACHABLE
        for fraction in (0.5, 0.25, 0.0):
            point = np.empty(3)
            for i in range(3):
                point[i] = foot_now[i] + fraction * (foot_des[i] - foot_now[i])
            if inverse_kinematics(leg, point[0], point[1], point[2], q_des) == IK_SOLVED:
                outcome = SWING_CLIPPED
                break
    if not solve3(jacobian, vx, vy, vz, qd_des):
        qd_des[0], qd_des[1], qd_des[2] = 0.0, 0.0, 0.0          # singular: no feed-forward
    return outcome


@njit((IN1, IN2, FLOAT, FLOAT, IN1, IN1, IN1, IN1, OUT1, OUT1), cache=True)
def swing_torques(inertia: np.ndarray, links: np.ndarray, stiffness: float, damping: float, q_des: np.ndarray,
                  qd_des: np.ndarray, q: np.ndarray, qd: np.ndarray, acceleration: np.ndarray,
                  torques: np.ndarray) -> None:
    """Joint accelerations of the error dynamics stiffness (q_des - q) + damping (qd_des - qd) into
    ``acceleration`` and the swing torques M(q) a into ``torques`` (3,) (``inertia``, ``links``:
    :func:`kinematics_kernels.mass_matrix`'s constants)."""
    for i in range(3):
        acceleration[i] = stiffness * (q_des[i] - q[i]) + damping * (qd_des[i] - qd[i])
    mass = np.empty((3, 3))
    mass_matrix(inertia, links, q[1], q[2], mass)
    for i in range(3):
        torques[i] = mass[i, 0] * acceleration[0] + mass[i, 1] * acceleration[1] + mass[i, 2] * acceleration[2]


@njit((IN1, IN2, IN1, IN1, IN1, IN1, IN2, IN1, IN1, FLOAT, FLOAT, FLOAT, OUT1), cache=True)
def stance_torques(gains: np.ndarray, r: np.ndarray, base_position: np.ndarray, omega: np.ndarray,
                   com_position: np.ndarray, foot: np.ndarray, jacobian: np.ndarray, qd: np.ndarray,
                   foot_relative: np.ndarray, vertical_thrust: float, roll: float, pitch: float,
                   torques: np.ndarray) -> None:
    """Stance leg torques (3,) into ``torques``: the VLIP leg force towards the CoM holding the
    height (tau = -J^T f) plus the torso's roll and pitch on the stance hip. ``gains``: weight m g,
    height kp, kd, target height, foot radius, minimum leg height, roll kp, kd, pitch kp, kd,
    pitch reference. ``foot``/``jacobian``: the stance foot in base_link and its J; ``qd`` its
    joint rates; ``foot_relative``: base -> stance foot in odom axes."""
    weight, height_kp, height_kd, height_ref, radius, min_leg_height = (gains[0], gains[1], gains[2], gains[3],
                                                                         gains[4], gains[5])
    cx = omega[1] * foot[2] - omega[2] * foot[1]
    cy = omega[2] * foot[0] - omega[0] * foot[2]
    cz = omega[0] * foot[1] - omega[1] * foot[0]
    v0 = jacobian[0, 0] * qd[0] + jacobian[0, 1] * qd[1] + jacobian[0, 2] * qd[2] + cx
    v1 = jacobian[1, 0] * qd[0] + jacobian[1, 1] * qd[1] + jacobian[1, 2] * qd[2] + cy
    v2 = jacobian[2, 0] * qd[0] + jacobian[2, 1] * qd[1] + jacobian[2, 2] * qd[2] + cz
    foot_vel_z = r[2, 0] * v0 + r[2, 1] * v1 + r[2, 2] * v2                         # world z
    height = radius - foot_relative[2]
    vertical = weight - vertical_thrust + height_kp * (height_ref - height) + height_kd * foot_vel_z
    vertical = max(vertical, 0.0)
    line_x = com_position[0] - base_position[0] - foot_relative[0]                   # stance foot -> CoM
    line_y = com_position[1] - base_position[1] - foot_relative[1]
    line_z = com_position[2] - base_position[2] - foot_relative[2]
    if line_z < min_leg_height:                                  # CoM not above the foot: push up only
        line_x, line_y, line_z = 0.0, 0.0, 1.0
    scale = vertical / line_z
    force = np.empty(3)
    _to_base(r, scale * line_x, scale * line_y, scale * line_z, force)     # ground reaction, base_link
    for i in range(3):                                                     # tau = -J^T f
        torques[i] = -(jacobian[0, i] * force[0] + jacobian[1, i] * force[1] + jacobian[2, i] * force[2])
    torques[0] += gains[6] * roll + gains[7] * omega[0]
    torques[1] += gains[8] * (pitch - gains[10]) + gains[9] * omega[1]


@njit((IN2, IN2, IN1, OUT1), cache=True)
def stance_foot_force(r: np.ndarray, jacobian: np.ndarray, torques: np.ndarray, force: np.ndarray) -> bool:
    """The stance foot's ground force f = -J^-T tau in odom axes (R_B ``r`` applied) into ``force`` for
    the stance ``torques`` (3,); False (``force`` untouched) where J is singular."""
    force_b = np.empty(3)
    if not solve3(np.ascontiguousarray(jacobian.T), -torques[0], -torques[1], -torques[2], force_b):
        return False
    for i in range(3):
        force[i] = r[i, 0] * force_b[0] + r[i, 1] * force_b[1] + r[i, 2] * force_b[2]
    return True


@njit((IN2, IN2, FLOAT, FLOAT, FLOAT, OUT1), cache=True)
def stance_torques_of_force(r: np.ndarray, jacobian: np.ndarray, f_x: float, f_y: float, f_z: float,
                            torques: np.ndarray) -> None:
    """The stance ``torques`` (3,) tau = -J^T R^T f that make the foot's ground force f (odom axes)."""
    force = np.empty(3)
    _to_base(r, f_x, f_y, f_z, force)
    for i in range(3):
        torques[i] = -(jacobian[0, i] * force[0] + jacobian[1, i] * force[1] + jacobian[2, i] * force[2])


@njit((IN1,), cache=True)
def _finite(values: np.ndarray) -> bool:
    for value in values:
        if not math.isfinite(value):
            return False
    return True


@njit((IN1,) * 7, cache=True)
def finite7(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, e: np.ndarray, f: np.ndarray,
            g: np.ndarray) -> bool:
    """True if every value of the seven (1-D float64) arrays is finite (the largest floats included):
    the controller's check of the joints and the base."""
    return _finite(a) and _finite(b) and _finite(c) and _finite(d) and _finite(e) and _finite(f) and _finite(g)


@njit((IN1, IN1), cache=True)
def finite2(a: np.ndarray, b: np.ndarray) -> bool:
    """True if every value of both (1-D float64) arrays is finite: the check of a given CoM."""
    return _finite(a) and _finite(b)


@njit((IN1, IN2), cache=True)
def finite_command(effort: np.ndarray, forces: np.ndarray) -> bool:
    """True if the joint torques (6,) and the thruster forces (2, 3) are all finite."""
    if not _finite(effort):
        return False
    for row in range(forces.shape[0]):
        if not _finite(forces[row]):
            return False
    return True

