"""Compiled (numba) kernels of the leg kinematics (:mod:`harpy_leg_control.kinematics`, eqs. 1-2)
and the whole-body CoM, for the estimator and the leg controller, which call them every tick.

They compute the same IEEE operations in the same order as the scalar Python they replace (numba
does not contract a * b + c into a fused multiply-add, and its cos/sin are the C library's), so the
results match it to the last bit; tests/test_kernels.py checks each against its plain-Python
definition (``kernel.py_func``). Compiled once per machine, cached on disk (``cache=True``).

Model constants come as float64 arrays (see :func:`leg_constants`, :meth:`WholeBodyCom`), joints
``q`` (6,) in JOINT_NAMES order (left gamma_h, phi_h, phi_k, then right), rad; outputs are written
into caller-owned arrays. Everything in base_link unless stated, m, m/rad.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


from harpy_msgs_py.model import HarpyModel
from harpy_leg_control.kernel_types import FLOAT, IN1, IN2, INT, OUT1, OUT2


def leg_constants(model: HarpyModel) -> np.ndarray:
    """(2, 8) per leg: l1^B (3), l2^P (3), l4a (tibia), l3 + l4b (femur + tarsus), m."""
    upper = model.femur_length + model.tarsus_length
    return np.array([[*model.hip_frontal_offset[leg].tolist(), *model.hip_sagittal_offset[leg].tolist(),
                      model.tibia_length, upper] for leg in range(2)])


@njit((IN1, IN1, INT, OUT1, OUT2), cache=True)
def foot_kinematics(c: np.ndarray, q: np.ndarray, first: int, position: np.ndarray,
                    jacobian: np.ndarray) -> None:
    """p_F (3,) into ``position`` and d p_F / d q (3, 3) into ``jacobian`` of the leg of constants
    ``c`` (a row of :func:`leg_constants`) at the joints ``q[first:first + 3]``
    (:func:`harpy_leg_control.kinematics.foot_position_and_jacobian`)."""
    gamma_h, phi_h, phi_k = q[first], q[first + 1], q[first + 2]
    cg, sg = math.cos(gamma_h), math.sin(gamma_h)
    ch, sh = math.cos(phi_h), math.sin(phi_h)
    ck, sk = math.cos(phi_k), math.sin(phi_k)
    l4a = c[6]
    vx, vz = -l4a * ck, -(c[7] + l4a * sk)
    wx, wz = ch * vx + sh * vz, -sh * vx + ch * vz                 # R_y(phi_h) v
    bx, by, bz = c[3] + wx, c[4], c[5] + wz
    ux, uz = -sh * vx + ch * vz, -ch * vx - sh * vz                # dR_y/dphi_h v
    dvx, dvz = l4a * sk, -l4a * ck                                  # d l4^K / d phi_k
    ex, ez = ch * dvx + sh * dvz, -sh * dvx + ch * dvz
    position[0] = c[0] + bx
    position[1] = c[1] + cg * by - sg * bz
    position[2] = c[2] + sg * by + cg * bz
    jacobian[0, 0], jacobian[0, 1], jacobian[0, 2] = 0.0, ux, ex
    jacobian[1, 0], jacobian[1, 1], jacobian[1, 2] = -sg * by - cg * bz, -sg * uz, -sg * ez
    jacobian[2, 0], jacobian[2, 1], jacobian[2, 2] = cg * by - sg * bz, cg * uz, cg * ez


@njit((IN1, IN1, OUT1, OUT2), cache=True)
def whole_body_com(constants: np.ndarray, q: np.ndarray, com: np.ndarray, jacobian: np.ndarray) -> None:
    """Whole-body CoM (3,) into ``com`` and d CoM / d q (3, 6) into ``jacobian`` at the joints
    ``q`` (:meth:`harpy_leg_control.kinematics.WholeBodyCom.__call__`). ``constants``: m_leg, c2,
    s_z0, tibia weight, l4a, total mass, the thrusters' weighted mount sum (3), then per leg l1 (3)
    and l2 (3) (:meth:`WholeBodyCom.__init__` builds it)."""
    m_leg, c2, s_z0, tibia_weight, l4a, total = (constants[0], constants[1], constants[2], constants[3],
                                                 constants[4], constants[5])
    w0, w1, w2 = constants[6], constants[7], constants[8]
    for leg in range(2):
        gamma_h, phi_h, phi_k = q[3 * leg], q[3 * leg + 1], q[3 * leg + 2]
        cg, sg = math.cos(gamma_h), math.sin(gamma_h)
        ch, sh = math.cos(phi_h), math.sin(phi_h)
        ck, sk = math.cos(phi_k), math.sin(phi_k)
        sx, sz = -tibia_weight * l4a * ck, s_z0 - tibia_weight * l4a * sk
        dsx, dsz = tibia_weight * l4a * sk, -tibia_weight * l4a * ck
        base = 9 + 6 * leg
        l1x, l1y, l1z = constants[base], constants[base + 1], constants[base + 2]
        l2x, l2y, l2z = constants[base + 3], constants[base + 4], constants[base + 5]
        hx = c2 * l2x + ch * sx + sh * sz
        hy = c2 * l2y
        hz = c2 * l2z - sh * sx + ch * sz
        dhx_h, dhz_h = -sh * sx + ch * sz, -ch * sx - sh * sz
        dhx_k, dhz_k = ch * dsx + sh * dsz, -sh * dsx + ch * dsz
        w0 += m_leg * l1x + hx
        w1 += m_leg * l1y + cg * hy - sg * hz
        w2 += m_leg * l1z + sg * hy + cg * hz
        column = 3 * leg
        jacobian[0, column], jacobian[0, column + 1], jacobian[0, column + 2] = 0.0, dhx_h, dhx_k
        jacobian[1, column], jacobian[1, column + 1], jacobian[1, column + 2] = \
            -sg * hy - cg * hz, -sg * dhz_h, -sg * dhz_k
        jacobian[2, column], jacobian[2, column + 1], jacobian[2, column + 2] = \
            cg * hy - sg * hz, cg * dhz_h, cg * dhz_k
    com[0], com[1], com[2] = w0 / total, w1 / total, w2 / total
    for row in range(3):
        for column in range(6):
            jacobian[row, column] = jacobian[row, column] / total


@njit((IN1, IN2, IN1, IN1, IN1, IN1, IN1, OUT1, OUT1), cache=True)
def com_state(constants: np.ndarray, rotation: np.ndarray, base_position: np.ndarray,
              base_velocity: np.ndarray, omega: np.ndarray, q: np.ndarray, q_dot: np.ndarray,
              position: np.ndarray, velocity: np.ndarray) -> None:
    """Whole-body CoM position p + R c_B(q) and velocity v + R (omega x c_B + J_c(q) q_dot) into
    ``position`` and ``velocity`` (odom, m and m/s) from the base's (odom; ``omega`` base_link,
    rad/s; ``rotation`` R_B) (:meth:`harpy_leg_control.kinematics.WholeBodyCom.com_state`)."""
    com = np.empty(3)
    jacobian = np.empty((3, 6))
    whole_body_com(constants, q, com, jacobian)
    turning = (omega[1] * com[2] - omega[2] * com[1], omega[2] * com[0] - omega[0] * com[2],
               omega[0] * com[1] - omega[1] * com[0])
    rate = np.empty(3)
    for i in range(3):
        rate[i] = (turning[i] + jacobian[i, 0] * q_dot[0] + jacobian[i, 1] * q_dot[1] + jacobian[i, 2] * q_dot[2]
                   + jacobian[i, 3] * q_dot[3] + jacobian[i, 4] * q_dot[4] + jacobian[i, 5] * q_dot[5])
    for i in range(3):
        position[i] = base_position[i] + rotation[i, 0] * com[0] + rotation[i, 1] * com[1] + rotation[i, 2] * com[2]
        velocity[i] = base_velocity[i] + rotation[i, 0] * rate[0] + rotation[i, 1] * rate[1] + rotation[i, 2] * rate[2]


IK_SOLVED, IK_TOO_CLOSE, IK_OUT_OF_REACH = 0, 1, 2
"""Outcomes of :func:`inverse_kinematics`."""


@njit((FLOAT,), cache=True)
def _remainder_tau(x: float) -> float:
    """math.remainder(x, 2 pi) for the angle differences of :func:`inverse_kinematics` (|x| < 4 pi):
    x minus the nearest multiple of 2 pi, ties to the even multiple; exact, as IEEE remainder is."""
    tau = 2.0 * math.pi
    quotient = x / tau
    n = math.floor(quotient + 0.5)
    if n - quotient == 0.5 and n % 2.0 != 0.0:          # a tie: the even multiple
        n -= 1.0
    return x - n * tau


@njit((IN1, FLOAT, FLOAT, FLOAT, OUT1), cache=True)
def inverse_kinematics(c: np.ndarray, fx: float, fy: float, fz: float, q: np.ndarray) -> int:
    """Joint values (3,) into ``q`` that put the foot of the leg of constants ``c`` (a row of
    :func:`leg_constants`) at (fx, fy, fz) (base frame, m); the outcome (IK_*; ``q`` is only written
    when solved). :func:`harpy_leg_control.kinematics.inverse_kinematics` documents the closed form."""
    tx, ty, tz = fx - c[0], fy - c[1], fz - c[2]
    ox, oy, oz = c[3], c[4], c[5]
    radial_sq = ty * ty + tz * tz - oy * oy
    if not radial_sq > 0.0:
        return IK_TOO_CLOSE
    plane_z = -math.sqrt(radial_sq)     # foot below the hip in the leg plane
    gamma_h = _remainder_tau(math.atan2(tz, ty) - math.atan2(plane_z, oy))
    sagittal_x, sagittal_z = tx - ox, plane_z - oz
    tibia, upper = c[6], c[7]
    distance_sq = sagittal_x * sagittal_x + sagittal_z * sagittal_z
    sin_phi_k = (distance_sq - tibia * tibia - upper * upper) / (2.0 * tibia * upper)
    if not -1.0 <= sin_phi_k <= 1.0:
        return IK_OUT_OF_REACH
    phi_k = math.asin(sin_phi_k)
    leg_x = -tibia * math.cos(phi_k)
    leg_z = -(upper + tibia * sin_phi_k)
    q[0] = gamma_h
    q[1] = _remainder_tau(math.atan2(sagittal_x, sagittal_z) - math.atan2(leg_x, leg_z))
    q[2] = phi_k
    return IK_SOLVED


@njit((IN1, IN2, FLOAT, FLOAT, OUT2), cache=True)
def mass_matrix(c: np.ndarray, links: np.ndarray, phi_h: float, phi_k: float, out: np.ndarray) -> None:
    """The swing leg's joint-space mass matrix (3, 3), kg m^2, into ``out``
    (:meth:`harpy_leg_control.kinematics.LegInertia.mass_matrix`). ``c``: hip M00 term, l2 (3), l3,
    l4a, l4b; ``links`` (4, 4): mass and principal inertia (x, y, z) of femur, tibia, tarsus, foot."""
    m00, l2z, c_y = c[0], c[3], c[2]
    l3, l4a, l4b = c[4], c[5], c[6]
    ch, sh, ck, sk = math.cos(phi_h), math.sin(phi_h), math.cos(phi_k), math.sin(phi_k)
    lower_x, lower_ex, lower_ez = -l4a * ck, l4a * sk, -l4a * ck
    m01, m02, m11, m12, m22 = 0.0, 0.0, 0.0, 0.0, 0.0
    for link in range(4):
        if link == 0:
            fx, fz, ex_f, ez_f, angle = 0.0, -0.5 * l3, 0.0, 0.0, phi_h
        elif link == 1:
            fx, fz, angle = -0.5 * l4a * ck, -l3 - 0.5 * l4a * sk, phi_h - phi_k
            ex_f, ez_f = 0.5 * l4a * sk, -0.5 * l4a * ck
        elif link == 2:
            fx, fz, ex_f, ez_f, angle = lower_x, -l3 - l4a * sk - 0.5 * l4b, lower_ex, lower_ez, phi_h
        else:
            fx, fz, ex_f, ez_f, angle = lower_x, -l3 - l4a * sk - l4b, lower_ex, lower_ez, phi_h
        mass, i_xx, i_yy, i_zz = links[link, 0], links[link, 1], links[link, 2], links[link, 3]
        d_x, d_z = ch * fx + sh * fz, -sh * fx + ch * fz
        e_x, e_z = ch * ex_f + sh * ez_f, -sh * ex_f + ch * ez_f
        c_z = l2z + d_z
        ca, sa = math.cos(angle), math.sin(angle)
        m00 += mass * (c_y * c_y + c_z * c_z) + ca * ca * i_xx + sa * sa * i_zz
        m01 -= mass * c_y * d_x
        m02 += mass * c_y * e_z
        m11 += mass * (d_x * d_x + d_z * d_z) + i_yy
        m12 += mass * (d_z * e_x - d_x * e_z)
        m22 += mass * (e_x * e_x + e_z * e_z)
        if link == 1:                                   # the tibia turns at -phi_k about y
            m12 -= i_yy
            m22 += i_yy
    out[0, 0], out[0, 1], out[0, 2] = m00, m01, m02
    out[1, 0], out[1, 1], out[1, 2] = m01, m11, m12
    out[2, 0], out[2, 1], out[2, 2] = m02, m12, m22
