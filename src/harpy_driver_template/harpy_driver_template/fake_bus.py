"""A fake hardware bus: the robot hanging in a harness, as the motor controllers and the IMU report it
(no ROS imports). It stands in for the real bus (CAN, EtherCAT, serial) in the driver template.

One frame per bus cycle (``rate_hz``), numbered from 0. A cycle runs with the torques written before
it, and its frame waits in a receive queue (as in a CAN socket's buffer) until read, oldest first;
a driver that reads late gets the cycles it missed one by one and can answer each, and beyond
``queue_frames`` unread frames the oldest cycles are dropped (run with the last torque, counted).
Joints: each a rotor of inertia ``joint_inertia`` with viscous friction ``joint_friction``, driven
by the last torque written (clamped to the model's torque limit; that is also the effort reported,
as motor controllers report current times torque constant) and stopped at the model's position
limits, starting from the standing pose. Torso: swaying in the harness about its IMU, roll
``sway_amplitude_rad`` sin(2 pi t / sway_period_s) and half that in pitch at 1.3 x the period, so
the IMU reads a rotation rate and the proper acceleration R^T (0, 0, g) (no translation).
Units: rad, rad/s, N m, N, m/s^2; frames as in :mod:`harpy_msgs_py.samples`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harpy_msgs_py.model import GRAVITY, HarpyModel
from harpy_msgs_py.spatial import rot_x, rot_y


@dataclass(frozen=True)
class FakeBusConfig:
    """Bus cycle and the hanging robot's dynamics (see the module docstring)."""

    rate_hz: float = 500.0
    joint_inertia: float = 0.01       # kg m^2, rotor plus link about the joint axis
    joint_friction: float = 2.0       # N m s/rad
    sway_amplitude_rad: float = 0.1
    sway_period_s: float = 2.0
    queue_frames: int = 250           # 0.5 s at 500 Hz


@dataclass(frozen=True)
class BusFrame:
    """One bus cycle's readings: joints in JOINT_NAMES order, the IMU in base_link."""

    cycle: int
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    orientation: np.ndarray           # (x, y, z, w) of base_link in the world
    angular_velocity: np.ndarray      # rad/s, base_link
    linear_acceleration: np.ndarray   # m/s^2, base_link, proper (+g up at rest)


def _quaternion(rotation: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix whose trace is > -1 (small rotations here)."""
    w = 0.5 * math.sqrt(max(1.0 + rotation[0, 0] + rotation[1, 1] + rotation[2, 2], 1e-12))
    return np.array([(rotation[2, 1] - rotation[1, 2]) / (4 * w), (rotation[0, 2] - rotation[2, 0]) / (4 * w),
                     (rotation[1, 0] - rotation[0, 1]) / (4 * w), w])


class FakeBus:
    """The fake bus of one robot; time is the caller's, in seconds from :meth:`open`."""

    def __init__(self, model: HarpyModel, config: FakeBusConfig = FakeBusConfig()) -> None:
        self.config = config
        self.period_s = 1.0 / config.rate_hz
        self._lower, self._upper = model.position_lower, model.position_upper
        self._torque_limits = model.torque_limits
        self._position = model.standing_joint_positions.copy()
        self._velocity = np.zeros_like(self._position)
        self._torque = np.zeros_like(self._position)
        self.thrust = np.zeros((2, 3))
        """The last thruster forces written, N (rows left, right; base_link)."""
        self._next_cycle = 0
        self.dropped_frames = 0

    def write(self, torques: np.ndarray, thrust: np.ndarray) -> None:
        """Send joint torques (6,) N m and thruster forces (2, 3) N; they act from the next cycle."""
        self._torque = np.clip(np.asarray(torques, dtype=float), -self._torque_limits, self._torque_limits)
        self.thrust = np.asarray(thrust, dtype=float).reshape(2, 3).copy()

    def read(self, time_s: float) -> BusFrame | None:
        """The oldest unread frame of the cycles due by ``time_s``, or None when none is (cycles
        beyond ``queue_frames`` unread ones are dropped first)."""
        due = int(math.floor(time_s / self.period_s + 1e-9))
        while due - self._next_cycle + 1 > self.config.queue_frames:
            self._advance()
            self._next_cycle += 1
            self.dropped_frames += 1
        if self._next_cycle > due:
            return None
        self._advance()
        frame = self._frame(self._next_cycle)
        self._next_cycle += 1
        return frame

    def _advance(self) -> None:
        """One cycle of the joint rotors (semi-implicit Euler), stopped at the limits."""
        config, dt = self.config, self.period_s
        self._velocity = self._velocity + dt * (self._torque - config.joint_friction * self._velocity) \
            / config.joint_inertia
        position = self._position + dt * self._velocity
        stopped = (position < self._lower) | (position > self._upper)
        self._position = np.clip(position, self._lower, self._upper)
        self._velocity[stopped] = 0.0

    def _frame(self, cycle: int) -> BusFrame:
        config = self.config
        t = cycle * self.period_s
        roll_rate = 2.0 * math.pi / config.sway_period_s
        pitch_rate = roll_rate / 1.3
        roll = config.sway_amplitude_rad * math.sin(roll_rate * t)
        pitch = 0.5 * config.sway_amplitude_rad * math.sin(pitch_rate * t)
        roll_dot = config.sway_amplitude_rad * roll_rate * math.cos(roll_rate * t)
        pitch_dot = 0.5 * config.sway_amplitude_rad * pitch_rate * math.cos(pitch_rate * t)
        rotation = rot_x(roll) @ rot_y(pitch)
        # Body rate of R = Rx(roll) Ry(pitch): Ry^T (roll_dot, 0, 0) + (0, pitch_dot, 0).
        angular_velocity = rot_y(pitch).T @ np.array([roll_dot, 0.0, 0.0]) + np.array([0.0, pitch_dot, 0.0])
        return BusFrame(cycle, self._position.copy(), self._velocity.copy(), self._torque.copy(),
                        _quaternion(rotation), angular_velocity,
                        rotation.T @ np.array([0.0, 0.0, GRAVITY]))
