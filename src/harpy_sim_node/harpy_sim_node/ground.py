"""The PyBullet ground body of a :class:`harpy_msgs_py.terrain.SlopeTerrain` (one static body).

- Flat terrain: the infinite plane z = 0 (``GEOM_PLANE`` at the identity pose), exactly the ground
  the simulation has always had.
- One inclined plane (``start_m`` None): the same infinite plane, turned by the terrain's frame
  quaternion (local z = the normal n, local x = the uphill tangent e), through the origin.
- A flat run-up then the slope: two boxes of one compound body, since two infinite planes would
  each cover the other's half when the slope goes down (a ridge). The flat box spans d in
  [s - L, s] with its top face at z = 0; the slope box spans [0, L] along e from the kink point
  K = (s cos psi, s sin psi, 0), its top face in the inclined plane: centre K + (L / 2) e -
  (T / 2) n. Both are W wide and T thick; their top faces meet at the kink line.
"""

from __future__ import annotations

import math

import numpy as np

from harpy_msgs_py.terrain import SlopeTerrain

SEGMENT_LENGTH_M = 100.0
"""L, length of each box along the uphill direction, m."""
GROUND_WIDTH_M = 100.0
"""W, width of the boxes across the uphill direction, m."""
GROUND_THICKNESS_M = 1.0
"""T, thickness of the boxes, m (far more than any penetration)."""


def build_ground(pb, client_id: int, terrain: SlopeTerrain, friction: float) -> int:
    """Create the static ground body of ``terrain`` in PyBullet client ``client_id`` (``pb`` the
    pybullet module), with lateral friction ``friction``; returns its body id."""
    if terrain.flat:
        shape = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client_id)
        body = pb.createMultiBody(0.0, shape, physicsClientId=client_id)
    elif terrain.start_m is None:
        shape = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client_id)
        body = pb.createMultiBody(0.0, shape, baseOrientation=terrain.frame_xyzw(),
                                  physicsClientId=client_id)
    else:
        body = _run_up_and_slope(pb, client_id, terrain)
    pb.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=client_id)
    return body


def _run_up_and_slope(pb, client_id: int, terrain: SlopeTerrain) -> int:
    """The compound body of the two boxes (module docstring)."""
    psi = math.radians(terrain.heading_deg)
    uphill = np.array([math.cos(psi), math.sin(psi), 0.0])
    kink = terrain.start_m * uphill
    half = 0.5 * np.array([SEGMENT_LENGTH_M, GROUND_WIDTH_M, GROUND_THICKNESS_M])
    flat_centre = kink - half[0] * uphill - np.array([0.0, 0.0, half[2]])
    slope_centre = kink + half[0] * terrain.uphill_tangent() - half[2] * terrain.slope_normal()
    flat_frame = (0.0, 0.0, math.sin(0.5 * psi), math.cos(0.5 * psi))
    shape = pb.createCollisionShapeArray(
        [pb.GEOM_BOX, pb.GEOM_BOX], halfExtents=[half.tolist(), half.tolist()],
        collisionFramePositions=[flat_centre.tolist(), slope_centre.tolist()],
        collisionFrameOrientations=[flat_frame, terrain.frame_xyzw()], physicsClientId=client_id)
    return pb.createMultiBody(0.0, shape, physicsClientId=client_id)
