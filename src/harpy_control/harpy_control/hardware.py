"""Hardware interfaces of the control loop: read the sensors, write the commands (no ROS).

As ros2_control's ``SystemInterface``: the loop calls :meth:`HardwareInterface.read` at the start of
a tick, runs the chain, then :meth:`HardwareInterface.write` with its command. Two live here:

- :class:`SimHardware`: the PyBullet world in the control process, stepped by the loop (as
  gz_ros2_control runs the controller manager inside the simulator). ``write`` passes the command
  through the sim node's :class:`~harpy_sim_node.command_gate.CommandGate` (its watchdog and the
  injected link faults, as :mod:`harpy_bringup.direct_loop` does) and steps the world by one
  control period; ``read`` gives the sensors of the tick the world is at.
- :class:`FakeBusHardware`: the driver template's fake bus (the robot hanging in its harness), read
  at the tick's wall time.

The third, topics (today's contract, for real drivers and for the sim node as its own process), needs
rclpy and lives in :mod:`harpy_control.topic_hardware`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from harpy_driver_template.fake_bus import FakeBus
from harpy_leg_control.leg_control import LegCommand
from harpy_msgs_py.samples import ImuSample, JointStateSample
from harpy_sim_node.command_gate import AppliedCommand, CommandGate
from harpy_sim_node.world import HarpyWorld


@dataclass(frozen=True)
class SensorFrame:
    """The sensors of one tick: joint states and IMU, both stamped with the tick's time."""

    joints: JointStateSample
    imu: ImuSample
    imu_reading_stamp_ns: int | None = None
    """When ``imu`` carries the joint state's stamp (the newest reading, paired in real time), the
    stamp the IMU gave it (the estimator's gyro bias uses it)."""

    @property
    def stamp_ns(self) -> int:
        return self.joints.stamp_ns


class HardwareInterface(ABC):
    """What the loop needs of a robot or a simulator."""

    control_period_ns: int
    """Nominal tick period, ns."""

    @abstractmethod
    def read(self, now_ns: int) -> SensorFrame | None:
        """The sensors of the next tick due by ``now_ns`` (ns since the loop's start), or None."""

    @abstractmethod
    def write(self, command: LegCommand) -> None:
        """Send the command answering the last frame read."""

    def close(self) -> None:
        """Release the hardware (a no-op unless overridden)."""


class SimHardware(HardwareInterface):
    """The world inside the loop's process (see the module docstring). ``gate`` is the sim's command
    gate in lockstep form: it pairs the command of exactly the tick read, unless it injects faults."""

    def __init__(self, world: HarpyWorld, gate: CommandGate) -> None:
        self.world, self.gate = world, gate
        self.control_period_ns = world.control_period_ns
        self.watchdog_ticks = 0
        self.last_applied: AppliedCommand | None = None
        self._joints: JointStateSample | None = None

    def read(self, now_ns: int = 0) -> SensorFrame:
        """The sensors of the world's current tick (the sim is always due: it waits for the loop)."""
        world = self.world
        self._joints = world.joint_states()
        return SensorFrame(self._joints, world.imu())

    def write(self, command: LegCommand) -> None:
        """Gate the command as the sim node does and step the world one control period with it."""
        joints, gate = self._joints, self.gate
        gate.new_tick(joints.stamp_ns)
        gate.offer_joint(command.joint_command)
        gate.offer_thrust(command.thrusters.forces)
        applied = gate.lockstep_command(joints.velocity)
        self.watchdog_ticks += int(applied.joint_watchdog or applied.thrust_watchdog)
        self.world.step(applied.torques, applied.thrust)
        self.last_applied = applied

    def close(self) -> None:
        self.world.close()


class FakeBusHardware(HardwareInterface):
    """The driver template's fake bus (see :mod:`harpy_driver_template.fake_bus`); stamps are the
    bus cycle times, ns from the loop's start."""

    def __init__(self, bus: FakeBus) -> None:
        self.bus = bus
        self.control_period_ns = round(bus.period_s * 1e9)
        self.skipped_frames = 0

    def read(self, now_ns: int) -> SensorFrame | None:
        """The newest frame due by ``now_ns``; older unread ones are skipped (counted in
        :attr:`skipped_frames`: the loop ran more than a period late)."""
        frame = newest = self.bus.read(now_ns * 1e-9)
        while frame is not None:
            newest, frame = frame, self.bus.read(now_ns * 1e-9)
            self.skipped_frames += frame is not None
        if newest is None:
            return None
        frame = newest
        stamp_ns = frame.cycle * self.control_period_ns
        return SensorFrame(JointStateSample(stamp_ns, frame.position, frame.velocity, frame.effort),
                           ImuSample(stamp_ns, frame.orientation, frame.angular_velocity,
                                     frame.linear_acceleration))

    def write(self, command: LegCommand) -> None:
        self.bus.write(np.asarray(command.joint_command.effort), command.thrusters.forces)
