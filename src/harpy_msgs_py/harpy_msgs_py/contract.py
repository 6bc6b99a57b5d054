"""The topic contract: every topic's message class and QoS, in one place, on the names and type
names of :mod:`harpy_msgs_py.topic_names` (the rclpy-free half).

QoS choices:
- ``SENSOR_QOS`` (reliable, keep last 10, volatile): what the stack *publishes* on joint states,
  IMU, odometry and contacts. A reliable publisher matches reliable and best-effort subscribers.
- Subscriptions to a driver's /joint_states and /imu/data take their reliability from the node's
  ``sensor_qos`` parameter (:func:`sensor_subscription_qos`): ``best_effort`` by default, since a
  reliable subscription never matches a best-effort publisher and many drivers (and ROS's own
  sensor-data profile) publish best effort; the lockstep graph asks for ``reliable``, because the
  sim advances only when every tick's message arrives.
- ``COMMAND_QOS`` (reliable, keep last 10, volatile): joint and thruster commands, user commands.
- In real time (not lockstep) the per-tick inputs of the control path are subscribed keep last 1
  (:func:`per_tick_qos`): the sensors and estimates in the estimator and the leg controller, the
  commands in the sim. A node that falls behind then answers the newest tick instead of working
  through up to ten stale ones queued behind it (which had kept the command latency at 16-22 ms once
  a slow host fell behind, and the robot fell); in lockstep every tick is answered, so the depth
  stays 10 there. The estimates and the commands, which the stack's own nodes publish, are then
  also subscribed best effort (:func:`stack_per_tick_qos`); the sensors keep the ``sensor_qos``
  the user chose.
- ``LATCHED_QOS`` (reliable, keep last 1, transient local): the current plan and gait state, so a
  late-joining node gets the latest value at once. Subscriptions to these topics keep the last 10
  (``LATCHED_SUBSCRIPTION_QOS``): with a depth of 1 a sample of any other publisher on the topic
  (a stray or bad message) that arrives before the executor takes the good one replaces it in the
  subscription's queue, and in lockstep the leg controller then waited ``footstep_wait_s`` for a
  footstep it had been sent. A late joiner still gets one sample: the publisher keeps only one.
- ``CLOCK_QOS`` (reliable, keep last 1): /clock; rclpy's time source subscribes best effort, which
  matches a reliable publisher.
- ``DIAGNOSTICS_QOS`` (reliable, keep last 10, volatile).
- ``VISUALIZATION_QOS`` (reliable, keep last 10, volatile): /visualization/markers, for viewers
  and the recorder; /robot_description is ``LATCHED_QOS``, so a viewer that starts later still
  gets it (as robot_state_publisher offers it).

Diagnostics key-values follow one scheme in every node (:mod:`harpy_msgs_py.diagnostic_keys`):
counters of a family are ``<family> <key>`` (``pending joints``, ``status solved``, ``dropped joint``);
rejected input messages are ``rejected <source>/<reason>``, the source being the topic the message
came on (or a node-internal stage such as ``plan``) and the reason the converters' code (e.g.
``rejected /joint_states/not_finite``), with their sum in ``rejected_total``.

Footstep encoding (/planner/footstep, geometry_msgs/PoseStamped): ``header.frame_id`` is ``odom``,
``pose.position`` the foothold (z = ground height), ``header.stamp`` the stamp of the state estimate
it was planned from. Which foot and the touchdown time come from /gait/stance_foot
(nav_msgs/Odometry, published by the leg controller): its ``child_frame_id`` names the stance foot
(``left_foot``/``right_foot``) and its ``header.stamp`` is the time the current step began; the
footstep is for the other (swing) foot, planned to touch down at that start plus the step period
(``gait.step_period_s`` in config/harpy.yaml).

Lockstep cycle for sim tick k (all stamped t_k): sim -> /imu/data, /joint_states; estimator ->
/state_estimate/odom, then /state_estimate/com; planner (from the CoM estimate), on the ticks its
rate gate passes (``gait.footstep_rate_hz``, :mod:`harpy_msgs_py.rates`) -> /planner/footstep (+
capture point and effort, at the planner's ``tool_rate_hz``); leg controller (waits for the joint
states and odom of t_k, and on planning ticks for the footstep of t_k; else it uses the latest
footstep; it computes the whole-body CoM from those two itself, so the CoM estimate is off the
command's path) -> /gait/stance_foot when it changes, /thrusters/command, /joint_commands (stamped
t_k); sim steps once it has both commands.

Rates: sensors, estimates and commands every control tick; footsteps at ``gait.footstep_rate_hz``;
/clock at the sim's ``clock_rate_hz``; ground truth and contacts at its ``tool_rate_hz``, capture point
and control effort at the planner's;
/diagnostics about once a second of steady time; markers at the marker node's ``rate_hz`` (decided
on the estimate stamps, default 30 Hz); /robot_description once (latched). The hot-path topics are
published and subscribed as raw CDR bytes (:mod:`harpy_msgs_py.wire`); on the wire they are the
standard types below.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped, Twist, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64MultiArray, String
from visualization_msgs.msg import MarkerArray

from harpy_msgs_py import topic_names

SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_SUBSCRIPTION_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                      reliability=ReliabilityPolicy.RELIABLE,
                                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
VISUALIZATION_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.VOLATILE)


SENSOR_RELIABILITY = {'best_effort': ReliabilityPolicy.BEST_EFFORT, 'reliable': ReliabilityPolicy.RELIABLE}
"""Choices of the ``sensor_qos`` parameter of the nodes that read hardware sensors."""


def sensor_subscription_qos(reliability: str) -> QoSProfile:
    """QoS of a subscription to a sensor driver's topic: ``SENSOR_QOS`` with ``reliability``
    ('best_effort' matches every publisher, 'reliable' only reliable ones)."""
    return QoSProfile(history=SENSOR_QOS.history, depth=SENSOR_QOS.depth,
                      reliability=SENSOR_RELIABILITY[reliability], durability=SENSOR_QOS.durability)


def latest_only(qos: QoSProfile, reliability: ReliabilityPolicy | None = None) -> QoSProfile:
    """``qos`` keeping only the newest sample (keep last 1), for a real-time subscriber: DDS replaces
    a sample the executor has not taken yet, and the executor's take for a replaced one returns
    nothing, so no callback runs for it. ``reliability`` replaces that of ``qos`` when given."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=qos.reliability if reliability is None else reliability,
                      durability=qos.durability)


def per_tick_qos(qos: QoSProfile, lockstep: bool) -> QoSProfile:
    """QoS of a subscription to a per-tick input of the control path: ``qos`` in lockstep (every tick
    is answered), :func:`latest_only` in real time."""
    return qos if lockstep else latest_only(qos)


def stack_per_tick_qos(qos: QoSProfile, lockstep: bool) -> QoSProfile:
    """QoS of a subscription to a per-tick input that another node of this stack publishes (the
    estimates in the leg controller, the commands in the sim): ``qos`` in lockstep; in real time
    :func:`latest_only` and best effort. Only the newest sample is used, so a retransmission would
    come too late to matter; a reliable reader costs its publisher acknowledgement bookkeeping (here,
    publishing a raw Odometry to two readers in two other processes: p50 118-145 us to reliable
    readers, 80-112 us to best-effort ones)."""
    return qos if lockstep else latest_only(qos, ReliabilityPolicy.BEST_EFFORT)


@dataclass(frozen=True)
class Topic:
    """One topic of the contract."""

    name: str
    msg_type: type
    qos: QoSProfile
    hardware: bool = True
    """False for simulation-only topics (``/sim/...``) that control nodes must never use."""

    def publisher(self, node: Node) -> Publisher:
        """A publisher of this topic on ``node`` with the contract's type and QoS."""
        return node.create_publisher(self.msg_type, self.name, self.qos)

    def subscribe(self, node: Node, callback: Callable, qos: QoSProfile | None = None,
                  raw: bool = False) -> Subscription:
        """A subscription to this topic on ``node`` with the contract's type and subscription QoS
        (or ``qos``); with ``raw`` the callback receives the serialized CDR bytes (see
        :mod:`harpy_msgs_py.wire`)."""
        return node.create_subscription(self.msg_type, self.name, callback, qos or self.subscription_qos, raw=raw)

    @property
    def subscription_qos(self) -> QoSProfile:
        """QoS of the contract's subscriptions: ``qos``, deeper for latched topics (see above)."""
        return LATCHED_SUBSCRIPTION_QOS if self.qos is LATCHED_QOS else self.qos


def type_name_of(msg_type: type) -> str:
    """``pkg/msg/Type`` of a generated message class."""
    return f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


def _topic(spec: topic_names.TopicName, msg_type: type, qos: QoSProfile) -> Topic:
    """The contract topic of ``spec`` (name, type name: :mod:`harpy_msgs_py.topic_names`) with its
    message class and QoS; a class that is not the named type fails at import."""
    if type_name_of(msg_type) != spec.type_name:
        raise TypeError(f'{spec.name}: {type_name_of(msg_type)} is not {spec.type_name}')
    return Topic(spec.name, msg_type, qos, spec.hardware)


CLOCK = _topic(topic_names.CLOCK, Clock, CLOCK_QOS)
JOINT_STATES = _topic(topic_names.JOINT_STATES, JointState, SENSOR_QOS)
IMU = _topic(topic_names.IMU, Imu, SENSOR_QOS)
JOINT_COMMANDS = _topic(topic_names.JOINT_COMMANDS, JointState, COMMAND_QOS)
THRUSTER_COMMAND = _topic(topic_names.THRUSTER_COMMAND, Float64MultiArray, COMMAND_QOS)
CMD_VEL = _topic(topic_names.CMD_VEL, Twist, COMMAND_QOS)
STATE_ESTIMATE = _topic(topic_names.STATE_ESTIMATE, Odometry, SENSOR_QOS)
COM_ESTIMATE = _topic(topic_names.COM_ESTIMATE, Odometry, SENSOR_QOS)
"""Whole-body centre of mass in odom (child_frame_id ``com``): the capture point uses it, not the torso."""
CAPTURE_POINT = _topic(topic_names.CAPTURE_POINT, PointStamped, SENSOR_QOS)
FOOTSTEP = _topic(topic_names.FOOTSTEP, PoseStamped, LATCHED_QOS)
CONTROL_EFFORT = _topic(topic_names.CONTROL_EFFORT, Vector3Stamped, SENSOR_QOS)
HORIZONTAL_THRUST = _topic(topic_names.HORIZONTAL_THRUST, Vector3Stamped, COMMAND_QOS)
"""The planner's horizontal combined thrust f (x, y: newtons, odom; z = 0), the QP's first step with
``thrust_in_qp`` (published only then), stamped with its CoM estimate; the leg controller applies it."""
STANCE_FOOT = _topic(topic_names.STANCE_FOOT, Odometry, LATCHED_QOS)
THRUST_SETPOINT = _topic(topic_names.THRUST_SETPOINT, Vector3Stamped, LATCHED_QOS)
"""Combined thrust u_t the leg controller is applying (z: newtons, world vertical); planner input."""
DIAGNOSTICS = _topic(topic_names.DIAGNOSTICS, DiagnosticArray, DIAGNOSTICS_QOS)
GROUND_TRUTH = _topic(topic_names.GROUND_TRUTH, Odometry, SENSOR_QOS)
CONTACT_LEFT = _topic(topic_names.CONTACT_LEFT, WrenchStamped, SENSOR_QOS)
CONTACT_RIGHT = _topic(topic_names.CONTACT_RIGHT, WrenchStamped, SENSOR_QOS)
PUSH = _topic(topic_names.PUSH, WrenchStamped, COMMAND_QOS)
ROBOT_DESCRIPTION = _topic(topic_names.ROBOT_DESCRIPTION, String, LATCHED_QOS)
"""URDF of the robot (:mod:`harpy_msgs_py.urdf`), published once by the marker node."""
MARKERS = _topic(topic_names.MARKERS, MarkerArray, VISUALIZATION_QOS)
"""3-D scene: estimated robot in ``odom``, ground truth in ``world`` (:mod:`harpy_bringup.scene`)."""

ALL_TOPICS: tuple[Topic, ...] = (
    CLOCK, JOINT_STATES, IMU, JOINT_COMMANDS, THRUSTER_COMMAND, CMD_VEL, STATE_ESTIMATE, COM_ESTIMATE,
    CAPTURE_POINT, FOOTSTEP, CONTROL_EFFORT, HORIZONTAL_THRUST, STANCE_FOOT, THRUST_SETPOINT, DIAGNOSTICS,
    GROUND_TRUTH, CONTACT_LEFT, CONTACT_RIGHT, PUSH, ROBOT_DESCRIPTION, MARKERS,
)
TOPICS_BY_NAME: dict[str, Topic] = {topic.name: topic for topic in ALL_TOPICS}

EFFORT_ARRAY_TOPIC = topic_names.EFFORT_ARRAY_TOPIC
"""Default topic of the ros2_control form of the joint command: std_msgs/Float64MultiArray of the six
efforts (N m) in JOINT_NAMES order, as effort_controllers/JointGroupEffortController named
``effort_controller`` subscribes it (see config/ros2_control_controllers.yaml), with ``COMMAND_QOS``
(reliable, volatile: matches the controller's system-default QoS). A parameter of the nodes that use
it, so not in ``ALL_TOPICS``."""
JOINT_COMMAND_INPUTS: tuple[str, ...] = ('joint_state', 'effort_array')
"""How a sim or driver takes joint commands: /joint_commands (sensor_msgs/JointState) or the effort
array above."""
