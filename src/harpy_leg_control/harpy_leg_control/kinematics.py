"""Leg kinematics of Harpy (paper eqs. 1-2), foot Jacobian, analytic inverse kinematics, whole-body CoM.

Everything here is in the base frame (base_link, origin at the torso centre); a world-frame point is
``p_B + R_B @ p``. Joint values per leg are ``q = (gamma_h, phi_h, phi_k)``: hip frontal (about x),
hip sagittal (about y), knee. Leg 0 is the left leg, leg 1 the right.

Eq. (1):  p_P = l1^B,   p_H = p_P + R_x(gamma_h) l2^P,   p_K = p_H + R_x(gamma_h) R_y(phi_h) l3^H
Eq. (2):  p_F = p_K + R_x(gamma_h) R_y(phi_h) l4^K(phi_k),
          l4^K = [-l4a cos(phi_k), 0, -(l4b + l4a sin(phi_k))]
          p_T = l_t^B
with l3^H = [0, 0, -l3]. The paper's eq. (2) also writes a factor R_y(phi_k) before l4^K; applied on
top of l4^K it would keep the tibia fixed and swing the tarsus, which is not the parallel linkage the
formula describes (the tarsus keeps the femur's orientation, the tibia turns with phi_k). l4^K is
therefore the knee-to-foot vector in the femur frame, which is what the simulation builds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harpy_msgs_py import spatial
from harpy_msgs_py.model import HarpyModel, box_inertia, cylinder_inertia, sphere_inertia
from harpy_msgs_py.samples import BaseState

from harpy_leg_control import kinematics_kernels as kernels


class WorkspaceError(ValueError):
    """A foot target outside the leg's reachable workspace."""


def l4_knee_to_foot(model: HarpyModel, phi_k: float) -> np.ndarray:
    """l4^K of eq. (2): knee -> foot in the femur frame, m."""
    return np.array([-model.tibia_length * np.cos(phi_k), 0.0,
                     -(model.tarsus_length + model.tibia_length * np.sin(phi_k))])


@dataclass(frozen=True)
class LegPoints:
    """Joint and foot positions of one leg in the base frame, m (eqs. 1-2)."""

    pelvis: np.ndarray   # p_P, hip frontal joint
    hip: np.ndarray      # p_H, hip sagittal joint
    knee: np.ndarray     # p_K
    foot: np.ndarray     # p_F, centre of the foot sphere (tarsus end)


def leg_points(model: HarpyModel, leg: int, q: np.ndarray) -> LegPoints:
    """Forward kinematics of leg ``leg`` at joint values ``q`` (3,), base frame."""
    gamma_h, phi_h, phi_k = q
    rot_x = spatial.rot_x(gamma_h)
    rot_xy = rot_x @ spatial.rot_y(phi_h)
    pelvis = model.hip_frontal_offset[leg].copy()                       # eq. (1)
    hip = pelvis + rot_x @ model.hip_sagittal_offset[leg]               # eq. (1)
    knee = hip + rot_xy @ np.array([0.0, 0.0, -model.femur_length])     # eq. (1)
    foot = knee + rot_xy @ l4_knee_to_foot(model, phi_k)                # eq. (2)
    return LegPoints(pelvis, hip, knee, foot)


def foot_position(model: HarpyModel, leg: int, q: np.ndarray) -> np.ndarray:
    """Foot position p_F (3,) of one leg in the base frame, m (eqs. 1-2; scalar form of
    :func:`leg_points`' foot)."""
    return foot_position_and_jacobian(model, leg, q)[0]


def foot_jacobian(model: HarpyModel, leg: int, q: np.ndarray) -> np.ndarray:
    """d p_F / d q (3, 3) of one leg in the base frame, m/rad; columns gamma_h, phi_h, phi_k."""
    return foot_position_and_jacobian(model, leg, q)[1]


def foot_position_and_jacobian(model: HarpyModel, leg: int, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """p_F (3,) and d p_F / d q (3, 3) of one leg in the base frame in one pass (eqs. 1-2), m and m/rad.

    The same quantities as :func:`foot_position` and :func:`foot_jacobian`, written out in scalars
    for the control loop (compiled: :func:`harpy_leg_control.kinematics_kernels.foot_kinematics`):
    with v = l3^H + l4^K(phi_k) the leg vector in the femur frame and b = l2^P + R_y(phi_h) v,
    p_F = l1^B + R_x(gamma_h) b.
    """
    position, jacobian = np.empty(3), np.empty((3, 3))
    kernels.foot_kinematics(model_leg_constants(model)[leg], np.asarray(q, dtype=float), 0, position, jacobian)
    return position, jacobian


_LEG_CONSTANTS: dict[int, tuple[HarpyModel, np.ndarray]] = {}


def model_leg_constants(model: HarpyModel) -> np.ndarray:
    """:func:`harpy_leg_control.kinematics_kernels.leg_constants` of ``model``, computed once per model."""
    entry = _LEG_CONSTANTS.get(id(model))
    if entry is None or entry[0] is not model:
        entry = _LEG_CONSTANTS[id(model)] = (model, kernels.leg_constants(model))
    return entry[1]


def inverse_kinematics(model: HarpyModel, leg: int, foot: np.ndarray) -> np.ndarray:
    """Joint values (3,) that put the foot of ``leg`` at ``foot`` (base frame, m).

    Closed form: the frontal angle rotates the leg plane onto the target; the knee follows from the
    distance H -> foot; the hip sagittal angle aligns the leg vector. The knee branch is the one with
    phi_k in [-pi/2, pi/2] (the tibia points backwards, as in the standing pose). Raises
    :class:`WorkspaceError` when the target is out of reach or above the hip. Compiled:
    :func:`harpy_leg_control.kinematics_kernels.inverse_kinematics`.
    """
    fx, fy, fz = spatial.as_floats(foot)
    constants = model_leg_constants(model)[leg]
    q = np.empty(3)
    outcome = kernels.inverse_kinematics(constants, fx, fy, fz, q)
    if outcome == kernels.IK_TOO_CLOSE:
        raise WorkspaceError(f'foot target {np.round(foot, 4).tolist()} is too close to the hip axis')
    if outcome == kernels.IK_OUT_OF_REACH:
        shortest, longest = abs(constants[7] - constants[6]), constants[6] + constants[7]
        raise WorkspaceError(f'foot target {np.round(foot, 4).tolist()} is out of reach of leg {leg} (the H -> foot '
                             f'distance is not within {shortest:.4f}-{longest:.4f} m)')
    return q


def thruster_positions(model: HarpyModel) -> np.ndarray:
    """p_T of eq. (2) for both thrusters (2, 3), base frame, m."""
    return np.array(model.thruster_mount)


def whole_body_com(model: HarpyModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whole-body centre of mass (3,) in the base frame, m, and its Jacobian (3, 6) with respect to the
    six joint values (JOINT_NAMES order); see :class:`WholeBodyCom`, which keeps the model's
    constants for repeated calls."""
    return WholeBodyCom(model)(q)


class WholeBodyCom:
    """Whole-body centre of mass in the base frame and its joint Jacobian. Torso CoM at the base
    origin, thrusters at their mounts, each leg link's CoM at the midpoint of its segment (the hip
    link between P and H, femur H -> K, tibia along l4a, tarsus along l4b, the foot at the tarsus end).

    Per leg, with v_i the link centres below H in the femur frame (eq. 2's l4^K split into tibia and
    tarsus) and S = sum_i m_i v_i(phi_k), the mass-weighted sum of the leg's link centres is
    m_leg l1 + R_x(gamma_h) (c2 l2 + R_y(phi_h) S), c2 = m_leg - m_hip / 2; differentiating this
    gives the Jacobian columns. The constants of the model are computed once; each call runs the
    compiled kernels of :mod:`harpy_leg_control.kinematics_kernels` (the estimator and the leg
    controller call it every tick)."""

    def __init__(self, model: HarpyModel) -> None:
        masses = model.masses
        l3, l4b = model.femur_length, model.tarsus_length
        m_femur, m_tibia, m_tarsus, m_foot = masses.femur, masses.tibia, masses.tarsus, masses.foot
        m_lower = m_tarsus + m_foot
        m_leg = masses.hip + m_femur + m_tibia + m_lower
        # Constant parts of S (femur frame, x and z): sum_i m_i v_i without the phi_k terms.
        s_z0 = -(0.5 * m_femur + m_tibia + m_lower) * l3 - (0.5 * m_tarsus + m_foot) * l4b
        tibia_weight = 0.5 * m_tibia + m_lower        # weight of l4a (-cos, -sin)(phi_k) in S
        mounts = model.thruster_mount.tolist()
        thrusters = [masses.thruster * (mounts[0][i] + mounts[1][i]) for i in range(3)]
        offsets = [value for leg in range(2) for value in (*model.hip_frontal_offset[leg].tolist(),
                                                           *model.hip_sagittal_offset[leg].tolist())]
        self._constants = np.array([m_leg, m_leg - 0.5 * masses.hip, s_z0, tibia_weight, model.tibia_length,
                                    model.total_mass, *thrusters, *offsets])
        """The kernels' constants (:func:`harpy_leg_control.kinematics_kernels.whole_body_com`)."""

    def __call__(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """CoM (3,) in the base frame, m, and d CoM / d q (3, 6), m/rad, at joint values ``q`` (6,)."""
        com, jacobian = np.empty(3), np.empty((3, 6))
        kernels.whole_body_com(self._constants, np.asarray(q, dtype=float), com, jacobian)
        return com, jacobian

    def com_state(self, base: BaseState, rotation: np.ndarray, q: np.ndarray, q_dot: np.ndarray) -> BaseState:
        """The whole-body CoM's state in the base state's frame (odom), from the base state and the
        joints (``q``, ``q_dot`` (6,), rad and rad/s): position p + R c_B(q) and velocity
        v + R (omega x c_B + J_c(q) q_dot), with the base's orientation and angular velocity
        (base_link); ``rotation`` is R of ``base.orientation``. The estimator's CoM estimate and the
        leg controller's CoM both come from here, on every tick (compiled:
        :func:`harpy_leg_control.kinematics_kernels.com_state`)."""
        position, velocity = np.empty(3), np.empty(3)
        as_array = np.asarray
        kernels.com_state(self._constants, as_array(rotation, dtype=float), as_array(base.position, dtype=float),
                          as_array(base.linear_velocity, dtype=float), as_array(base.angular_velocity, dtype=float),
                          as_array(q, dtype=float), as_array(q_dot, dtype=float), position, velocity)
        return BaseState(base.stamp_ns, position, base.orientation.copy(), velocity, base.angular_velocity.copy())


class LegInertia:
    """Joint-space mass matrix of one leg with the base held fixed (the swing leg's, to first order:
    the stance leg and the heavy torso barely move while it swings), from the links the simulation
    builds (:mod:`harpy_msgs_py.urdf`): hip, femur, tibia (turning with phi_k), and the tarsus and
    foot, which the parallel linkage keeps at the femur's orientation (eq. 2).

    M = sum over the links of m J_v^T J_v + J_w^T R I R^T J_w (J_v, J_w: the link CoM's linear and
    the link's angular velocity Jacobians; I its principal inertia, R its orientation). A serial
    chain's M does not depend on its first joint (gamma_h), so it is written out in the hip frontal
    frame, on scalars: with c a link CoM relative to the hip frontal joint, d relative to the hip
    sagittal joint and e = dc/dphi_k (all in the x-z plane but c_y):
    M00 = m (c_y^2 + c_z^2) + I_xx, M01 = -m c_y d_x, M02 = m c_y e_z, M11 = m (d_x^2 + d_z^2) + I_yy,
    M12 = m (d_z e_x - d_x e_z) - I_yy (tibia only), M22 = m |e|^2 + I_yy (tibia only); the hip link
    only in M00."""

    def __init__(self, model: HarpyModel, leg: int) -> None:
        m, r = model.masses, model.limb_radius
        self._l2 = [float(value) for value in model.hip_sagittal_offset[leg]]
        self._l3, self._l4a, self._l4b = model.femur_length, model.tibia_length, model.tarsus_length
        hip_inertia = box_inertia(m.hip, model.hip_box)
        hip_com = [0.5 * value for value in self._l2]
        self._hip_m00 = m.hip * (hip_com[1] ** 2 + hip_com[2] ** 2) + float(hip_inertia[0])
        transverse, _, axial = cylinder_inertia(m.tibia, r, model.tibia_length)
        # (mass, principal inertia about x, y, z in the link frame) of the links below the hip.
        self._femur = (m.femur, *(float(v) for v in cylinder_inertia(m.femur, r, model.femur_length)))
        self._tibia = (m.tibia, float(axial), float(transverse), float(transverse))  # along x at phi_k = 0
        self._tarsus = (m.tarsus, *(float(v) for v in cylinder_inertia(m.tarsus, r, model.tarsus_length)))
        self._foot = (m.foot, *(float(v) for v in sphere_inertia(m.foot, model.foot_radius)))
        self.constants = np.array([self._hip_m00, *self._l2, self._l3, self._l4a, self._l4b])
        """The kernel's constants: hip M00 term, l2 (3), l3, l4a, l4b (m, kg m^2)."""
        self.links = np.array([self._femur, self._tibia, self._tarsus, self._foot])
        """(4, 4) mass (kg) and principal inertias (kg m^2) of femur, tibia, tarsus, foot."""

    def mass_matrix(self, phi_h: float, phi_k: float) -> np.ndarray:
        """M (3, 3), kg m^2, in the joint order (gamma_h, phi_h, phi_k) (compiled:
        :func:`harpy_leg_control.kinematics_kernels.mass_matrix`)."""
        out = np.empty((3, 3))
        kernels.mass_matrix(self.constants, self.links, float(phi_h), float(phi_k), out)
        return out
