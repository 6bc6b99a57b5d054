"""Plain data exchanged between the pure cores (no ROS imports).

Each sample mirrors one message of the topic contract; :mod:`harpy_msgs_py.convert` turns them into
messages and back. Times are integer nanoseconds of sim (or hardware) time, so that lockstep pairing
by stamp is exact. Quaternions are (x, y, z, w), as in ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class JointStateSample:
    """Measured joints in JOINT_NAMES order: position rad, velocity rad/s, effort N m."""

    stamp_ns: int
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass
class JointCommand:
    """Joint torques in JOINT_NAMES order, N m; ``stamp_ns`` is the sensor tick it answers."""

    stamp_ns: int
    effort: np.ndarray


@dataclass
class ImuSample:
    """Torso IMU in base_link: orientation of base_link in the world, angular velocity rad/s,
    proper linear acceleration m/s^2 (reads +g upwards when at rest)."""

    stamp_ns: int
    orientation: np.ndarray
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray


@dataclass
class BaseState:
    """Base pose and twist: position m and orientation in ``frame_id`` (world or odom), linear
    velocity m/s in that same frame, angular velocity rad/s in base_link."""

    stamp_ns: int
    position: np.ndarray
    orientation: np.ndarray
    linear_velocity: np.ndarray
    angular_velocity: np.ndarray


@dataclass
class ThrusterCommand:
    """Thruster forces, N, shape (2, 3): rows (left, right), columns (x, y, z) in base_link."""

    forces: np.ndarray


@dataclass
class ContactWrench:
    """Contact force on one foot, N, in the world frame (zero when the foot is in the air)."""

    stamp_ns: int
    force: np.ndarray


@dataclass
class Footstep:
    """Next foothold of the swing foot, ``position`` in odom, m.

    ``stamp_ns`` is the time of the state estimate it was planned from (so a lockstep consumer can
    pair it with that tick). The step it belongs to is the one described by the latest
    :class:`StanceFoot`: the swing foot is the other foot, touchdown is planned at
    ``step_start_ns`` + the step period.
    """

    stamp_ns: int
    position: np.ndarray


@dataclass
class HorizontalThrust:
    """The planner's horizontal combined thrust f (the QP's first step, ``thrust_in_qp``): ``force``
    (2,) odom x, y, N; ``stamp_ns`` that of the state estimate it was planned from."""

    stamp_ns: int
    force: np.ndarray


@dataclass
class StanceFoot:
    """Gait state: which foot is in stance, where it is (odom, m), and when the step began."""

    step_start_ns: int
    foot: str
    position: np.ndarray
