"""rclpy shell of ``harpy check-driver``: records what a driver publishes, then :mod:`driver_check` judges.

The node ``harpy_driver_check`` subscribes /joint_states and /imu/data best effort (so it sees data
whatever the driver offers; whether the control nodes would match is a check of its own) and
/diagnostics. Timeline from the first joint state, for ``duration_s`` of wall time: sensors only
until 35 %; from 35 % to 60 % it answers every joint state with a small joint torque
(:meth:`driver_check.Expectations.check_torques`, stamped with that joint state's stamp) and zero
thrust, as the control node would; after 60 % it sends nothing, and the driver's watchdog must
take over. At the end it reads the publishers of the sensor topics and the subscriptions of the
command topics, with their QoS, from the ROS graph.

Run it with the driver alone: no controllers (their commands would mix with the checker's). Its
commands are small (5 % of each joint's torque limit), but run it with the robot hanging free.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.task import Future
from std_msgs.msg import Float64MultiArray

from harpy_bringup.driver_check import (CommandRecord, DriverRecording, DriverReport, Endpoint, Expectations,
                                        ImuRecord, JointRecord, NodeRequest, QosSpec, ReferenceTiming,
                                        evaluate, expectations_from, reference_timing)
from harpy_msgs_py import contract, wire
from harpy_msgs_py.convert import stamp_to_ns
from harpy_msgs_py.model import config_dir, load_model
from harpy_msgs_py.names import CONTROL_NODE
from harpy_msgs_py.samples import JointCommand, ThrusterCommand

CHECK_NODE = 'harpy_driver_check'
COMMAND_START, COMMAND_STOP = 0.35, 0.6
"""Fractions of the recording: commands are sent between them."""
PHASE_PERIOD_S = 0.005
SENSOR_TOPICS = (contract.JOINT_STATES, contract.IMU)
SENSOR_READERS = ((CONTROL_NODE, 'control_node.yaml', (contract.JOINT_STATES, contract.IMU)),)
"""The control node, which subscribes the driver's sensors: node, parameter file, topics."""
DEFAULT_SENSOR_QOS = 'best_effort'
"""The nodes' ``sensor_qos`` default (their ParamSpec) when the parameter file does not set it."""
RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)


def type_name(msg_type: type) -> str:
    """'pkg/msg/Type' of a message class, as the ROS graph reports it."""
    return f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


def qos_spec(profile: QoSProfile) -> QosSpec:
    """A QoS profile (from rclpy or the graph) as plain values; system defaults as Fast DDS applies them."""
    def duration(value) -> int | None:
        nanoseconds = value.nanoseconds
        return None if nanoseconds <= 0 or nanoseconds >= 2 ** 62 else int(nanoseconds)
    return QosSpec(
        reliability='best_effort' if profile.reliability == ReliabilityPolicy.BEST_EFFORT else 'reliable',
        durability='transient_local' if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL else 'volatile',
        deadline_ns=duration(profile.deadline),
        liveliness='manual_by_topic' if profile.liveliness == LivelinessPolicy.MANUAL_BY_TOPIC else 'automatic',
        lease_ns=duration(profile.liveliness_lease_duration))


def node_requests(sensor_qos: str | None = None) -> tuple[NodeRequest, ...]:
    """What the control nodes' sensor subscriptions request: ``sensor_qos`` if given, else each node's
    value from its parameter file in config/ (its default when the file does not set it)."""
    requests = []
    for node, params_file, topics in SENSOR_READERS:
        if sensor_qos is not None:
            reliability, source = sensor_qos, f'sensor_qos: {sensor_qos}, as asked'
        else:
            path = config_dir() / params_file
            params = (yaml.safe_load(path.read_text()) or {}).get(node, {}).get('ros__parameters', {})
            reliability = params.get('sensor_qos', DEFAULT_SENSOR_QOS)
            source = f'sensor_qos: {reliability}, {path.name}'
        if reliability not in contract.SENSOR_RELIABILITY:
            raise ValueError(f'{source}: sensor_qos must be one of {list(contract.SENSOR_RELIABILITY)}')
        spec = qos_spec(contract.sensor_subscription_qos(reliability))
        requests.extend(NodeRequest(node, topic.name, spec, source) for topic in topics)
    return tuple(requests)


def command_topic_names(effort_topic: str | None = None) -> tuple[str, str]:
    """The joint command topic (/joint_commands, or the ros2_control effort array's) and /thrusters/command."""
    return (effort_topic or contract.JOINT_COMMANDS.name, contract.THRUSTER_COMMAND.name)


def default_expectations(sensor_qos: str | None = None, timing: ReferenceTiming | None = None,
                         effort_topic: str | None = None) -> Expectations:
    """Expectations from config/harpy.yaml, config/sim_node.yaml (or ``timing``) and the contract; the
    joint commands on /joint_commands, or as the effort array on ``effort_topic``."""
    return expectations_from(load_model(), timing or reference_timing(),
                             {topic.name: type_name(topic.msg_type) for topic in SENSOR_TOPICS},
                             node_requests(sensor_qos),
                             {topic: qos_spec(contract.COMMAND_QOS) for topic in command_topic_names(effort_topic)})


class DriverCheckNode(Node):
    """Records the driver (see the module docstring); :attr:`done` completes at the end."""

    def __init__(self, duration_s: float, torques: np.ndarray, effort_topic: str | None = None,
                 **node_kwargs) -> None:
        super().__init__(CHECK_NODE, **node_kwargs)
        self.duration_ns = int(duration_s * 1e9)
        self.torques = np.asarray(torques, dtype=float)
        self.effort_topic = effort_topic
        self.recording = DriverRecording({}, {})
        self.done = Future()
        self._start_ns: int | None = None
        self._commanding = False
        if effort_topic is None:
            self._joint_pub = contract.JOINT_COMMANDS.publisher(self)
            self._encode = lambda stamp: wire.encode_joint_command(JointCommand(stamp, self.torques))
        else:
            self._joint_pub = self.create_publisher(Float64MultiArray, effort_topic, contract.COMMAND_QOS)
            effort_array = wire.encode_effort_array(self.torques)
            self._encode = lambda stamp: effort_array
        self._thrust_pub = contract.THRUSTER_COMMAND.publisher(self)
        self._zero_thrust = wire.encode_thruster_command(ThrusterCommand(np.zeros((2, 3))))
        self.create_subscription(contract.JOINT_STATES.msg_type, contract.JOINT_STATES.name, self._on_joints,
                                 RECORD_QOS)
        self.create_subscription(contract.IMU.msg_type, contract.IMU.name, self._on_imu, RECORD_QOS)
        contract.DIAGNOSTICS.subscribe(self, self._on_diagnostics)
        self.create_timer(PHASE_PERIOD_S, self._on_phase, clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def started(self) -> bool:
        return self._start_ns is not None

    def _on_joints(self, msg) -> None:
        now = time.monotonic_ns()
        if self._start_ns is None:
            self._start_ns = now
        stamp = stamp_to_ns(msg.header.stamp)
        self.recording.joints.append(JointRecord(now, stamp, tuple(msg.name), tuple(msg.position),
                                                 tuple(msg.velocity), tuple(msg.effort)))
        if self._commanding:
            # Thrust first: the driver has both commands when the joint command (answering this tick) lands.
            self._thrust_pub.publish(self._zero_thrust)
            self._joint_pub.publish(self._encode(stamp))
            self.recording.commands.append(CommandRecord(time.monotonic_ns(), stamp, tuple(self.torques.tolist())))

    def _on_imu(self, msg) -> None:
        q, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
        self.recording.imu.append(ImuRecord(time.monotonic_ns(), stamp_to_ns(msg.header.stamp), msg.header.frame_id,
                                            (q.x, q.y, q.z, q.w), (w.x, w.y, w.z), (a.x, a.y, a.z)))

    def _on_diagnostics(self, msg) -> None:
        if self.started:
            self.recording.diagnostics.append((time.monotonic_ns(), tuple(status.name for status in msg.status)))

    def _on_phase(self) -> None:
        if self._start_ns is None or self.done.done():
            return
        elapsed = time.monotonic_ns() - self._start_ns
        self._commanding = COMMAND_START * self.duration_ns <= elapsed < COMMAND_STOP * self.duration_ns
        if elapsed >= self.duration_ns:
            self.done.set_result(True)

    def read_graph(self) -> None:
        """Fill in the sensor publishers and command subscriptions (the checker's own left out)."""
        def endpoints(infos) -> list[Endpoint]:
            return [Endpoint(info.node_name, info.topic_type, qos_spec(info.qos_profile))
                    for info in infos if info.node_name != self.get_name()]
        self.recording.publishers = {topic.name: endpoints(self.get_publishers_info_by_topic(topic.name))
                                     for topic in SENSOR_TOPICS}
        command_topics = command_topic_names(self.effort_topic)
        self.recording.command_subscriptions = {
            topic: endpoints(self.get_subscriptions_info_by_topic(topic)) for topic in command_topics}
        self.recording.command_publishers = {
            topic: [e.node for e in endpoints(self.get_publishers_info_by_topic(topic))] for topic in command_topics}


def record(node: DriverCheckNode, executor, wait_s: float) -> DriverRecording:
    """Spin ``executor`` (holding ``node``) until the recording is done, or ``wait_s`` pass without
    a joint state; then read the graph."""
    deadline = time.monotonic() + wait_s
    while not node.done.done():
        if not node.started and time.monotonic() > deadline:
            break
        executor.spin_until_future_complete(node.done, timeout_sec=0.1)
    node.read_graph()
    return node.recording


def run_check(duration_s: float, expect: Expectations, wait_s: float = 10.0,
              domain_id: int | None = None, extra_nodes: Sequence[Node] = (),
              context: Context | None = None, effort_topic: str | None = None) -> DriverReport:
    """Record a driver for ``duration_s`` and evaluate it. With ``context`` (initialised) the checker
    joins it and ``extra_nodes`` spin on its executor too (tests start fake drivers that way);
    otherwise it makes and shuts down a context of its own on ``domain_id``. With ``effort_topic`` the
    joint commands go out as the ros2_control effort array on that topic."""
    import rclpy
    own = context is None
    if own:
        context = Context()
        rclpy.init(context=context, domain_id=domain_id)
    executor = EventsExecutor(context=context)
    node = DriverCheckNode(duration_s, expect.check_torques(), effort_topic, context=context)
    try:
        for extra in (*extra_nodes, node):
            executor.add_node(extra)
        recording = record(node, executor, wait_s)
    finally:
        for extra in (*extra_nodes, node):
            executor.remove_node(extra)
        node.destroy_node()
        executor.shutdown()
        if own:
            context.try_shutdown()
    return evaluate(recording, expect)


def write_json(report: DriverReport, path: Path) -> None:
    """The report as JSON at ``path``."""
    import json
    path.write_text(json.dumps(report.as_dict(), indent=2, default=float))
