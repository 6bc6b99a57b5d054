"""Thrust allocation for Harpy's two torso-mounted 3-D thrusters (no ROS).

The paper's combined thrust u_t is kept vertical in the world frame (theta_T = 0, which turns
eq. (10) into the virtual-buoyancy VLIP of eqs. (11)-(12)). On top of it the torso's roll and yaw are
stabilised by differential thrust. The thrusters sit at l_t^B = c +/- a (c the common part, a along
the base y axis): with forces f_L = F/2 + d and f_R = F/2 - d, the sum is F and the moment about
the base origin is c x F + 2 a x d. Because a is along y, a x d = |a| (d_z, 0, -d_x): d_z sets the
roll moment and d_x the yaw moment; the pitch moment c x F is fixed by F (using the thrusters for
pitch would need a net fore-aft force, see design.md). d_y is an internal force and stays zero.

Horizontal thrust (the planner's ``thrust_in_qp``): the combined force may also have world-horizontal
parts f_x, f_y; F is then R_B^T [f_x, f_y, u_t] and the same split applies (the roll and yaw
moments of F's y part are cancelled by d as for a tilted torso; its pitch moment is left to the leg
controller's stance hip).

Thrusters fixed to the torso (the model's ``thrust_frame`` 'body', beyond the paper): each thruster
pushes along the torso's z axis only, so the allocation commands magnitudes, f_L = F/2 + d and
f_R = F/2 - d along base z with F = u_t. The combined thrust then follows the torso tilt (theta_T of
eq. (10) is the tilt, its world-vertical part u_t cos theta_T); d = M_x / (2 |a|) gives the roll
moment; yaw and horizontal thrust cannot be made and are dropped. Each magnitude stays in
[0, limit] (they only push): the differential is reduced first, then F.

Clamping: each thruster's force is limited in norm to the model's ``max_thrust_per_thruster``. The
differential part is reduced first (by one common factor, so the roll/yaw moment keeps its
direction), then, if F/2 alone exceeds the limit, F itself is scaled.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


from harpy_msgs_py.model import HarpyModel
from harpy_leg_control.kernel_types import FLOAT, IN2, OUT2


class ThrustAllocator:
    """Maps (combined thrust, roll/yaw moment) to the two thruster forces in base_link."""

    def __init__(self, model: HarpyModel) -> None:
        mounts = np.asarray(model.thruster_mount, dtype=float)
        self._centre = 0.5 * (mounts[0] + mounts[1])
        self._centre_tuple = tuple(float(value) for value in self._centre)
        half_span = 0.5 * (mounts[0] - mounts[1])
        if abs(half_span[0]) > 1e-12 or abs(half_span[2]) > 1e-12 or half_span[1] <= 0.0:
            raise ValueError(f'thruster mounts must be mirror images across the x-z plane, got '
                             f'{mounts.tolist()}')
        self._half_span = float(half_span[1])
        self.max_per_thruster = float(model.max_thrust_per_thruster)
        self.body_fixed = model.thrust_frame == 'body'
        """Thrusters fixed to the torso: magnitudes along base z only (see the module docstring)."""

    @property
    def mount_centre(self) -> tuple[float, float, float]:
        """c, the mean of the two mounts, base_link, m."""
        return self._centre_tuple

    def allocate(self, rotation: np.ndarray, thrust_n: float, roll_moment: float,
                 yaw_moment: float, horizontal_x: float = 0.0,
                 horizontal_y: float = 0.0) -> tuple[np.ndarray, bool]:
        """Thruster forces (2, 3) in base_link (rows left, right), N, and whether clamping acted.

        ``rotation`` is R_B (base_link -> world); the combined force is R_B^T [0, 0, thrust_n]
        (vertical in the world), plus R_B^T [horizontal_x, horizontal_y, 0] (world, N) when given.
        ``roll_moment`` and ``yaw_moment`` (N m, about base x and z, about the base origin) are the
        desired total thruster moments on those axes. With :attr:`body_fixed` the forces are along
        base z (see the module docstring): ``rotation``, the yaw moment and the horizontal thrust
        are then not used.
        """
        if self.body_fixed:
            return self._allocate_body_fixed(thrust_n, roll_moment)
        forces = np.empty((2, 3))
        clamped = _allocate(np.asarray(rotation, dtype=float), float(thrust_n), float(roll_moment), float(yaw_moment),
                            float(horizontal_x), float(horizontal_y), self._centre_tuple[0], self._centre_tuple[2],
                            self._half_span, self.max_per_thruster, forces)
        return forces, clamped

    def _allocate_body_fixed(self, thrust_n: float, roll_moment: float) -> tuple[np.ndarray, bool]:
        """Forces (2, 3) along base z, f_L,R = u_t / 2 +/- M_x / (2 |a|), each within [0, limit]."""
        limit = self.max_per_thruster
        half = 0.5 * max(float(thrust_n), 0.0)
        clamped = False
        if half > limit:
            half, clamped = limit, True
        diff = roll_moment / (2.0 * self._half_span)
        room = min(half, limit - half)
        if abs(diff) > room:
            diff, clamped = math.copysign(room, diff), True
        return np.array([[0.0, 0.0, half + diff], [0.0, 0.0, half - diff]]), clamped


@njit((FLOAT, FLOAT, FLOAT, FLOAT, FLOAT, FLOAT), cache=True)
def _max_step(base_x: float, base_y: float, base_z: float, dx: float, dz: float, limit: float) -> float:
    """Largest alpha in [0, 1] with |base + alpha (dx, 0, dz)| <= limit (|base| <= limit assumed)."""
    a = dx * dx + dz * dz
    if a == 0.0:
        return 1.0
    b = base_x * dx + base_z * dz
    c = base_x * base_x + base_y * base_y + base_z * base_z - limit * limit
    root = (-b + math.sqrt(max(b * b - a * c, 0.0))) / a
    return min(1.0, max(0.0, root))


@njit((IN2, FLOAT, FLOAT, FLOAT, FLOAT, FLOAT, FLOAT, FLOAT, FLOAT, FLOAT, OUT2), cache=True)
def _allocate(rotation: np.ndarray, thrust_n: float, roll_moment: float, yaw_moment: float, horizontal_x: float,
              horizontal_y: float, cx: float, cz: float, half_span: float, limit: float, forces: np.ndarray) -> bool:
    """:meth:`ThrustAllocator.allocate` with world-fixed thrusters, compiled: forces (2, 3) into
    ``forces``; whether clamping acted. ``cx``, ``cz``: the mount centre c (m, base_link; c_y = 0);
    ``half_span`` |a| (m); ``limit`` per thruster (N)."""
    up_x, up_y, up_z = rotation[2, 0], rotation[2, 1], rotation[2, 2]   # R_B^T e_z: world vertical in base_link
    if horizontal_x != 0.0 or horizontal_y != 0.0:      # rows 0, 1 of R_B: world x, y in base_link
        total_x = thrust_n * up_x + horizontal_x * rotation[0, 0] + horizontal_y * rotation[1, 0]
        total_y = thrust_n * up_y + horizontal_x * rotation[0, 1] + horizontal_y * rotation[1, 1]
        total_z = thrust_n * up_z + horizontal_x * rotation[0, 2] + horizontal_y * rotation[1, 2]
        half_x, half_y, half_z = 0.5 * total_x, 0.5 * total_y, 0.5 * total_z
    else:
        total_y = thrust_n * up_y
        half_x, half_y, half_z = 0.5 * thrust_n * up_x, 0.5 * total_y, 0.5 * thrust_n * up_z
    # c x F on the roll and yaw axes (c has no y part): (c x F)_x = -c_z F_y, (c x F)_z = c_x F_y.
    scale = 1.0 / (2.0 * half_span)
    diff_x = -(yaw_moment - cx * total_y) * scale
    diff_z = (roll_moment + cz * total_y) * scale
    clamped = False
    half_norm = math.sqrt(half_x * half_x + half_y * half_y + half_z * half_z)
    if half_norm > limit:
        ratio = limit / half_norm
        half_x, half_y, half_z = half_x * ratio, half_y * ratio, half_z * ratio
        diff_x = diff_z = 0.0
        clamped = True
    else:
        factor = min(_max_step(half_x, half_y, half_z, diff_x, diff_z, limit),
                     _max_step(half_x, half_y, half_z, -diff_x, -diff_z, limit))
        if factor < 1.0:
            diff_x, diff_z = diff_x * factor, diff_z * factor
            clamped = True
    forces[0, 0], forces[0, 1], forces[0, 2] = half_x + diff_x, half_y, half_z + diff_z
    forces[1, 0], forces[1, 1], forces[1, 2] = half_x - diff_x, half_y, half_z - diff_z
    return clamped
