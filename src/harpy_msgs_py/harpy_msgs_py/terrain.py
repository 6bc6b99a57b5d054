"""Terrain geometry: the flat ground, one inclined plane, or a flat run-up meeting an inclined plane.

Pure maths (no PyBullet, no ROS), shared by the simulation (which builds its ground from it) and,
later, the controllers (which must not read the simulator: to them it is a terrain model).

Frame ``world``: z up, gravity along -z, origin at the robot's start. With theta = ``slope_deg``
and psi = ``heading_deg`` (both converted to rad), the uphill direction is u = (cos psi, sin psi, 0)
and the signed distance of a point (x, y) along it is d = x cos psi + y sin psi. The ground is

- start_m = None: one plane through the origin, h(x, y) = tan(theta) d;
- start_m = s >= 0: flat for d < s, then the plane, h(x, y) = tan(theta) max(d - s, 0), which is
  continuous at the kink d = s (h = 0 on both sides).

theta < 0 is a downhill slope along u. On the inclined part the unit normal (pointing out of the
ground) is n = (-sin theta cos psi, -sin theta sin psi, cos theta) (|n| = 1 since sin^2 + cos^2 = 1),
the uphill tangent in the plane is e = (cos theta cos psi, cos theta sin psi, sin theta) and the
lateral tangent is n x e = (-sin psi, cos psi, 0); on the flat part n = (0, 0, 1).
R_z(psi) R_y(-theta) maps x, y, z to e, n x e, n: as a quaternion (x, y, z, w),
q = (-s1 s2, c1 s2, s1 c2, c1 c2) with s1, c1 = sin, cos(psi / 2) and s2, c2 = sin, cos(-theta / 2).

Projection along gravity of a point p = (x, y, z): (x, y, h(x, y)).
A sphere of radius r centred at c above the segment under it is at normal distance
(c_z - h(c_x, c_y)) cos theta from that segment's plane (the vertical gap times n_z), so it
touches after dropping vertically by (c_z - h) - r / cos theta. Using the segment under the centre
is exact unless the contact point lies across the kink, within r |sin theta| of d = s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

MAX_SLOPE_DEG = 60.0
"""|slope_deg| must stay below this (the ground's steepness the simulation accepts), deg."""


@dataclass(frozen=True)
class SlopeTerrain:
    """The terrain of the module docstring. ``slope_deg`` deg, |slope_deg| < 60 (0: today's flat
    ground); ``heading_deg`` deg, the uphill direction from world +x about +z; ``start_m`` m, the
    distance along it from the origin to the foot of the slope (None: the plane passes through the
    origin, so the robot starts on it). ValueError for non-finite or out-of-range values."""

    slope_deg: float = 0.0
    heading_deg: float = 0.0
    start_m: float | None = None
    _values: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ('slope_deg', 'heading_deg'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f'{name} must be a finite number, got {value!r}')
        if abs(self.slope_deg) >= MAX_SLOPE_DEG:
            raise ValueError(f'|slope_deg| must be < {MAX_SLOPE_DEG:g} deg, got {self.slope_deg}')
        if self.start_m is not None and not (math.isfinite(self.start_m) and self.start_m >= 0.0):
            raise ValueError(f'start_m must be None or a finite distance >= 0 m, got {self.start_m}')
        theta, psi = math.radians(self.slope_deg), math.radians(self.heading_deg)
        # (cos psi, sin psi, tan theta, sin theta, cos theta)
        object.__setattr__(self, '_values', (math.cos(psi), math.sin(psi), math.tan(theta),
                                             math.sin(theta), math.cos(theta)))

    @property
    def flat(self) -> bool:
        """True for slope 0: the ground is the plane z = 0 everywhere."""
        return self.slope_deg == 0.0

    def along(self, x: float, y: float) -> float:
        """d, the signed distance of (x, y) along the uphill direction, m."""
        cos_psi, sin_psi = self._values[0], self._values[1]
        return x * cos_psi + y * sin_psi

    def on_slope(self, x: float, y: float) -> bool:
        """True where the inclined plane is the ground (everywhere when start_m is None)."""
        return self.start_m is None or self.along(x, y) >= self.start_m

    def height(self, x: float, y: float) -> float:
        """h(x, y), height of the ground under (x, y), world frame, m."""
        if self.start_m is None:
            return self._values[2] * self.along(x, y)
        return self._values[2] * max(self.along(x, y) - self.start_m, 0.0)

    def normal(self, x: float, y: float) -> np.ndarray:
        """(3,) unit normal of the ground under (x, y), world frame, out of the ground."""
        return self.slope_normal() if self.on_slope(x, y) else np.array([0.0, 0.0, 1.0])

    def slope_normal(self) -> np.ndarray:
        """(3,) n, the unit normal of the inclined plane, world frame, out of the ground."""
        cos_psi, sin_psi, _, sin_theta, cos_theta = self._values
        return np.array([-sin_theta * cos_psi, -sin_theta * sin_psi, cos_theta])

    def uphill_tangent(self) -> np.ndarray:
        """(3,) e, the unit uphill direction in the inclined plane, world frame."""
        cos_psi, sin_psi, _, sin_theta, cos_theta = self._values
        return np.array([cos_theta * cos_psi, cos_theta * sin_psi, sin_theta])

    def frame_xyzw(self) -> tuple[float, float, float, float]:
        """Quaternion (x, y, z, w) of the inclined plane's frame (x = e, z = n), world frame."""
        half_psi, half_beta = 0.5 * math.radians(self.heading_deg), -0.5 * math.radians(self.slope_deg)
        s1, c1, s2, c2 = math.sin(half_psi), math.cos(half_psi), math.sin(half_beta), math.cos(half_beta)
        return (-s1 * s2, c1 * s2, s1 * c2, c1 * c2)

    def project(self, point: np.ndarray) -> np.ndarray:
        """(3,) ``point`` (world, m) moved along gravity onto the ground: (x, y, h(x, y))."""
        x, y = float(point[0]), float(point[1])
        return np.array([x, y, self.height(x, y)])

    def sphere_drop(self, centre: np.ndarray, radius: float) -> float:
        """Vertical distance (m, negative: rise) a sphere of ``radius`` m centred at ``centre``
        (world, m) must move down to touch the ground segment under its centre."""
        x, y, z = float(centre[0]), float(centre[1]), float(centre[2])
        cos_theta = self._values[4] if self.on_slope(x, y) else 1.0
        return (z - self.height(x, y)) - radius / cos_theta
