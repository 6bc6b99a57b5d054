"""The 3-D scene of Harpy from a state: stick figure, feet, foothold, capture point, CoM, thrust.

Pure numpy (no ROS). :func:`skeleton` places the robot's points in a parent frame (``odom`` for the
estimate, ``world`` for ground truth) from a base pose and the six joint angles, with the leg
kinematics of :mod:`harpy_leg_control.kinematics` (eqs. 1-2). :func:`scene_markers` turns a
:class:`Scene` into plain :class:`MarkerSpec` values with stable namespaces and ids, which the marker
node converts to visualization_msgs/Marker one to one; ``harpy bag render`` draws the same
skeletons. Units: m, N; quaternions (x, y, z, w).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from harpy_leg_control.kinematics import leg_points, whole_body_com
from harpy_msgs_py.model import HarpyModel
from harpy_msgs_py.names import FOOT_FRAMES, ODOM_FRAME
from harpy_msgs_py.spatial import rotation_matrix

LEG_POINTS = ('pelvis', 'hip', 'knee', 'ankle', 'foot')
"""Points of one leg, top to bottom: hip frontal joint P, hip sagittal joint H, knee K, the tibia end
where the tarsus hangs (ankle), and the foot centre F."""

TORSO_EDGES = ((0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7),
               (0, 4), (1, 5), (2, 6), (3, 7))
"""The 12 edges of the torso box, as index pairs into :attr:`Skeleton.torso_corners`."""

THRUST_SCALE_M_PER_N = 0.01
"""Default length of a thrust arrow per newton (25 N, the default maximum, draws 0.25 m)."""


@dataclass(frozen=True)
class Skeleton:
    """Points of the robot in one parent frame, m."""

    frame_id: str
    base_position: np.ndarray       # (3,) base_link origin (torso centre)
    base_orientation: np.ndarray    # (4,) x, y, z, w
    legs: np.ndarray                # (2, 5, 3) LEG_POINTS per leg (0 left, 1 right)
    thrusters: np.ndarray           # (2, 3) thruster force points l_t^B
    com: np.ndarray                 # (3,) whole-body centre of mass
    torso_corners: np.ndarray       # (8, 3) corners of the torso box
    torso_size: np.ndarray          # (3,) full extents of the torso box (base_link axes)

    @property
    def feet(self) -> np.ndarray:
        """(2, 3) foot centres."""
        return self.legs[:, -1]


def skeleton(model: HarpyModel, frame_id: str, position: np.ndarray, orientation_xyzw: np.ndarray,
             joint_positions: np.ndarray) -> Skeleton:
    """The robot's points in ``frame_id`` for base pose (``position`` m, ``orientation_xyzw``) and
    ``joint_positions`` (6,) rad in JOINT_NAMES order: p = p_B + R_B p^B for every body point p^B."""
    base = np.asarray(position, dtype=float)
    quaternion = np.asarray(orientation_xyzw, dtype=float)
    q = np.asarray(joint_positions, dtype=float)
    rotation = rotation_matrix(quaternion)
    legs = []
    for leg in range(2):
        q_leg = q[3 * leg:3 * leg + 3]
        points = leg_points(model, leg, q_leg)
        # The tarsus keeps the femur frame's orientation (parallel linkage): it hangs l4b straight
        # down the femur frame's -z from the tibia end, so the ankle is the foot moved back up it.
        femur_z = _femur_z_axis(q_leg)
        ankle = points.foot + model.tarsus_length * femur_z
        legs.append([points.pelvis, points.hip, points.knee, ankle, points.foot])
    body_points = np.array(legs)
    half = 0.5 * np.asarray(model.torso_box)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    com_base, _ = whole_body_com(model, q)
    return Skeleton(
        frame_id=frame_id, base_position=base.copy(), base_orientation=quaternion.copy(),
        legs=base + body_points @ rotation.T,
        thrusters=base + np.asarray(model.thruster_mount) @ rotation.T,
        com=base + rotation @ com_base,
        torso_corners=base + (signs * half) @ rotation.T,
        torso_size=np.asarray(model.torso_box, dtype=float).copy())


def _femur_z_axis(q_leg: np.ndarray) -> np.ndarray:
    """z axis of the femur frame in the base frame: R_x(gamma_h) R_y(phi_h) e_z."""
    gamma_h, phi_h = float(q_leg[0]), float(q_leg[1])
    cg, sg, ch, sh = np.cos(gamma_h), np.sin(gamma_h), np.cos(phi_h), np.sin(phi_h)
    return np.array([sh, -sg * ch, cg * ch])


@dataclass(frozen=True)
class Scene:
    """What is drawn at one instant. ``estimate`` is in odom, ``truth`` in world; the foothold and
    capture point are in odom; ``thrust`` (2, 3) is each thruster's force in base_link, N; None or
    a missing stance foot means not known (yet)."""

    estimate: Skeleton | None
    stance_foot: str | None = None
    foothold: np.ndarray | None = None
    capture_point: np.ndarray | None = None
    thrust: np.ndarray | None = None
    truth: Skeleton | None = None


Color = tuple[float, float, float, float]


@dataclass(frozen=True)
class MarkerSpec:
    """One marker, as plain data: ``kind`` is 'cube', 'sphere', 'cylinder', 'arrow', 'line_list'
    or 'sphere_list'; ``position``/``orientation`` its pose in ``frame_id``; ``scale`` as
    visualization_msgs/Marker defines it per kind; ``points`` for lists and arrows (start, end)."""

    namespace: str
    marker_id: int
    kind: str
    frame_id: str
    color: Color
    scale: tuple[float, float, float]
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    points: tuple[tuple[float, float, float], ...] = field(default=())


@dataclass(frozen=True)
class Palette:
    """Colours (rgba) of one skeleton."""

    torso: Color
    legs: Color
    joints: Color
    foot: Color
    stance_foot: Color


ESTIMATE_COLORS = Palette(torso=(0.35, 0.45, 0.6, 0.85), legs=(0.9, 0.5, 0.1, 1.0),
                          joints=(0.2, 0.2, 0.2, 1.0), foot=(0.5, 0.5, 0.5, 1.0),
                          stance_foot=(0.1, 0.75, 0.2, 1.0))
TRUTH_COLORS = Palette(torso=(0.2, 0.7, 0.9, 0.35), legs=(0.2, 0.7, 0.9, 0.6),
                       joints=(0.2, 0.7, 0.9, 0.6), foot=(0.2, 0.7, 0.9, 0.6),
                       stance_foot=(0.2, 0.7, 0.9, 0.6))
FOOTHOLD_COLOR: Color = (1.0, 0.85, 0.0, 0.9)
CAPTURE_POINT_COLOR: Color = (0.9, 0.1, 0.1, 1.0)
COM_COLOR: Color = (0.8, 0.1, 0.8, 1.0)
THRUST_COLOR: Color = (0.1, 0.3, 1.0, 1.0)

LINE_WIDTH_M = 0.015
JOINT_DIAMETER_M = 0.03
FOOT_DIAMETER_M = 0.05
COM_DIAMETER_M = 0.04
GROUND_DISC_M = (0.08, 0.08, 0.004)
"""Diameter x, y and thickness of the foothold and capture point discs."""
ARROW_SCALE_M = (0.012, 0.03, 0.04)
"""Arrow shaft diameter, head diameter, head length."""

ESTIMATE_NS = 'estimate'
TRUTH_NS = 'ground_truth'
SKELETON_PARTS = ('torso', 'legs', 'joints', 'feet')
"""Namespaces of one skeleton are '<estimate|ground_truth>/<part>'; the feet are ids 0 (left) and
1 (right); every other marker has id 0, except the thrust arrows (0 left, 1 right)."""


def _point(values: np.ndarray) -> tuple[float, float, float]:
    return (float(values[0]), float(values[1]), float(values[2]))


def skeleton_markers(body: Skeleton, prefix: str, palette: Palette,
                     stance_foot: str | None = None) -> list[MarkerSpec]:
    """Torso box, leg segments, joints and feet of one skeleton (stance foot coloured)."""
    frame = body.frame_id
    segments = []
    for leg in body.legs:
        for upper, lower in zip(leg[:-1], leg[1:]):
            segments += [_point(upper), _point(lower)]
    segments += [_point(body.legs[0, 0]), _point(body.legs[1, 0])]   # pelvis bar P_left - P_right
    joints = tuple(_point(p) for leg in body.legs for p in leg[:-1])
    markers = [
        MarkerSpec(f'{prefix}/torso', 0, 'cube', frame, palette.torso,
                   scale=_point(body.torso_size),
                   position=_point(body.base_position),
                   orientation=tuple(float(v) for v in body.base_orientation)),
        MarkerSpec(f'{prefix}/legs', 0, 'line_list', frame, palette.legs,
                   scale=(LINE_WIDTH_M, 0.0, 0.0), points=tuple(segments)),
        MarkerSpec(f'{prefix}/joints', 0, 'sphere_list', frame, palette.joints,
                   scale=(JOINT_DIAMETER_M,) * 3, points=joints),
    ]
    for index, foot_frame in enumerate(FOOT_FRAMES):
        color = palette.stance_foot if stance_foot == foot_frame else palette.foot
        markers.append(MarkerSpec(f'{prefix}/feet', index, 'sphere', frame, color,
                                  scale=(FOOT_DIAMETER_M,) * 3, position=_point(body.feet[index])))
    return markers


def scene_markers(scene: Scene, thrust_scale_m_per_n: float = THRUST_SCALE_M_PER_N) -> list[MarkerSpec]:
    """Every marker of ``scene``: the estimate in odom (skeleton, stance foot, CoM, thrust arrows
    from the thruster points along the force rotated into odom, ``thrust_scale_m_per_n`` m per N),
    the foothold and capture point in odom, the ground truth skeleton in world. What is not known
    is left out."""
    markers: list[MarkerSpec] = []
    if scene.estimate is not None:
        body = scene.estimate
        markers += skeleton_markers(body, ESTIMATE_NS, ESTIMATE_COLORS, scene.stance_foot)
        markers.append(MarkerSpec(f'{ESTIMATE_NS}/com', 0, 'sphere', body.frame_id, COM_COLOR,
                                  scale=(COM_DIAMETER_M,) * 3, position=_point(body.com)))
        if scene.thrust is not None:
            rotation = rotation_matrix(body.base_orientation)
            for index, (start, force) in enumerate(zip(body.thrusters, np.asarray(scene.thrust))):
                end = start + thrust_scale_m_per_n * (rotation @ force)
                markers.append(MarkerSpec(f'{ESTIMATE_NS}/thrust', index, 'arrow', body.frame_id,
                                          THRUST_COLOR, scale=ARROW_SCALE_M,
                                          points=(_point(start), _point(end))))
    if scene.foothold is not None:
        markers.append(MarkerSpec(f'{ESTIMATE_NS}/foothold', 0, 'cylinder', ODOM_FRAME, FOOTHOLD_COLOR,
                                  scale=GROUND_DISC_M, position=_point(scene.foothold)))
    if scene.capture_point is not None:
        markers.append(MarkerSpec(f'{ESTIMATE_NS}/capture_point', 0, 'cylinder', ODOM_FRAME,
                                  CAPTURE_POINT_COLOR, scale=GROUND_DISC_M,
                                  position=_point(scene.capture_point)))
    if scene.truth is not None:
        markers += skeleton_markers(scene.truth, TRUTH_NS, TRUTH_COLORS)
    return markers

