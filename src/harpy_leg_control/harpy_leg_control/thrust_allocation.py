"""Thrust allocation for Harpy's two torso-mounted 3-D thrusters (no ROS).

The paper's combined thrust u_t is kept vertical in the world frame (theta_T = 0, which turns
eq. (10) into the virtual-buoyancy VLIP of eqs. (11)-(12)). On top of it the torso's roll and yaw are
stabilised by differential thrust. The thrusters sit at l_t^B = c +/- a (c the common part, a along
the base y axis): with forces f_L = F/2 + d and f_R = F/2 - d, the sum is F and the moment about
the base origin is c x F + 2 a x d. Because a is along y, a x d = |a| (d_z, 0, -d_x): d_z sets the
roll moment and d_x the yaw moment; the pitch moment c x F is fixed by F (using the thrusters for
pitch would need a net fore-aft force, see design.md). d_y is an internal force and stays zero.

Clamping: each thruster's force is limited in norm to the model's ``max_thrust_per_thruster``. The
differential part is reduced first (by one common factor, so the roll/yaw moment keeps its
direction), then, if F/2 alone exceeds the limit, F itself is scaled.
"""

from __future__ import annotations

import math

import numpy as np

from harpy_msgs_py.model import HarpyModel


class ThrustAllocator:
    """Maps (combined thrust, roll/yaw moment) to the two thruster forces in base_link."""

    def __init__(self, model: HarpyModel) -> None:
        mounts = np.asarray(model.thruster_mount, dtype=float)
        self._centre = 0.5 * (mounts[0] + mounts[1])
        half_span = 0.5 * (mounts[0] - mounts[1])
        if abs(half_span[0]) > 1e-12 or abs(half_span[2]) > 1e-12 or half_span[1] <= 0.0:
            raise ValueError(f'thruster mounts must be mirror images across the x-z plane, got '
                             f'{mounts.tolist()}')
        self._half_span = float(half_span[1])
        self.max_per_thruster = float(model.max_thrust_per_thruster)

    def allocate(self, rotation: np.ndarray, thrust_n: float, roll_moment: float,
                 yaw_moment: float) -> tuple[np.ndarray, bool]:
        """Thruster forces (2, 3) in base_link (rows left, right), N, and whether clamping acted.

        ``rotation`` is R_B (base_link -> world); the combined force is R_B^T [0, 0, thrust_n]
        (vertical in the world). ``roll_moment`` and ``yaw_moment`` (N m, about base x and z, about
        the base origin) are the desired total thruster moments on those axes.
        """
        total = thrust_n * rotation[2, :]          # R_B^T e_z: world vertical in base_link
        cx, _, cz = self._centre
        # c x F on the roll and yaw axes (c has no y part): (c x F)_x = -c_z F_y, (c x F)_z = c_x F_y.
        roll_from_total = -cz * total[1]
        yaw_from_total = cx * total[1]
        scale = 1.0 / (2.0 * self._half_span)
        differential = np.array([-(yaw_moment - yaw_from_total) * scale, 0.0,
                                 (roll_moment - roll_from_total) * scale])
        half = 0.5 * total
        limit = self.max_per_thruster
        clamped = False
        half_norm = math.sqrt(float(half @ half))
        if half_norm > limit:
            half = half * (limit / half_norm)
            differential = np.zeros(3)
            clamped = True
        else:
            factor = min(_max_step(half, differential, limit), _max_step(half, -differential, limit))
            if factor < 1.0:
                differential = differential * factor
                clamped = True
        forces = np.empty((2, 3))
        forces[0] = half + differential
        forces[1] = half - differential
        return forces, clamped


def _max_step(base: np.ndarray, direction: np.ndarray, limit: float) -> float:
    """Largest alpha in [0, 1] with |base + alpha direction| <= limit (|base| <= limit assumed)."""
    a = float(direction @ direction)
    if a == 0.0:
        return 1.0
    b = float(base @ direction)
    c = float(base @ base) - limit * limit
    root = (-b + math.sqrt(max(b * b - a * c, 0.0))) / a
    return min(1.0, max(0.0, root))
