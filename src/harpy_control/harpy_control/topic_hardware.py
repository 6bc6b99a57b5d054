"""The topics hardware interface: today's contract, for real drivers and the sim node as a process.

It subscribes /joint_states and /imu/data (best effort by default, which matches reliable and
best-effort drivers) and pairs them with :class:`harpy_msgs_py.synchronizer.StampSynchronizer`,
triggered by the joint state: ``lockstep`` pairs the joint state and IMU sample of one stamp (in
either order; one tick each), otherwise each joint state goes with the newest IMU sample unless that
is older than ``max_imu_age_ns`` (the IMU sample then carries the joint state's stamp, and the
reading's own stamp is kept for the gyro bias). The loop runs when a tick's sensors are paired:
:attr:`on_frame` is called, and its :meth:`read` gives that frame. :meth:`write` publishes
/thrusters/command, then /joint_commands (stamped with the frame's stamp), or the ros2_control
effort array, or both, as raw CDR (the thrust first: the sim steps once the stamped joint command is
in). In lockstep a tick's sensors that come again (the sim's start-up repeat) get the same answer again. Malformed sensor messages are rejected by :attr:`on_reject` with the
topic and reason (the loop then does not run, and the driver's watchdog takes over).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Callable

from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from harpy_msgs_py import contract, wire
from harpy_msgs_py.synchronizer import Match, StampSynchronizer, synchronized_callback

from harpy_control.hardware import HardwareInterface, SensorFrame
from harpy_leg_control.leg_control import LegCommand

JOINT_COMMAND_OUTPUTS = ('joint_state', 'effort_array', 'both')


class TopicHardware(HardwareInterface):
    """Sensors and commands over the topic contract (see the module docstring)."""

    def __init__(self, node: Node, control_period_ns: int, lockstep: bool, sensor_qos: str,
                 max_imu_age_ns: int, on_frame: Callable[[], None],
                 on_reject: Callable[[str, str, str], None], joint_command_output: str = 'joint_state',
                 effort_command_topic: str = contract.EFFORT_ARRAY_TOPIC, max_pending: int = 50) -> None:
        if joint_command_output not in JOINT_COMMAND_OUTPUTS:
            raise ValueError(f'joint_command_output must be one of {list(JOINT_COMMAND_OUTPUTS)}, '
                             f'got {joint_command_output!r}')
        self.control_period_ns = control_period_ns
        self._on_frame, self._on_reject = on_frame, on_reject
        self._frame: SensorFrame | None = None
        self._last_answer: list[tuple[object, bytes]] = []
        self.repeated_answers = 0
        self.restarted = False
        """The last frame's time went back (a sim reset or restart)."""
        self.sync = StampSynchronizer(('joints', 'imu'), trigger='joints', mode='exact' if lockstep else 'latest',
                                      max_pending=max_pending, max_age_ns=max_imu_age_ns)
        self._joint_pub = (contract.JOINT_COMMANDS.publisher(node)
                           if joint_command_output != 'effort_array' else None)
        self._effort_pub = (node.create_publisher(Float64MultiArray, effort_command_topic, contract.COMMAND_QOS)
                            if joint_command_output != 'joint_state' else None)
        self._thruster_pub = contract.THRUSTER_COMMAND.publisher(node)
        qos = contract.per_tick_qos(contract.sensor_subscription_qos(sensor_qos), lockstep)
        for topic, name, decode in ((contract.IMU, 'imu', wire.decode_imu),
                                    (contract.JOINT_STATES, 'joints', wire.decode_joint_state)):
            topic.subscribe(node, self._callback(topic.name, name, decode), qos=qos, raw=True)

    def _callback(self, topic: str, name: str, decode) -> Callable[[bytes], None]:
        def reject(error: ValueError) -> None:
            self._on_reject(topic, getattr(error, 'reason', 'invalid'), str(error))
        return synchronized_callback(self.sync, name, decode, self._on_match, reject, on_repeat=self._repeat)

    def _repeat(self) -> None:
        """Lockstep: the sensors of the last tick came again (the sim's answer was lost before every
        peer had matched): send the same commands again."""
        self.repeated_answers += 1
        for publisher, data in self._last_answer:
            publisher.publish(data)

    def _on_match(self, match: Match) -> None:
        joints, imu = match.samples['joints'], match.samples['imu']
        reading_stamp_ns = imu.stamp_ns
        if imu.stamp_ns != match.stamp_ns:
            imu = replace(imu, stamp_ns=match.stamp_ns)     # the newest reading, held to the joint time
        self.restarted = match.restarted
        self._frame = SensorFrame(joints, imu, reading_stamp_ns)
        self._on_frame()

    def read(self, now_ns: int = 0) -> SensorFrame | None:
        """The frame just paired (once), or None."""
        frame, self._frame = self._frame, None
        return frame

    def write(self, command: LegCommand) -> None:
        answer = [(self._thruster_pub, wire.encode_thruster_command(command.thrusters))]
        if self._effort_pub is not None:
            answer.append((self._effort_pub, wire.encode_effort_array(command.joint_command.effort)))
        if self._joint_pub is not None:
            answer.append((self._joint_pub, wire.encode_joint_command(command.joint_command)))
        for publisher, data in answer:
            publisher.publish(data)
        self._last_answer = answer
