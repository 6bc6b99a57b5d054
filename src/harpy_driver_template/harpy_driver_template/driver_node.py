"""Template of a Harpy hardware driver (node ``harpy_driver``): copy it, replace the fake bus.

What a driver must do to stand in for the sim node (``harpy check-driver`` checks each point):

- **Publish** /imu/data (sensor_msgs/Imu, frame ``base_link``, unit quaternion of base_link in a
  z-up world, rad/s, proper acceleration m/s^2: +g up at rest) and then /joint_states
  (sensor_msgs/JointState: the six names in contract order, position rad, velocity rad/s, effort
  N m) once per bus cycle at the control rate, both stamped with that cycle's time, so that the
  control loop pairs them; with ``contract.SENSOR_QOS`` (reliable, volatile): a reliable publisher
  matches best-effort and reliable subscriptions.
- **Stamp** with the time the bus sampled, never going back: here the node's clock at start plus
  cycle number x period (a bus with distributed clocks gives the same).
- **Subscribe** /joint_commands (sensor_msgs/JointState: names and effort N m; its stamp is the
  joint state it answers) and /thrusters/command (std_msgs/Float64MultiArray, thruster(2) x axis(3),
  N in base_link) keeping only the newest, best effort (``contract.stack_per_tick_qos`` in real time,
  as the sim subscribes them: an older command is of no use once a newer one came, and a best-effort
  reader matches best-effort and reliable publishers); or, with ``joint_command_input:
  effort_array``, a ros2_control-style std_msgs/Float64MultiArray of six efforts in contract order
  on ``effort_command_topic``. Decode with :mod:`harpy_msgs_py.wire`, which validates (names, sizes,
  NaN/inf): a bad command is rejected, counted and never written to the bus.
- **Watchdog**: a joint command older than ``command_timeout`` (of bus time) is replaced by joint
  damping (tau = -safe_damping x velocity), a thruster command that old by zero thrust
  (:class:`harpy_sim_node.command_gate.CommandGate`, the sim's own rule). Before the first command the
  driver is in that safe state.
- **Report** on /diagnostics about once per ``diagnostics_period_s``: watchdog state, rejected
  commands, dropped bus frames, and the loop timing as the sim reports it
  (:class:`harpy_msgs_py.tick_timing.TickTiming`, steady clock): the command latency of each cycle
  (from publishing its sensors to receiving the joint command stamped with them:
  ``command_latency_p50_ms``, ``command_latency_p99_ms``), the late cycles (torques written, after
  the next cycle's frame is read, with a joint command that does not answer the cycle, or with none:
  ``late_tick_fraction``) and the overruns (frames read one or more cycles late, ``overruns``); and
  the same for the cycles since the previous report, warning when they miss ``late_tick_limit`` or
  ``latency_p99_limit_ms`` (0: one bus cycle), :meth:`harpy_msgs_py.tick_timing.TickTiming.report_window`,
  and logging it once the controllers answer, at most every 10 s (:class:`harpy_msgs_py.log_throttle.DeadlineLog`).
  An effort array carries no stamp: it counts as answering the newest cycle.

The bus I/O is in :meth:`DriverNode._on_cycle`: ``self._bus.read`` (receive the frame of each bus
cycle since the last call) and ``self._bus.write`` (send torques and thrust for the next cycle). A real driver puts
its bus there (and, for a bus that must be serviced on time, a thread of its own that hands frames
to this node); the rest stays. Defaults of the control rate and the watchdog come from the
reference driver's parameters (config/sim_node.yaml); the file is config/driver_template.yaml.
"""

from __future__ import annotations

import time
from collections import Counter
from typing import Any, Sequence

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from harpy_bringup.driver_check import reference_timing
from harpy_driver_template.fake_bus import BusFrame, FakeBus, FakeBusConfig
from harpy_msgs_py import contract, wire
from harpy_msgs_py.convert import MessageValidationError, diagnostic_array, diagnostic_status
from harpy_msgs_py.diagnostic_keys import rejection_key, rejection_values
from harpy_msgs_py.log_throttle import DeadlineLog
from harpy_msgs_py.model import load_model
from harpy_msgs_py.node_main import run_node
from harpy_msgs_py.params import DEADLINE_PARAMETERS, ParamSpec, declare_parameters, deadline_limits_of
from harpy_msgs_py.samples import ImuSample, JointCommand, JointStateSample
from harpy_msgs_py.tick_timing import TickTiming
from harpy_sim_node.command_gate import CommandGate

DRIVER_NODE = 'harpy_driver'
_REFERENCE = reference_timing()

PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('control_rate_hz', _REFERENCE.control_rate_hz, 'bus cycle and publishing rate, Hz '
              '(default: the reference driver, config/sim_node.yaml)', minimum=1.0, maximum=5000.0,
              read_only=True),
    ParamSpec('command_timeout', _REFERENCE.command_timeout_s, 'watchdog: seconds of bus time without a valid '
              'command before zero thrust and joint damping', minimum=0.001, maximum=10.0),
    ParamSpec('safe_damping', 0.5, 'joint damping of the safe state, N m s/rad', minimum=0.0, maximum=100.0),
    ParamSpec('joint_command_input', 'joint_state', "joint_state: /joint_commands (sensor_msgs/JointState); "
              "effort_array: six efforts in contract order (std_msgs/Float64MultiArray) on effort_command_topic",
              choices=contract.JOINT_COMMAND_INPUTS, read_only=True),
    ParamSpec('effort_command_topic', contract.EFFORT_ARRAY_TOPIC, 'topic of the effort array commands',
              read_only=True),
    ParamSpec('diagnostics_period_s', 1.0, 'period of /diagnostics, steady (wall) time, s', minimum=0.05,
              maximum=60.0, read_only=True),
    *DEADLINE_PARAMETERS,
)


class DriverNode(Node):
    """The ``harpy_driver`` node on the fake bus; ``node_kwargs`` go to rclpy's Node."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(DRIVER_NODE, **node_kwargs)
        self.params = declare_parameters(self, PARAMETERS)
        p = self.params
        self._bus = FakeBus(load_model(), FakeBusConfig(rate_hz=p['control_rate_hz']))
        self._period_ns = round(1e9 / p['control_rate_hz'])
        self._gate = CommandGate(self._timeout_ns(), p['safe_damping'], lockstep=False)
        self._rejected: Counter[str] = Counter()
        self._watchdog_engagements = 0
        self._safe = (True, True)
        self.timing = TickTiming()
        """Command latency, late cycles and overruns (see the module docstring)."""
        self._deadline_log = DeadlineLog()

        self._pub_imu = contract.IMU.publisher(self)
        self._pub_joints = contract.JOINT_STATES.publisher(self)
        self._pub_diagnostics = contract.DIAGNOSTICS.publisher(self)
        command_qos = contract.stack_per_tick_qos(contract.COMMAND_QOS, lockstep=False)   # the newest
        if p['joint_command_input'] == 'effort_array':
            self.create_subscription(Float64MultiArray, p['effort_command_topic'], self._on_effort_array,
                                     command_qos, raw=True)
        else:
            contract.JOINT_COMMANDS.subscribe(self, self._on_joint_command, qos=command_qos, raw=True)
        contract.THRUSTER_COMMAND.subscribe(self, self._on_thruster_command, qos=command_qos, raw=True)

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._epoch_ns = self.get_clock().now().nanoseconds     # ROS time of bus cycle 0
        self._bus_start_ns = time.monotonic_ns()                 # steady time of bus cycle 0
        self.create_timer(1.0 / p['control_rate_hz'], self._on_cycle, clock=steady)
        self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics, clock=steady)
        self.get_logger().info(f'driver on the fake bus at {p["control_rate_hz"]:g} Hz, command timeout '
                               f'{p["command_timeout"]:g} s, joint commands as {p["joint_command_input"]}')

    def _timeout_ns(self) -> int:
        return round(self.params['command_timeout'] * 1e9)

    # ------------------------------------------------------------------------------ bus cycle

    def _on_cycle(self) -> None:
        now_s = (time.monotonic_ns() - self._bus_start_ns) * 1e-9
        # Bus I/O, part 1: receive the frame of each cycle since the last call, oldest first.
        frames = 0
        while (frame := self._bus.read(now_s)) is not None:
            frames += 1
            if frames > 1:
                self.timing.overrun()       # this frame waited a cycle or more to be read
            self._publish(frame)
            stamp_ns = self._stamp_ns(frame)
            self._gate.command_timeout_ns = self._timeout_ns()
            self._gate.safe_damping = float(self.params['safe_damping'])
            self._gate.new_tick(stamp_ns)
            command = self._gate.latest_command(stamp_ns, frame.velocity)
            safe = (command.joint_watchdog, command.thrust_watchdog)
            if frame.cycle:
                # These torques follow the sensors of the previous cycle: on time when the joint
                # command answers that cycle.
                stamp = self._gate.latest_joint_stamp_ns
                answered = None if command.joint_watchdog or stamp is None else self._cycle_of(stamp)
                self.timing.tick_stepped(frame.cycle - 1, answered)
            if any(safe) and not any(self._safe):
                self._watchdog_engagements += 1
                self.get_logger().warning('command watchdog: zero thrust, joint damping')
            self._safe = safe
            # Bus I/O, part 2: send the torques and thrust for the next cycle.
            self._bus.write(command.torques, command.thrust)

    def _stamp_ns(self, frame: BusFrame) -> int:
        return self._epoch_ns + frame.cycle * self._period_ns

    def _cycle_of(self, stamp_ns: int) -> int:
        """The bus cycle a command stamped ``stamp_ns`` answers (the one whose sensors carry that stamp)."""
        return (stamp_ns - self._epoch_ns) // self._period_ns

    def _publish(self, frame: BusFrame) -> None:
        stamp_ns = self._stamp_ns(frame)
        self._pub_imu.publish(wire.encode_imu(ImuSample(stamp_ns, frame.orientation, frame.angular_velocity,
                                                        frame.linear_acceleration)))
        self._pub_joints.publish(wire.encode_joint_state(JointStateSample(stamp_ns, frame.position,
                                                                          frame.velocity, frame.effort)))
        self.timing.sensors_published(frame.cycle, time.monotonic_ns())

    # ------------------------------------------------------------------------------ commands

    def _reject(self, topic: str, error: MessageValidationError) -> None:
        key = rejection_key(topic, error.reason)
        if self._rejected[key] == 0:
            self.get_logger().warning(f'rejected command on {topic} ({error.reason}): {error}')
        self._rejected[key] += 1

    def _on_joint_command(self, data: bytes) -> None:
        try:
            command = wire.decode_joint_command(data)
        except MessageValidationError as error:
            self._reject(contract.JOINT_COMMANDS.name, error)
            return
        self.timing.command_received(self._cycle_of(command.stamp_ns), time.monotonic_ns())
        self._gate.offer_joint(command)

    def _on_effort_array(self, data: bytes) -> None:
        try:
            effort = wire.decode_effort_array(data)
        except MessageValidationError as error:
            self._reject(self.params['effort_command_topic'], error)
            return
        # The array carries no stamp: it answers the latest cycle.
        command = JointCommand(self._gate.tick_ns, effort)
        self.timing.command_received(self._cycle_of(command.stamp_ns), time.monotonic_ns())
        self._gate.offer_joint(command)

    def _on_thruster_command(self, data: bytes) -> None:
        try:
            command = wire.decode_thruster_command(data)
        except MessageValidationError as error:
            self._reject(contract.THRUSTER_COMMAND.name, error)
            return
        self._gate.offer_thrust(command.forces)

    # ------------------------------------------------------------------------------ diagnostics

    def diagnostics_values(self) -> dict[str, object]:
        """Counters, state and loop timing reported on /diagnostics."""
        values: dict[str, object] = {
            'watchdog_joint': self._safe[0],
            'watchdog_thrust': self._safe[1],
            'watchdog_engagements': self._watchdog_engagements,
            'dropped_bus_frames': self._bus.dropped_frames,
            'applied_thrust_n': float(np.linalg.norm(self._bus.thrust)),
            **self.timing.as_dict(),
        }
        values.update(rejection_values(self._rejected))
        return values

    def _publish_diagnostics(self) -> None:
        values = self.diagnostics_values()
        problems = []
        if any(self._safe):
            problems.append('command watchdog engaged (zero thrust, joint damping)')
        if self._rejected:
            problems.append(f'{sum(self._rejected.values())} rejected commands')
        if self._bus.dropped_frames:
            problems.append(f'{self._bus.dropped_frames} bus frames dropped')
        window_values, behind = self.timing.report_window(deadline_limits_of(self.params, self._period_ns / 1e6))
        values.update(window_values)
        if behind:
            problems.append(behind)
        if self._deadline_log.ready(behind, self.timing.answered, time.monotonic()):
            self.get_logger().warning(behind)
        status = diagnostic_status(f'{DRIVER_NODE}: bus', DRIVER_NODE, 'warn' if problems else 'ok',
                                   '; '.join(problems) or 'ok', values)
        self._pub_diagnostics.publish(diagnostic_array(self.get_clock().now().nanoseconds, [status]))


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point ``harpy-driver-template`` / ``ros2 run harpy_driver_template harpy-driver-template``."""
    return run_node(DriverNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
