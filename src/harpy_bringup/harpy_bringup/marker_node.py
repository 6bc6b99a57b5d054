"""The marker node ``harpy_markers``: the robot description and a 3-D scene for Foxglove or RViz.

Publishes /robot_description (std_msgs/String, the URDF of :mod:`harpy_msgs_py.urdf`, once, latched)
and /visualization/markers (visualization_msgs/MarkerArray) at ``rate_hz``. It is a tool, off the
control path: nothing waits for it, and it subscribes only to what the control nodes publish anyway
(plus the sim's ground truth, when ``show_ground_truth`` and the topic exists).

The rate is decided on the stamps of /state_estimate/odom (:class:`harpy_msgs_py.rates.RateGate`:
the first estimate of each period passes), so it holds in lockstep and real time alike, and a
lockstep run gives the same markers every time. A passing estimate is drawn once the leg controller
has answered it (the next /thrusters/command), or when the next estimate comes without an answer.
No executor serves the inputs, so the node never wakes per tick (waking for 500 estimates and 500
thruster commands a second was 15-37 % of its process's cost, make bench): the subscriptions belong to a second
node, ``harpy_markers_inputs``, that no executor spins (it gets the marker node's arguments, so
topic remaps apply to both), and a steady timer takes every delivered message each
``poll_period_s`` and replays them in the order the middleware received them (its reception
timestamps), as if each had woken the node: the drawings, and the inputs each one is drawn with, are
those of a node woken per message. The node draws
(:func:`harpy_bringup.scene.scene_markers`): in frame ``odom`` the estimated skeleton (base pose of
the estimate, the joint state of the same stamp, else the latest), the stance foot from
/gait/stance_foot, the planned foothold, the capture point, the whole-body CoM (from the kinematics,
as the estimator computes it) and the thrust of /thrusters/command as arrows of
``thrust_scale_m_per_n``; in frame ``world`` the skeleton at the latest ground truth with the joint
state of its stamp, in another colour. Namespaces and ids are fixed, so viewers update the markers in
place. There is no /tf (tf2_msgs has no wheel): every marker carries its own pose in odom or world.

Inputs travel as raw CDR and are decoded only when markers are drawn; a message that does not decode
is dropped, counted per topic and reported on /diagnostics (and in a throttled log line).
"""

from __future__ import annotations

import time
from collections import Counter, deque
from typing import Any, Sequence

import numpy as np
from geometry_msgs.msg import PointStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
from visualization_msgs.msg import Marker

from harpy_bringup.scene import THRUST_SCALE_M_PER_N, MarkerSpec, Scene, scene_markers, skeleton
from harpy_bringup.unspun_inputs import inputs_node, served_by_no_executor, take_delivered
from harpy_msgs_py import contract, wire
from harpy_msgs_py.convert import (MessageValidationError, diagnostic_array, diagnostic_status,
                                   finite_array)
from harpy_msgs_py.diagnostic_keys import rejection_key, rejection_values
from harpy_msgs_py.log_throttle import LogThrottle
from harpy_msgs_py.model import load_model
from harpy_msgs_py.names import FOOT_FRAMES, MARKER_NODE, ODOM_FRAME, WORLD_FRAME
from harpy_msgs_py.node_main import run_node
from harpy_msgs_py.params import ParamSpec, declare_parameters
from harpy_msgs_py.rates import RateGate
from harpy_msgs_py.samples import BaseState
from harpy_msgs_py.urdf import harpy_urdf

PARAMS = (
    ParamSpec('rate_hz', 30.0, 'Marker rate, Hz, decided on the estimate stamps',
              minimum=0.1, maximum=500.0, read_only=True),
    ParamSpec('thrust_scale_m_per_n', THRUST_SCALE_M_PER_N, 'Length of a thrust arrow per newton, m/N',
              minimum=0.0, maximum=1.0),
    ParamSpec('show_ground_truth', True, 'Also draw /sim/ground_truth/odom (frame world) when published',
              read_only=True),
    ParamSpec('poll_period_s', 0.02, 'Steady-clock period of taking the delivered inputs and drawing, s',
              minimum=0.001, maximum=0.1, read_only=True),
    ParamSpec('diagnostics_period_s', 1.0, 'Steady-clock period of the /diagnostics report, s',
              minimum=0.1, maximum=60.0, read_only=True),
)

KINDS = {'cube': Marker.CUBE, 'sphere': Marker.SPHERE, 'cylinder': Marker.CYLINDER,
         'arrow': Marker.ARROW, 'line_list': Marker.LINE_LIST, 'sphere_list': Marker.SPHERE_LIST}
"""scene.MarkerSpec kinds -> visualization_msgs/Marker types."""

INPUT_DEPTH = 256
"""Samples each input subscription holds until a poll takes them: 0.1 s (the longest poll period)
of a 500 Hz topic at 5 x real time."""
VIEWER_INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=INPUT_DEPTH,
                              reliability=ReliabilityPolicy.BEST_EFFORT,
                              durability=DurabilityPolicy.VOLATILE)
"""The per-tick inputs: best effort (matches every publisher, never slows one down)."""
LATCHED_INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=INPUT_DEPTH,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""The latched inputs (footstep, stance foot): their latest sample also reaches a late marker node."""
JOINT_HISTORY = 16
"""Joint states kept to pair a stamp with (32 ms at 500 Hz: covers the ground truth's 100 Hz)."""
INPUTS_NODE = f'{MARKER_NODE}_inputs'
"""The node of the input subscriptions (never spun)."""
_LOG_PERIOD_S = 5.0
"""Steady seconds between two log lines of dropped input (the counts go to /diagnostics)."""


def marker_fields(spec: MarkerSpec, stamp_ns: int) -> wire.MarkerFields:
    """One MarkerSpec, stamped ``stamp_ns``, as the fields of a visualization_msgs/Marker (action
    ADD, no lifetime)."""
    return wire.MarkerFields(stamp_ns, spec.frame_id, spec.namespace, spec.marker_id, KINDS[spec.kind],
                             spec.position, spec.orientation, spec.scale, spec.color, spec.points)


class MarkerNode(Node):
    """See the module docstring. ``node_kwargs`` go to :class:`rclpy.node.Node`."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(MARKER_NODE, **node_kwargs)
        self._params = declare_parameters(self, PARAMS)
        self._model = load_model()
        self._gate = RateGate(self._params['rate_hz'])
        self._joints: deque[bytes] = deque(maxlen=JOINT_HISTORY)
        self._latest: dict[str, bytes] = {}
        self._draw_request: BaseState | None = None     # the estimate to draw once answered
        self.published = 0
        self.rejected: Counter[str] = Counter()
        self._reject_log = LogThrottle(_LOG_PERIOD_S)

        self._description_pub = contract.ROBOT_DESCRIPTION.publisher(self)
        self._description_pub.publish(String(data=harpy_urdf(self._model)))
        self._marker_pub = contract.MARKERS.publisher(self)
        self._diag_pub = contract.DIAGNOSTICS.publisher(self)

        self._inputs_node = inputs_node(self, INPUTS_NODE, node_kwargs.get('cli_args'))
        inputs = [(contract.STATE_ESTIMATE, VIEWER_INPUT_QOS), (contract.THRUSTER_COMMAND, VIEWER_INPUT_QOS),
                  (contract.JOINT_STATES, VIEWER_INPUT_QOS), (contract.CAPTURE_POINT, VIEWER_INPUT_QOS),
                  (contract.FOOTSTEP, LATCHED_INPUT_QOS), (contract.STANCE_FOOT, LATCHED_INPUT_QOS)]
        if self._params['show_ground_truth']:
            inputs.append((contract.GROUND_TRUTH, VIEWER_INPUT_QOS))
        self._inputs = [(topic.name, topic.subscribe(self._inputs_node, served_by_no_executor, qos=qos,
                                                     raw=True))
                        for topic, qos in inputs]
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(float(self._params['poll_period_s']), self.poll, clock=steady)
        self.create_timer(float(self._params['diagnostics_period_s']), self._publish_diagnostics,
                          clock=steady)

    def destroy_node(self) -> None:
        self._inputs_node.destroy_node()
        super().destroy_node()

    # ------------------------------------------------------------ drawing

    def poll(self) -> int:
        """Take every delivered input and replay it in the order received (run by the poll timer);
        return how many messages were taken."""
        arrived = take_delivered(self._inputs)
        for _, name, data in arrived:
            if name == contract.STATE_ESTIMATE.name:
                self._on_estimate(data)
            elif name == contract.THRUSTER_COMMAND.name:
                self._on_thruster_command(data)
            elif name == contract.JOINT_STATES.name:
                self._joints.append(data)
            else:
                self._latest[name] = data
        return len(arrived)

    def _on_estimate(self, data: bytes) -> None:
        try:
            stamp_ns = wire.stamp_ns_of(data)
        except MessageValidationError as error:
            self._reject(contract.STATE_ESTIMATE.name, error)
            return
        if self._draw_request is not None:
            self._draw()    # no thruster command answered the previous one: draw it now
        if not self._gate.take(stamp_ns):
            return
        try:
            self._draw_request = wire.decode_odometry(data)[0]
        except MessageValidationError as error:
            self._reject(contract.STATE_ESTIMATE.name, error)

    def _on_thruster_command(self, data: bytes) -> None:
        self._latest[contract.THRUSTER_COMMAND.name] = data
        self._draw()

    def _draw(self) -> None:
        """Draw the estimate waiting in :attr:`_draw_request` (if still waiting)."""
        state, self._draw_request = self._draw_request, None
        if state is None:
            return
        stamp_ns = state.stamp_ns
        joints = self._joint_positions(stamp_ns)
        if joints is None:
            return
        estimate = skeleton(self._model, ODOM_FRAME, state.position, state.orientation, joints)
        scene = Scene(estimate=estimate, stance_foot=self._stance_foot(),
                      foothold=self._decoded(contract.FOOTSTEP.name, _foothold),
                      capture_point=self._decoded(contract.CAPTURE_POINT.name, _capture_point),
                      thrust=self._decoded(contract.THRUSTER_COMMAND.name, _thrust))
        markers = [marker_fields(spec, stamp_ns) for spec in
                   scene_markers(scene, float(self.get_parameter('thrust_scale_m_per_n').value))]
        markers += self._truth_markers()
        self._marker_pub.publish(wire.encode_marker_array(markers))
        self.published += 1

    def _truth_markers(self) -> list[wire.MarkerFields]:
        truth = self._decoded(contract.GROUND_TRUTH.name, lambda data: wire.decode_odometry(data)[0])
        if truth is None:
            return []
        joints = self._joint_positions(truth.stamp_ns)
        if joints is None:
            return []
        body = skeleton(self._model, WORLD_FRAME, truth.position, truth.orientation, joints)
        return [marker_fields(spec, truth.stamp_ns) for spec in scene_markers(Scene(estimate=None, truth=body))]

    def _joint_positions(self, stamp_ns: int) -> np.ndarray | None:
        """Joint angles of the joint state stamped ``stamp_ns``, else of the latest one (None: none
        decodes). Only the stamps are read until the one to draw is found."""
        newest_first = list(reversed(self._joints))
        for index, data in enumerate(newest_first):
            try:
                if wire.stamp_ns_of(data) == stamp_ns:
                    newest_first.insert(0, newest_first.pop(index))
                    break
            except MessageValidationError:
                continue
        for data in newest_first:
            try:
                return wire.decode_joint_state(data).position
            except MessageValidationError as error:
                self._reject(contract.JOINT_STATES.name, error)
        return None

    def _stance_foot(self) -> str | None:
        stance = self._decoded(contract.STANCE_FOOT.name, lambda data: wire.decode_odometry(data)[2])
        return stance if stance in FOOT_FRAMES else None

    def _decoded(self, topic: str, decode) -> Any:
        """The latest message on ``topic`` decoded (None: none yet, or it does not decode)."""
        data = self._latest.get(topic)
        if data is None:
            return None
        try:
            return decode(data)
        except MessageValidationError as error:
            del self._latest[topic]
            self._reject(topic, error)
            return None

    # ------------------------------------------------------------ reporting

    def _reject(self, topic: str, error: Exception) -> None:
        reason = getattr(error, 'reason', 'invalid')
        self.rejected[rejection_key(topic, reason)] += 1
        if self._reject_log.ready(time.monotonic()):
            self.get_logger().warning(f'dropped a message on {topic}: {error}')

    def _publish_diagnostics(self) -> None:
        level = 'warn' if self.rejected else 'ok'
        message = (f'{sum(self.rejected.values())} input messages rejected' if self.rejected
                   else 'publishing markers')
        values = {'marker_arrays': self.published, 'rate_hz': self._params['rate_hz']}
        values.update(rejection_values(self.rejected))
        status = diagnostic_status('markers', MARKER_NODE, level, message, values)
        self._diag_pub.publish(diagnostic_array(self.get_clock().now().nanoseconds, [status]))


def _foothold(data: bytes) -> np.ndarray:
    return wire.decode_footstep(data).position


def _capture_point(data: bytes) -> np.ndarray:
    try:
        point = deserialize_message(data, PointStamped).point
    except Exception as error:  # rclpy's deserializer raises several types on garbled bytes
        raise MessageValidationError('malformed', f'PointStamped: {error}') from error
    return finite_array((point.x, point.y, point.z), 3, 'capture_point')


def _thrust(data: bytes) -> np.ndarray:
    return wire.decode_thruster_command(data).forces


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point: ``harpy-markers --ros-args --params-file config/marker_node.yaml``."""
    return run_node(MarkerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
