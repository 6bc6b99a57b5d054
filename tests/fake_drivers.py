"""Fake hardware drivers for the check-driver tests: the robot hanging on the template's fake bus,
published with rclpy's own message objects (not the stack's wire codec), each with at most one
deliberate mistake (no fixtures, so a plain module)."""

from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState

from harpy_driver_template.fake_bus import FakeBus, FakeBusConfig
from harpy_msgs_py import contract
from harpy_msgs_py.convert import ns_to_stamp, stamp_to_ns
from harpy_msgs_py.model import load_model
from harpy_msgs_py.names import BASE_FRAME, JOINT_NAMES

FAULTS = ('none', 'joint_order', 'deg_gyro', 'rate_100hz', 'stamps_back', 'best_effort', 'no_watchdog')
RATE_HZ = 500.0
TIMEOUT_S = 0.05
"""The fakes' watchdog: the reference driver's command_timeout (config/sim_node.yaml)."""
BACK_EVERY = 25
"""stamps_back: every 25th cycle is stamped three periods early."""


class FakeDriver(Node):
    """A driver with ``fault`` (one of :data:`FAULTS`)."""

    def __init__(self, fault: str, **node_kwargs) -> None:
        super().__init__(f'fake_driver_{fault}', **node_kwargs)
        assert fault in FAULTS
        self.fault = fault
        rate = 100.0 if fault == 'rate_100hz' else RATE_HZ
        self.period_ns = round(1e9 / rate)
        self.bus = FakeBus(load_model(), FakeBusConfig(rate_hz=rate))
        qos = qos_profile_sensor_data if fault == 'best_effort' else contract.SENSOR_QOS
        self.joints_pub = self.create_publisher(JointState, contract.JOINT_STATES.name, qos)
        self.imu_pub = self.create_publisher(Imu, contract.IMU.name, qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS.name, contract.DIAGNOSTICS.qos)
        self.create_subscription(JointState, contract.JOINT_COMMANDS.name, self._on_command, contract.COMMAND_QOS)
        self.torques = np.zeros(len(JOINT_NAMES))
        self.command_ns: int | None = None
        self.order = list(JOINT_NAMES[3:] + JOINT_NAMES[:3]) if fault == 'joint_order' else list(JOINT_NAMES)
        self.epoch_ns = self.get_clock().now().nanoseconds
        self.start_ns = time.monotonic_ns()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / rate, self._on_cycle, clock=steady)
        self.create_timer(0.5, self._on_diagnostics, clock=steady)

    def _on_command(self, msg: JointState) -> None:
        self.torques = np.array([msg.effort[list(msg.name).index(name)] for name in JOINT_NAMES])
        self.command_ns = stamp_to_ns(msg.header.stamp)

    def _on_cycle(self) -> None:
        while (frame := self.bus.read((time.monotonic_ns() - self.start_ns) * 1e-9)) is not None:
            stamp_ns = self.epoch_ns + frame.cycle * self.period_ns
            now_ns = stamp_ns
            if self.fault == 'stamps_back' and frame.cycle % BACK_EVERY == BACK_EVERY - 1:
                stamp_ns -= 3 * self.period_ns
            self._publish(frame, stamp_ns)
            fresh = self.command_ns is not None and now_ns - self.command_ns <= TIMEOUT_S * 1e9
            holding = self.fault == 'no_watchdog' and self.command_ns is not None
            self.bus.write(self.torques if fresh or holding else -0.5 * frame.velocity, np.zeros((2, 3)))

    def _publish(self, frame, stamp_ns: int) -> None:
        imu = Imu()
        imu.header.stamp = ns_to_stamp(stamp_ns)
        imu.header.frame_id = BASE_FRAME
        imu.orientation.x, imu.orientation.y, imu.orientation.z, imu.orientation.w = frame.orientation.tolist()
        gyro = frame.angular_velocity * (180.0 / math.pi if self.fault == 'deg_gyro' else 1.0)
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = gyro.tolist()
        accel = frame.linear_acceleration
        imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = accel.tolist()
        self.imu_pub.publish(imu)
        joints = JointState()
        joints.header = imu.header
        index = [JOINT_NAMES.index(name) for name in self.order]
        joints.name = self.order
        joints.position = frame.position[index].tolist()
        joints.velocity = frame.velocity[index].tolist()
        joints.effort = frame.effort[index].tolist()
        self.joints_pub.publish(joints)

    def _on_diagnostics(self) -> None:
        self.diag_pub.publish(DiagnosticArray(status=[DiagnosticStatus(name=f'{self.get_name()}: bus',
                                                                       hardware_id=self.get_name())]))
